"""Alembic migrations on both engines: `alembic upgrade head` creates the schema the models describe."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from sqlalchemy import create_engine, inspect

from service.db.models import Base
from alembic import command

from conftest import REPO_ROOT
from service.db.session import alembic_config, current_revision, head_revision

TABLES = {"api_keys", "jobs", "artifacts", "artifact_blobs", "idempotency_records", "webhook_deliveries"}


def alembic(url: str, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "DATABASE_URL": url, "PYTHONPATH": str(REPO_ROOT)}
    return subprocess.run([sys.executable, "-m", "alembic", *args], cwd=REPO_ROOT, env=env, capture_output=True,
                          text=True, timeout=120)


def check_schema(url: str) -> None:
    engine = create_engine(url)
    try:
        names = set(inspect(engine).get_table_names())
        assert TABLES <= names
        assert current_revision(engine) == head_revision()
        cols = {c["name"] for c in inspect(engine).get_columns("jobs")}
        assert {"owner_id", "status", "progress", "attempts", "options", "error_code", "heartbeat_at"} <= cols
        art_cols = {c["name"] for c in inspect(engine).get_columns("artifacts")}
        assert {"name", "media_type", "size", "sha256", "storage_key"} <= art_cols
    finally:
        engine.dispose()


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["sqlite", "postgresql"])
def test_alembic_upgrade_head_downgrade_and_no_drift(engine: str, tmp_path: Path, request: pytest.FixtureRequest) -> None:
    if engine == "sqlite":
        url = f"sqlite:///{tmp_path / 'm.sqlite3'}"
    else:
        url = request.getfixturevalue("pg_url").replace("/diffopt_test_", "/diffopt_mig_")
        from sqlalchemy import text

        from conftest import PG_ADMIN_URL
        admin = create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
        name = url.rsplit("/", 1)[1]
        with admin.connect() as c:
            c.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        if engine == "postgresql":  # the compose `migrate` service's command, as a process
            up = alembic(url, "upgrade", "head")
            assert up.returncode == 0, up.stderr
        else:
            command.upgrade(alembic_config(url), "head")
        check_schema(url)
        command.check(alembic_config(url))  # raises if the models and the migrations differ
        command.downgrade(alembic_config(url), "base")
        e = create_engine(url)
        assert not TABLES & set(inspect(e).get_table_names())
        e.dispose()
    finally:
        if engine == "postgresql":
            with admin.connect() as c:
                c.execute(text(f'DROP DATABASE IF EXISTS "{name}"'))
            admin.dispose()


def test_models_and_migration_agree_on_tables() -> None:
    assert set(Base.metadata.tables) == TABLES


def test_a_plain_postgresql_url_connects_and_is_migrated(pg_url: str) -> None:
    """`DATABASE_URL=postgresql://...` (no driver named) uses SQLAlchemy's default dialect, psycopg 3: it must be
    installed, and the service's own session code must work through it."""
    from sqlalchemy import text
    from sqlalchemy.engine import make_url

    from service.db.session import check_migrated, get_engine

    plain = make_url(pg_url).set(drivername="postgresql").render_as_string(hide_password=False)
    assert plain.startswith("postgresql://")
    engine = get_engine(plain)
    assert engine.dialect.driver == "psycopg"
    with engine.connect() as conn:
        assert conn.execute(text("SELECT 1")).scalar() == 1
    check_migrated(plain)
    engine.dispose()
