"""Engine and sessions, plus the schema-version check: the app never creates tables itself.

SQLite connections get WAL journaling, a busy timeout and foreign keys, so the API and a worker process can
share one file.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

from diffopt_core.errors import ConfigError

REPO_ROOT = Path(__file__).resolve().parents[2]
MIGRATIONS_DIR = REPO_ROOT / "migrations"


# Above the 40 threads of the API's threadpool: a request whose session teardown waits for a free thread must
# never starve the threads that wait for a connection (that deadlocks until the pool timeout).
POOL = {"pool_size": 10, "max_overflow": 54, "pool_timeout": 30}


def make_engine(url: str) -> Engine:
    """An engine for `url`; creates the parent folder of a SQLite file."""
    parsed = make_url(url)
    if parsed.get_backend_name() == "sqlite":
        if parsed.database and parsed.database != ":memory:":
            Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(url, connect_args={"timeout": 30, "check_same_thread": False}, **POOL)

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_conn, _record) -> None:  # noqa: ANN001
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA busy_timeout=30000")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.close()

        return engine
    return create_engine(url, pool_pre_ping=True, **POOL)


_ENGINES: dict[str, Engine] = {}
_ENGINES_LOCK = threading.Lock()


def get_engine(url: str) -> Engine:
    """The process's engine for `url` (one pool per URL)."""
    with _ENGINES_LOCK:
        if url not in _ENGINES:
            _ENGINES[url] = make_engine(url)
        return _ENGINES[url]


def _forget_inherited_connections() -> None:
    """In a forked child (a Celery pool process) never reuse the parent's pooled connections: two processes on
    one socket corrupt each other's results ("PGRES_TUPLES_OK and no message from the libpq")."""
    for engine in _ENGINES.values():
        engine.dispose(close=False)


def _after_fork_in_child() -> None:
    _ENGINES_LOCK.release()
    _forget_inherited_connections()


os.register_at_fork(before=_ENGINES_LOCK.acquire, after_in_parent=_ENGINES_LOCK.release,
                    after_in_child=_after_fork_in_child)


@lru_cache(maxsize=8)
def get_sessionmaker(url: str) -> sessionmaker[Session]:
    return sessionmaker(get_engine(url), expire_on_commit=False)


@contextmanager
def session_scope(url: str) -> Iterator[Session]:
    """A session that commits on success and rolls back on error."""
    session = get_sessionmaker(url)()
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()


def alembic_config(url: str) -> Config:
    cfg = Config(str(REPO_ROOT / "alembic.ini"))
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return cfg


def head_revision() -> str:
    return ScriptDirectory.from_config(alembic_config("sqlite://")).get_current_head() or ""


def current_revision(engine: Engine) -> str | None:
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def check_migrated(url: str) -> None:
    """Raise ConfigError unless the database is at the latest migration."""
    current, head = current_revision(get_engine(url)), head_revision()
    if current != head:
        raise ConfigError(
            f"database {make_url(url).render_as_string(hide_password=True)} is at revision {current or 'none'}, "
            f"the code needs {head}: run `alembic upgrade head` (or the compose `migrate` service)"
        )


def upgrade(url: str) -> None:
    """Run the Alembic migrations up to head (an explicit step, never implicit in the API)."""
    command.upgrade(alembic_config(url), "head")
