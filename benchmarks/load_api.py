"""Load check of the job API: N concurrent status polls and M concurrent uploads against a local server.

    python benchmarks/load_api.py --polls 200 --uploads 20

Starts `diffopt serve --workers 0` (the embedded default: SQLite, SQLite broker, local uploads) on a temporary
data folder unless --url is given, creates an API key, and prints p50/p99/max latency (milliseconds) per phase as
a Markdown table. Uploads are a real video from the shared data (validated with OpenCV on the way in).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
DEFAULT_VIDEO = Path(os.environ.get("DIFFOPT_SHARED_DATA", REPO.parent / "shared" / "data")) / "videos" / \
    "walker_follow.mp4"


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q / 100 * (len(ordered) - 1))))]


async def timed(coro) -> tuple[float, int]:  # noqa: ANN001
    t0 = time.perf_counter()
    r = await coro
    return (time.perf_counter() - t0) * 1000.0, r.status_code


async def phase(n: int, make) -> tuple[list[float], dict[int, int], float]:  # noqa: ANN001
    t0 = time.perf_counter()
    results = await asyncio.gather(*(timed(make(i)) for i in range(n)))
    wall = time.perf_counter() - t0
    codes: dict[int, int] = {}
    for _, c in results:
        codes[c] = codes.get(c, 0) + 1
    return [ms for ms, _ in results], codes, wall


async def run(url: str, key: str, polls: int, uploads: int, video: bytes) -> list[tuple]:
    h = {"X-API-Key": key}
    limits = httpx.Limits(max_connections=max(polls, uploads) + 10, max_keepalive_connections=0)
    async with httpx.AsyncClient(base_url=url, timeout=300, limits=limits) as c:
        r = await c.post("/v1/jobs", headers=h, files={"file": ("warm.mp4", video)}, data={"preset": "fast"})
        r.raise_for_status()
        job_id = r.json()["id"]
        rows = []
        ms, codes, wall = await phase(polls, lambda i: c.get(f"/v1/jobs/{job_id}", headers=h))
        rows.append((f"{polls} concurrent GET /v1/jobs/{{id}}", ms, codes, wall))
        ms, codes, wall = await phase(uploads, lambda i: c.post(
            "/v1/jobs", headers=h, files={"file": (f"v{i}.mp4", video)}, data={"preset": "fast"}))
        rows.append((f"{uploads} concurrent POST /v1/jobs ({len(video) / 1e6:.1f} MB video)", ms, codes, wall))
    return rows


def start_server(data: Path, port: int) -> tuple[subprocess.Popen, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("DIFFOPT_") and k not in ("DATABASE_URL", "BROKER_URL")}
    env.update(DIFFOPT_DATA_DIR=str(data), DIFFOPT_MAX_ACTIVE_JOBS_PER_KEY="100000", PYTHONPATH=str(REPO))
    cli = [sys.executable, "-m", "diffopt_core.cli"]
    out = subprocess.run([*cli, "keys", "create", "--name", "load"], env=env, capture_output=True, text=True, check=True)
    key = out.stdout.split()[-1]
    proc = subprocess.Popen([*cli, "serve", "--port", str(port), "--workers", "0", "--log-level", "WARNING"],
                            env=env, start_new_session=True)
    for _ in range(300):
        try:
            if httpx.get(f"http://127.0.0.1:{port}/readyz", timeout=2).status_code == 200:
                return proc, key
        except httpx.TransportError:
            time.sleep(0.3)
    proc.kill()
    raise RuntimeError("server did not start")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--polls", type=int, default=200)
    ap.add_argument("--uploads", type=int, default=20)
    ap.add_argument("--video", type=Path, default=DEFAULT_VIDEO)
    ap.add_argument("--url", help="an already running server (then --key is needed)")
    ap.add_argument("--key")
    args = ap.parse_args()
    video = args.video.read_bytes()
    proc = None
    with tempfile.TemporaryDirectory(prefix="diffopt-load-") as tmp:
        if args.url:
            url, key = args.url, args.key
        else:
            with socket.socket() as s:
                s.bind(("127.0.0.1", 0))
                port = s.getsockname()[1]
            proc, key = start_server(Path(tmp), port)
            url = f"http://127.0.0.1:{port}"
        try:
            rows = asyncio.run(run(url, key, args.polls, args.uploads, video))
        finally:
            if proc is not None:
                os.killpg(proc.pid, signal.SIGTERM)
                proc.wait(timeout=60)
    print("| phase | p50 ms | p99 ms | max ms | mean ms | wall s | statuses |")
    print("|---|---|---|---|---|---|---|")
    for name, ms, codes, wall in rows:
        print(f"| {name} | {percentile(ms, 50):.0f} | {percentile(ms, 99):.0f} | {max(ms):.0f} | "
              f"{statistics.fmean(ms):.0f} | {wall:.2f} | {codes} |")
    return 0 if all(set(codes) <= {200, 202} for _, _, codes, _ in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
