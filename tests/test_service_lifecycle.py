"""Process hygiene of `diffopt serve`: a SIGTERM (or SIGINT) to it stops its Celery worker and the worker's pool
processes; a SIGKILL of it makes the worker exit by itself (parent death); so a restart finds no stale worker.
Processes are read from /proc (Linux)."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import httpx
import pytest

from test_service_embedded import Serve, diffopt, env_for, free_port

pytestmark = [pytest.mark.service, pytest.mark.slow]


def _stat(pid: int) -> tuple[int, str] | None:
    """(parent pid, start time) of a live process, None when it is gone (or a zombie)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return None if fields[0] == "Z" else (int(fields[1]), fields[19])


def descendants(root: int) -> dict[int, str]:
    """Every live process below `root`, with its start time (so a reused pid is not taken for it)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (st := _stat(int(entry.name))) is not None:
            children.setdefault(st[0], []).append(int(entry.name))
    out, todo = {}, list(children.get(root, []))
    while todo:
        pid = todo.pop()
        if (st := _stat(pid)) is not None:
            out[pid] = st[1]
            todo.extend(children.get(pid, []))
    return out


def alive(procs: dict[int, str]) -> dict[int, str]:
    return {pid: start for pid, start in procs.items() if (st := _stat(pid)) is not None and st[1] == start}


def wait_gone(procs: dict[int, str], timeout_s: float) -> dict[int, str]:
    deadline = time.monotonic() + timeout_s
    while (left := alive(procs)) and time.monotonic() < deadline:
        time.sleep(0.2)
    return left


def serve_with_worker(tmp_path: Path) -> tuple[Serve, dict[int, str]]:
    served = Serve(env_for(tmp_path / "data"), free_port(), workers=1, log=tmp_path / "serve.log")
    procs = descendants(served.proc.pid)
    assert len(procs) >= 2, procs  # the worker's main process and its pool process
    return served, procs


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_to_serve_stops_its_worker(tmp_path: Path, sig: int) -> None:
    served, procs = serve_with_worker(tmp_path)
    try:
        os.kill(served.proc.pid, sig)  # to serve alone, as `kill PID` or systemd sends it
        assert served.proc.wait(timeout=60) == 0
        assert wait_gone(procs, 5) == {}, (tmp_path / "serve.log").read_text()[-3000:]
        assert not (tmp_path / "data" / "worker.pid").exists()
    finally:
        for pid in alive(procs):
            os.kill(pid, signal.SIGKILL)
        served.stop()


def test_a_worker_whose_serve_was_killed_exits_and_a_restart_finds_none(tmp_path: Path) -> None:
    served, procs = serve_with_worker(tmp_path)
    try:
        os.kill(served.proc.pid, signal.SIGKILL)  # no clean-up can run in serve
        served.proc.wait(timeout=10)
        assert wait_gone(procs, 10) == {}, (tmp_path / "serve.log").read_text()[-3000:]
        # The worker saw it and shut down cold: the kernel's parent-death signal or the lifeline's poll, whichever
        # comes first (only the poll logs "the parent process ... is gone"; both end in Celery's cold shutdown).
        assert b"Cold shutdown" in (tmp_path / "serve.log").read_bytes()
        again = Serve(env_for(tmp_path / "data"), free_port(), workers=1, log=tmp_path / "restart.log")
        try:
            assert len(descendants(again.proc.pid)) >= 2
        finally:
            again.stop()
    finally:
        for pid in alive(procs):
            os.kill(pid, signal.SIGKILL)
        served.stop()


def test_several_api_processes_share_the_database_and_stop_with_serve(tmp_path: Path) -> None:
    env = env_for(tmp_path / "data")
    out = subprocess.run(diffopt("keys", "create", "--name", "lab-a", env=env), env=env, capture_output=True,
                         text=True, check=True)
    headers = {"X-API-Key": out.stdout.split()[-1]}
    served = Serve(env, free_port(), 0, tmp_path / "serve.log", "--api-workers", "2")
    procs = descendants(served.proc.pid)
    try:
        assert sum("spawn_main" in Path(f"/proc/{pid}/cmdline").read_text() for pid in procs) == 2, procs
        for _ in range(20):  # new connections: the kernel spreads them over both processes
            assert httpx.get(served.url + "/v1/jobs", headers=headers, timeout=10).json()["items"] == []
        os.kill(served.proc.pid, signal.SIGTERM)
        assert served.proc.wait(timeout=60) == 0
        assert wait_gone(procs, 5) == {}, (tmp_path / "serve.log").read_text()[-3000:]
    finally:
        for pid in alive(procs):
            os.kill(pid, signal.SIGKILL)
        served.stop()
