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
    """The environment of the worker `diffopt serve` starts: this process's, with the data folder it serves and
    this process as the parent it must not outlive (worker.lifeline)."""
    return {**os.environ, "DIFFOPT_DATA_DIR": str(settings.data_dir), "DIFFOPT_PARENT_PID": str(os.getpid())}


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


class Stop(BaseException):
    """SIGTERM or SIGINT reached `diffopt serve` (uvicorn stops first, then re-raises the signal to us)."""


def _raise_stop(signum: int, _frame: object) -> None:
    raise Stop(signum)


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from app.main import create_app

    logging.basicConfig(level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("alembic").setLevel(logging.WARNING)  # the readiness check reads the revision often
    settings = cli_settings(args.data_dir)
    _prepare_database(settings)
    check_api_workers(settings, args.api_workers)
    app = create_app(settings)  # also in the parent of --api-workers N: it refuses a bad database before any fork
    for sig in (signal.SIGTERM, signal.SIGINT):  # uvicorn restores these after its graceful stop, then raises
        signal.signal(sig, _raise_stop)
    worker = None
    if args.workers > 0:
        worker = start_worker(settings, args.workers)
    print(f"diffopt serve: API on http://{args.host}:{args.port} (docs at /docs), {args.api_workers} API "
          f"process(es), {args.workers} worker process(es), "
          f"database {make_url(settings.resolved_database_url).render_as_string(hide_password=True)}",
          file=sys.stderr, flush=True)
    options = {"host": args.host, "port": args.port, "log_level": args.log_level.lower(),
               "access_log": args.access_log}
    try:
        if args.api_workers > 1:  # each process builds its app from the environment (the factory's settings)
            os.environ["DIFFOPT_DATA_DIR"] = str(settings.data_dir)
            uvicorn.run("app.main:create_app", factory=True, workers=args.api_workers, **options)
        else:
            uvicorn.run(app, **options)
    except Stop:
        pass
    finally:
        if worker is not None:
            stop_worker(worker, settings, args.stop_grace)
    return 0


def check_api_workers(settings: ApiSettings, n: int) -> None:
    """Several API processes need a database they can share: PostgreSQL, or a SQLite file (WAL journal, set on
    every connection by service.db.session), never an in-memory SQLite database."""
    if n < 1:
        raise ConfigError(f"--api-workers must be 1 or more, not {n}")
    url = make_url(settings.resolved_database_url)
    if n > 1 and url.get_backend_name() == "sqlite" and url.database in (None, "", ":memory:"):
        raise ConfigError("--api-workers above 1 needs a database file (an in-memory SQLite database is per process)")


def worker_pidfile(settings: ApiSettings) -> Path:
    return settings.data_dir / "worker.pid"


def start_worker(settings: ApiSettings, concurrency: int) -> subprocess.Popen:
    """Start the worker in a process group of its own (a terminal's Ctrl-C reaches serve, which stops it), after
    stopping a worker an earlier `diffopt serve` of this data folder left behind."""
    stop_stale_worker(worker_pidfile(settings))
    worker = subprocess.Popen(worker_command(concurrency, settings.task_queue), env=worker_env(settings),
                              start_new_session=True)
    worker_pidfile(settings).parent.mkdir(parents=True, exist_ok=True)
    worker_pidfile(settings).write_text(f"{worker.pid}\n")
    return worker


def stop_stale_worker(pidfile: Path) -> None:
    """Kill the process group of the worker named in `pidfile`, if that process is still a Celery worker."""
    try:
        pid = int(pidfile.read_text().split()[0])
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except (OSError, ValueError, IndexError):
        return
    if b"worker.celery_app" not in cmdline:
        return  # the pid was reused by some other process: leave it alone
    print(f"diffopt serve: stopping worker {pid} left by an earlier run", file=sys.stderr, flush=True)
    _signal_group(pid, signal.SIGKILL)


def _signal_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def stop_worker(worker: subprocess.Popen, settings: ApiSettings, grace_s: float) -> None:
    """Warm shutdown (SIGTERM: the worker finishes its current job) for `grace_s`, then a cold one (SIGQUIT: the
    job is interrupted and re-queued at the front), then SIGKILL of the worker's whole process group."""
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, _raise_stop)  # a second Ctrl-C or SIGTERM skips the waiting
    try:
        for sig, wait_s in ((signal.SIGTERM, grace_s), (signal.SIGQUIT, 10.0)):
            if worker.poll() is not None:
                break
            worker.send_signal(sig)
            try:
                worker.wait(timeout=wait_s)
            except subprocess.TimeoutExpired:
                continue
    except Stop:
        pass
    finally:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, signal.SIG_IGN)  # nothing may interrupt the last clean-up
        _signal_group(worker.pid, signal.SIGKILL)  # pool processes left behind, if any
        worker.wait()
        worker_pidfile(settings).unlink(missing_ok=True)


def register_serve(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("serve", help="run the job service (API + worker) on this machine")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--workers", type=int, default=1, help="worker processes (jobs at a time); 0 = API only")
    p.add_argument("--api-workers", type=int, default=1,
                   help="API processes sharing the port (SQLite in WAL mode or PostgreSQL); default 1")
    p.add_argument("--access-log", action="store_true",
                   help="log every request (uvicorn's access log; off by default: /metrics still counts them)")
    p.add_argument("--data-dir", help="data folder (database, broker, uploads); default: DIFFOPT_DATA_DIR")
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    p.add_argument("--stop-grace", type=float, default=30.0,
                   help="seconds a running job may take to finish when serve stops (then it is re-queued)")
    p.set_defaults(func=_serve)
