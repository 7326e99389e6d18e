"""docker-compose.yml cannot be run here (no Docker): check its structure, and that every command and
environment variable resolves to a real entry point and setting of this repository."""

from __future__ import annotations

import importlib
import re
import shutil
import sys
from pathlib import Path

import pytest
import yaml

from conftest import REPO_ROOT, stack_settings_class

COMPOSE = yaml.safe_load((REPO_ROOT / "docker-compose.yml").read_text())
SERVICES = COMPOSE["services"]
APP_SERVICES = ("migrate", "api", "worker")


def test_services_and_their_order() -> None:
    assert set(SERVICES) == {"postgres", "redis", "migrate", "api", "worker"}
    assert SERVICES["migrate"]["restart"] == "no"
    for name in ("api", "worker"):
        deps = SERVICES[name]["depends_on"]
        assert deps["migrate"]["condition"] == "service_completed_successfully"
        assert deps["redis"]["condition"] == "service_healthy"
    assert SERVICES["migrate"]["depends_on"]["postgres"]["condition"] == "service_healthy"
    assert SERVICES["worker"]["deploy"]["replicas"] >= 2  # scalable: no container_name, no fixed port
    assert "container_name" not in SERVICES["worker"] and "ports" not in SERVICES["worker"]
    for name in APP_SERVICES:  # one image, one shared upload volume
        assert SERVICES[name]["build"] == "." and "uploads:/data" in SERVICES[name]["volumes"]


@pytest.mark.parametrize("name", APP_SERVICES)
def test_environment_is_real_settings_in_production_mode(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    from app.settings import ApiSettings
    from service.settings import ServiceSettings
    from worker.settings import WorkerSettings

    Settings = {"api": ApiSettings, "worker": WorkerSettings}.get(name, ServiceSettings)  # noqa: N806

    env = {k: re.sub(r"\$\{(\w+):-([^}]*)\}", r"\2", str(v)) for k, v in SERVICES[name]["environment"].items()}
    every = stack_settings_class().model_fields  # one environment configures the whole deployment
    fields = {f"DIFFOPT_{f.upper()}" for f in every} | {"DATABASE_URL", "BROKER_URL", "UPLOAD_DIR"}
    assert set(env) <= fields, set(env) - fields
    for k in list(__import__("os").environ):
        if k.startswith("DIFFOPT_") or k in ("DATABASE_URL", "BROKER_URL", "UPLOAD_DIR"):
            monkeypatch.delenv(k)
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    s = Settings()
    assert s.environment == "production"
    assert s.resolved_database_url.startswith("postgresql+psycopg2://diffopt:diffopt@postgres:5432/")
    assert s.resolved_broker_url == "redis://redis:6379/0" and str(s.resolved_upload_dir) == "/data/uploads"
    assert s.visibility_timeout_s > s.hard_time_limit_s > s.soft_time_limit_s


def test_production_mode_refuses_sqlite(monkeypatch: pytest.MonkeyPatch) -> None:
    from pydantic import ValidationError

    from service.settings import ServiceSettings

    with pytest.raises(ValidationError, match="DATABASE_URL"):
        ServiceSettings(environment="production", database_url="sqlite:///x.db", broker_url="redis://r:6379/0")


def test_commands_resolve_to_real_entry_points() -> None:
    bindir = Path(sys.executable).parent
    api = SERVICES["api"]["command"]
    assert api[0] == "uvicorn" and "--factory" in api and shutil.which("uvicorn", path=str(bindir))
    module, _, attr = api[1].partition(":")
    assert callable(getattr(importlib.import_module(module), attr))
    worker = SERVICES["worker"]["command"]
    assert worker[:3] == ["celery", "-A", "worker.celery_app"] and shutil.which("celery", path=str(bindir))
    from celery import Celery

    celery_app = importlib.import_module(worker[2]).celery
    celery_app.loader.import_default_modules()  # what `celery worker` does at start-up (conf.include)
    assert isinstance(celery_app, Celery) and "diffopt.run_job" in celery_app.tasks
    from worker.settings import WorkerSettings

    assert worker[worker.index("--queues") + 1] == WorkerSettings().task_queue
    conf = celery_app.conf
    # acks late, and a lost job is re-sent by the worker's recovery alone (worker.reaper), not also by Celery
    assert conf.task_acks_late and not conf.task_reject_on_worker_lost and conf.worker_prefetch_multiplier == 1
    migrate = SERVICES["migrate"]["command"]
    assert migrate == ["alembic", "upgrade", "head"] and shutil.which("alembic", path=str(bindir))


def test_dockerfile_ships_what_the_commands_need() -> None:
    text = (REPO_ROOT / "Dockerfile").read_text()
    for path in ("app", "service", "worker", "diffopt_core", "migrations", "alembic.ini", "pyproject.toml"):
        assert re.search(rf"^COPY .*\b{re.escape(path)}\b", text, re.M), path
        assert (REPO_ROOT / path).exists()
    # editable, so alembic.ini and migrations/ stay beside service/db/session.py; the video extra for uploads
    assert "pip install -e '.[video]'" in text and "libgl1" in text
    # Blender for the fbx export, from the Debian release blender_import.py is tested with
    assert "apt-get install -y --no-install-recommends blender python3-numpy" in text
    assert re.search(r"^FROM python:3\.11-slim-bookworm$", text, re.M)
    assert re.search(r'^CMD \["uvicorn", "app\.main:create_app", "--factory"', text, re.M)
