"""`diffopt serve` (API + worker on one machine) and `diffopt keys` (API key management).

Both read the service settings from the environment (DATABASE_URL, BROKER_URL, DIFFOPT_*). On the embedded SQLite
default they migrate the database explicitly (and say so); on a server database they refuse an unmigrated one.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from sqlalchemy import select
from sqlalchemy.engine import make_url

from diffopt_core.errors import ConfigError

if TYPE_CHECKING:
    from app.settings import ApiSettings


def cli_settings(data_dir: str | None) -> ApiSettings:
    """The environment's settings, with `--data-dir` (when given) in place of DIFFOPT_DATA_DIR."""
    from app.settings import ApiSettings, get_settings

    return ApiSettings(data_dir=Path(data_dir).resolve()) if data_dir else get_settings()


def worker_env(settings: ApiSettings) -> dict[str, str]:
    """The environment of the worker `diffopt serve` starts: this process's, with the data folder it serves."""
    return {**os.environ, "DIFFOPT_DATA_DIR": str(settings.data_dir)}


def _prepare_database(settings: ApiSettings) -> None:
    from service.db.session import check_migrated, current_revision, get_engine, head_revision, upgrade

    url = settings.resolved_database_url
    if make_url(url).get_backend_name() == "sqlite":
        if current_revision(get_engine(url)) != head_revision():
            print(f"diffopt: migrating {make_url(url).database} to revision {head_revision()}", file=sys.stderr)
            upgrade(url)
    check_migrated(url)


def _keys(args: argparse.Namespace) -> int:
    from app.auth import create_key
    from service.db.models import ApiKey, utcnow
    from service.db.session import session_scope

    settings = cli_settings(args.data_dir)
    _prepare_database(settings)
    with session_scope(settings.resolved_database_url) as s:
        if args.keys_command == "create":
            try:
                row, key = create_key(s, args.name)
            except ValueError as exc:
                raise ConfigError(str(exc)) from None
            print(f"Created API key {row.name!r} (id {row.id}); it is shown only once: {key}")
        elif args.keys_command == "list":
            for row in s.scalars(select(ApiKey).order_by(ApiKey.id)):
                state = f"revoked {row.revoked_at:%Y-%m-%d}" if row.revoked_at else "active"
                print(f"{row.id}\t{row.name}\tdk_{row.prefix}_...\t{row.created_at:%Y-%m-%d %H:%M}\t{state}")
        else:
            row = s.get(ApiKey, args.id)
            if row is None:
                raise ConfigError(f"no API key with id {args.id}")
            row.revoked_at = row.revoked_at or utcnow()
            print(f"Revoked API key {row.name!r} (id {row.id})")
    return 0


def register_keys(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("keys", help="manage API keys of the job service")
    p.add_argument("--data-dir", help="data folder of the embedded service (default: DIFFOPT_DATA_DIR)")
    sub = p.add_subparsers(dest="keys_command", required=True)
    c = sub.add_parser("create", help="create a key; the key is the last word printed")
    c.add_argument("--name", required=True, help="who the key is for, e.g. lab-a")
    sub.add_parser("list", help="list keys (never their secrets)")
    r = sub.add_parser("revoke", help="revoke a key by id")
    r.add_argument("id", type=int)
    p.set_defaults(func=_keys)


def worker_command(concurrency: int, queue: str, loglevel: str = "INFO") -> list[str]:
    return [sys.executable, "-m", "celery", "-A", "worker.celery_app", "worker", "--pool", "prefork",
            "--concurrency", str(concurrency), "--queues", queue, "--loglevel", loglevel,
            "--hostname", f"diffopt-{os.getpid()}@%h", "--without-gossip", "--without-mingle", "--without-heartbeat"]


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from app.main import create_app

    logging.basicConfig(level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("alembic").setLevel(logging.WARNING)  # the readiness check reads the revision often
    settings = cli_settings(args.data_dir)
    _prepare_database(settings)
    app = create_app(settings)
    worker = None
    if args.workers > 0:
        worker = subprocess.Popen(worker_command(args.workers, settings.task_queue), env=worker_env(settings))
    print(f"diffopt serve: API on http://{args.host}:{args.port} (docs at /docs), {args.workers} worker "
          f"process(es), database {make_url(settings.resolved_database_url).render_as_string(hide_password=True)}",
          file=sys.stderr, flush=True)
    try:
        uvicorn.run(app, host=args.host, port=args.port, log_level=args.log_level.lower())
    finally:
        if worker is not None and worker.poll() is None:
            worker.send_signal(signal.SIGTERM)  # warm shutdown: unacked jobs go back to the queue
            try:
                worker.wait(timeout=60)
            except subprocess.TimeoutExpired:
                worker.kill()
                worker.wait()
    return 0


def register_serve(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("serve", help="run the job service (API + worker) on this machine")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--workers", type=int, default=1, help="worker processes (jobs at a time); 0 = API only")
    p.add_argument("--data-dir", help="data folder (database, broker, uploads); default: DIFFOPT_DATA_DIR")
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    p.set_defaults(func=_serve)
