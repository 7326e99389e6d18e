"""The dependency rule, one way down: app (HTTP) and worker (Celery) -> service (settings, database, uploads, queue)
-> diffopt_core. The API never imports torch or the worker (it sends tasks by name), the worker never imports the
HTTP layer, the shared service package imports neither, and the core imports none of them."""

from __future__ import annotations

import subprocess
import sys

import pytest

from conftest import REPO_ROOT

pytestmark = pytest.mark.slow  # each test starts a fresh interpreter (a cold start)

SERVICE_MODULES = ("service.settings", "service.db.models", "service.db.session", "service.db.retention",
                   "service.storage", "service.queue")


def imported_after(code: str) -> set[str]:
    probe = code + "\nimport sys\nprint('\\n'.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return set(out.stdout.split())


def packages(mods: set[str], *names: str) -> set[str]:
    return {m for m in mods if m.split(".")[0] in names}


def test_the_api_does_not_import_torch_or_the_worker() -> None:
    mods = imported_after("import app.main, app.cli, app.validation, app.routes.jobs, app.metrics, "
                          + ", ".join(SERVICE_MODULES))
    assert "torch" not in mods
    assert not packages(mods, "worker")
    assert not {m for m in mods if m.startswith(("diffopt_core.fit", "diffopt_core.prior", "diffopt_core.video"))}


def test_the_shared_service_package_imports_neither_http_nor_the_worker() -> None:
    mods = imported_after("import " + ", ".join(SERVICE_MODULES))
    assert not packages(mods, "app", "worker", "fastapi", "starlette", "torch")


def test_the_worker_does_not_import_the_http_layer() -> None:
    mods = imported_after("import worker.tasks, worker.reaper, worker.jobstate, worker.celery_app")
    assert not packages(mods, "app", "fastapi", "starlette")


@pytest.mark.parametrize("entry", ["diffopt_core.pipeline, diffopt_core.io.bundle, diffopt_core.io.motion",
                                   "diffopt_core.jobspec"])
def test_the_core_does_not_import_the_service(entry: str) -> None:
    mods = imported_after(f"import {entry}")
    assert not packages(mods, "app", "service", "worker", "fastapi", "celery", "sqlalchemy")


def test_the_job_spec_does_not_import_torch() -> None:
    assert "torch" not in imported_after("import diffopt_core.jobspec")
