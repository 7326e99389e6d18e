"""The dependency rule: the API never imports torch (it sends tasks by name); the core never imports the service."""

from __future__ import annotations

import subprocess
import sys

from conftest import REPO_ROOT


def imported_after(code: str) -> set[str]:
    probe = code + "\nimport sys\nprint('\\n'.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return set(out.stdout.split())


def test_the_api_does_not_import_torch_or_the_worker() -> None:
    mods = imported_after("import app.main, app.cli, app.validation, app.routes.jobs, app.celery_config, app.metrics")
    assert "torch" not in mods
    assert not {m for m in mods if m == "worker" or m.startswith("worker.")}
    assert not {m for m in mods if m.startswith(("diffopt_core.fit", "diffopt_core.prior", "diffopt_core.video"))}


def test_the_core_does_not_import_the_service() -> None:
    mods = imported_after("import diffopt_core.pipeline, diffopt_core.io.bundle, diffopt_core.io.motion")
    assert not {m for m in mods if m.split(".")[0] in ("app", "worker", "fastapi", "celery", "sqlalchemy")}
