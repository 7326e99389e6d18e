"""Load check of the job API: sustained pollers, a burst of polls and concurrent uploads against `diffopt serve`.

    python benchmarks/load_api.py                                   # embedded default (SQLite), one API process
    python benchmarks/load_api.py --api-workers 2 --postgres postgresql://postgres@127.0.0.1:5432/test \\
        --redis redis://127.0.0.1:6379/0                            # PostgreSQL + Redis

Starts `diffopt serve --workers 0` on a temporary data folder (with `--postgres`: on a fresh database created
beside the given one and dropped after), creates an API key and one queued job (so each poll also counts the
queue ahead), then runs three phases and prints them as a Markdown table:

- sustained: `--pollers` clients (200), each on its own keep-alive connection, polling GET /v1/jobs/{id} once a
  second for `--seconds` (30); client i sends at t0 + i/pollers + k seconds, after one such second of warm-up
  that is not recorded (the server's threads and database connections open on first use);
- burst: `--burst` polls (200) sent at one instant, one per connection;
- uploads: `--uploads` (20) concurrent POST /v1/jobs of a real video (validated with OpenCV on the way in).

Latency is measured from the **scheduled** send time to the last byte of the answer, so a client that falls
behind (a slow server) counts its wait. The client is raw asyncio sockets (one process, no HTTP library on the
hot path); its CPU time is printed beside the server's (all of serve's processes, from /proc), both as % of one
core over the phase, with the load average, so a saturated client or a busy machine shows in the table.
Exit status 1 when a request failed or `--max-p99-ms` was exceeded by the sustained phase.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_VIDEO = Path(os.environ.get("DIFFOPT_SHARED_DATA", REPO.parent / "shared" / "data")) / "videos" / \
    "walker_follow.mp4"
CLK_TCK = os.sysconf("SC_CLK_TCK")


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q / 100 * (len(ordered) - 1))))] if ordered else float("nan")


class Conn:
    """One keep-alive HTTP/1.1 connection speaking just enough of the protocol for these requests."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer

    @classmethod
    async def open(cls, host: str, port: int) -> Conn:
        return cls(*await asyncio.open_connection(host, port))

    async def request(self, raw: bytes) -> tuple[int, bytes]:
        self.writer.write(raw)
        head = await self.reader.readuntil(b"\r\n\r\n")
        lines = head.split(b"\r\n")
        status = int(lines[0].split()[1])
        length = 0
        for line in lines[1:]:
            name, _, value = line.partition(b":")
            if name.strip().lower() == b"content-length":
                length = int(value)
        body = await self.reader.readexactly(length) if length else b""
        return status, body

    def close(self) -> None:
        self.writer.close()


@dataclass
class Phase:
    name: str
    latencies_ms: list[float] = field(default_factory=list)
    statuses: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    client_cpu_s: float = 0.0
    server_cpu_s: float = 0.0

    def record(self, ms: float, status: int | str) -> None:
        self.latencies_ms.append(ms)
        self.statuses[str(status)] = self.statuses.get(str(status), 0) + 1

    @property
    def errors(self) -> int:
        return sum(n for s, n in self.statuses.items() if s not in ("200", "202"))


def tree_cpu_s(root: int) -> float:
    """utime + stime of `root` and every live descendant (seconds)."""
    parents: dict[int, int] = {}
    ticks: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents[int(entry.name)] = int(fields[1])
        ticks[int(entry.name)] = int(fields[11]) + int(fields[12])
    total, todo, seen = 0, [root], set()
    while todo:
        pid = todo.pop()
        if pid in seen:
            continue
        seen.add(pid)
        total += ticks.get(pid, 0)
        todo.extend(p for p, parent in parents.items() if parent == pid)
    return total / CLK_TCK


async def measured(phase: Phase, server_pid: int | None, work) -> None:  # noqa: ANN001
    c0, s0, t0 = time.process_time(), tree_cpu_s(server_pid) if server_pid else 0.0, time.perf_counter()
    await work
    phase.wall_s = time.perf_counter() - t0
    phase.client_cpu_s = time.process_time() - c0
    phase.server_cpu_s = (tree_cpu_s(server_pid) - s0) if server_pid else float("nan")


def get_request(host: str, path: str, key: str) -> bytes:
    return f"GET {path} HTTP/1.1\r\nHost: {host}\r\nX-API-Key: {key}\r\nAccept: */*\r\n\r\n".encode()


def upload_request(host: str, key: str, video: bytes, name: str) -> bytes:
    boundary = uuid.uuid4().hex
    body = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"preset\"\r\n\r\nfast\r\n"
            f"--{boundary}\r\nContent-Disposition: form-data; name=\"file\"; filename=\"{name}\"\r\n"
            f"Content-Type: application/octet-stream\r\n\r\n").encode() + video + f"\r\n--{boundary}--\r\n".encode()
    head = (f"POST /v1/jobs HTTP/1.1\r\nHost: {host}\r\nX-API-Key: {key}\r\nContent-Length: {len(body)}\r\n"
            f"Content-Type: multipart/form-data; boundary={boundary}\r\n\r\n").encode()
    return head + body


async def timed(conn: Conn, raw: bytes, due: float, phase: Phase | None) -> None:
    """Send `raw` at perf_counter time `due`; record the latency from `due` (not from the actual send) in
    `phase` (None: a warm-up request, not recorded)."""
    delay = due - time.perf_counter()
    if delay > 0:
        await asyncio.sleep(delay)
    try:
        status, _ = await conn.request(raw)
    except (OSError, asyncio.IncompleteReadError, ValueError) as exc:
        status = exc.__class__.__name__
    if phase is not None:
        phase.record((time.perf_counter() - due) * 1000.0, status)


async def sustained(host: str, port: int, raw: bytes, pollers: int, seconds: int, phase: Phase) -> None:
    conns = await asyncio.gather(*(Conn.open(host, port) for _ in range(pollers)))
    t0 = time.perf_counter() + 0.5

    async def client(i: int, conn: Conn) -> None:
        for k in range(-1, seconds):  # the first second warms the server up (threads, connections): not recorded
            await timed(conn, raw, t0 + i / pollers + k + 1, phase if k >= 0 else None)

    try:
        await asyncio.gather(*(client(i, c) for i, c in enumerate(conns)))
    finally:
        for c in conns:
            c.close()


async def burst(host: str, port: int, make_raw, n: int, phase: Phase) -> None:  # noqa: ANN001
    conns = await asyncio.gather(*(Conn.open(host, port) for _ in range(n)))
    due = time.perf_counter() + 0.2
    try:
        await asyncio.gather(*(timed(c, make_raw(i), due, phase) for i, c in enumerate(conns)))
    finally:
        for c in conns:
            c.close()


async def run(host: str, port: int, key: str, args: argparse.Namespace, server_pid: int | None) -> list[Phase]:
    video = args.video.read_bytes()
    conn = await Conn.open(host, port)
    status, body = await conn.request(upload_request(host, key, video, "first.mp4"))
    conn.close()
    if status != 202:
        raise RuntimeError(f"the first upload got {status}: {body[:300]!r}")
    poll = get_request(host, f"/v1/jobs/{json.loads(body)['id']}", key)
    phases = [Phase(f"sustained: {args.pollers} pollers x 1/s for {args.seconds} s, GET /v1/jobs/{{id}}"),
              Phase(f"burst: {args.burst} GET /v1/jobs/{{id}} at once"),
              Phase(f"uploads: {args.uploads} concurrent POST /v1/jobs ({len(video) / 1e6:.1f} MB video)")]
    await measured(phases[0], server_pid, sustained(host, port, poll, args.pollers, args.seconds, phases[0]))
    await measured(phases[1], server_pid, burst(host, port, lambda i: poll, args.burst, phases[1]))
    await measured(phases[2], server_pid, burst(
        host, port, lambda i: upload_request(host, key, video, f"v{i}.mp4"), args.uploads, phases[2]))
    return phases


def server_env(data: Path, database_url: str | None, broker_url: str | None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if not k.startswith("DIFFOPT_") and k not in ("DATABASE_URL", "BROKER_URL", "UPLOAD_DIR")}
    env.update(DIFFOPT_DATA_DIR=str(data), DIFFOPT_MAX_ACTIVE_JOBS_PER_KEY="100000", PYTHONPATH=str(REPO),
               DIFFOPT_TASK_QUEUE=f"load-{os.getpid()}")  # no real worker takes these jobs
    if database_url:
        env["DATABASE_URL"] = database_url
    if broker_url:
        env["BROKER_URL"] = broker_url
    return env


def start_server(env: dict[str, str], port: int, api_workers: int, log: Path) -> tuple[subprocess.Popen, str]:
    cli = [sys.executable, "-m", "diffopt_core.cli"]
    if "DATABASE_URL" in env:  # a server database: migrate it the explicit way (serve refuses an unmigrated one)
        subprocess.run([sys.executable, "-c", "import sys; from service.db.session import upgrade; "
                        "upgrade(sys.argv[1])", env["DATABASE_URL"]], env=env, check=True, cwd=REPO)
    out = subprocess.run([*cli, "keys", "create", "--name", "load"], env=env, capture_output=True, text=True,
                         check=True)
    key = out.stdout.split()[-1]
    proc = subprocess.Popen([*cli, "serve", "--port", str(port), "--workers", "0", "--api-workers",
                             str(api_workers), "--log-level", "WARNING"],
                            env=env, start_new_session=True, stdout=log.open("ab"), stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=2) as s:
                s.sendall(b"GET /readyz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
                if s.recv(64).startswith(b"HTTP/1.1 200"):
                    return proc, key
        except OSError:
            pass
        time.sleep(0.3)
    proc.kill()
    raise RuntimeError("server did not start:\n" + log.read_text()[-3000:])


def temp_database(admin_url: str) -> tuple[str, callable]:  # type: ignore[valid-type]
    """A fresh PostgreSQL database beside `admin_url`'s, and the function that drops it."""
    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url

    name = f"diffopt_load_{os.getpid()}"
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))

    def drop() -> None:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()

    return make_url(admin_url).set(database=name).render_as_string(hide_password=False), drop


def table(phases: list[Phase], load: tuple[tuple[float, ...], tuple[float, ...]]) -> str:
    rows = ["| phase | requests | p50 ms | p99 ms | max ms | req/s | statuses | client CPU | server CPU |",
            "|---|---|---|---|---|---|---|---|---|"]
    for p in phases:
        ms = p.latencies_ms
        rows.append(f"| {p.name} | {len(ms)} | {percentile(ms, 50):.1f} | {percentile(ms, 99):.1f} | "
                    f"{max(ms):.1f} | {len(ms) / p.wall_s:.0f} | {p.statuses} | "
                    f"{100 * p.client_cpu_s / p.wall_s:.0f} % | {100 * p.server_cpu_s / p.wall_s:.0f} % |")
    before, after = load
    rows.append(f"\nload average (1, 5, 15 min) before: {before[0]:.2f} {before[1]:.2f} {before[2]:.2f}, "
                f"after: {after[0]:.2f} {after[1]:.2f} {after[2]:.2f}; {os.cpu_count()} CPUs")
    return "\n".join(rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pollers", type=int, default=200)
    ap.add_argument("--seconds", type=int, default=30)
    ap.add_argument("--burst", type=int, default=200)
    ap.add_argument("--uploads", type=int, default=20)
    ap.add_argument("--api-workers", type=int, default=1)
    ap.add_argument("--video", type=Path, default=DEFAULT_VIDEO)
    ap.add_argument("--postgres", help="admin URL of a PostgreSQL server: the run uses a fresh database on it")
    ap.add_argument("--redis", help="broker URL, e.g. redis://127.0.0.1:6379/0 (default: the embedded broker)")
    ap.add_argument("--url", help="an already running server, http://HOST:PORT (then --key is needed)")
    ap.add_argument("--key")
    ap.add_argument("--max-p99-ms", type=float, help="fail when the sustained phase's p99 is above this")
    args = ap.parse_args()
    proc, drop = None, None
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="diffopt-load-") as tmp:
        try:
            if args.url:
                host, port = args.url.removeprefix("http://").rstrip("/").split(":")
                port, key = int(port), args.key
            else:
                database_url = None
                if args.postgres:
                    database_url, drop = temp_database(args.postgres)
                with socket.socket() as s:
                    s.bind(("127.0.0.1", 0))
                    host, port = "127.0.0.1", s.getsockname()[1]
                env = server_env(Path(tmp), database_url, args.redis)
                proc, key = start_server(env, port, args.api_workers, Path(tmp) / "serve.log")
            phases = asyncio.run(run(host, port, key, args, proc.pid if proc else None))
        finally:
            if proc is not None:
                os.killpg(proc.pid, signal.SIGTERM)
                proc.wait(timeout=60)
            if drop is not None:
                drop()
    print(table(phases, (load_before, os.getloadavg())))
    failed = any(p.errors for p in phases)
    if args.max_p99_ms is not None and percentile(phases[0].latencies_ms, 99) > args.max_p99_ms:
        failed = True
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
