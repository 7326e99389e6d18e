"""The embedded default, as a user runs it: `diffopt keys create`, then `diffopt serve` (SQLite database, kombu's
SQLAlchemy transport on SQLite as the broker, local uploads; nothing to install). A job queued while no worker
runs survives a restart of the service and is then run, polled and downloaded."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from conftest import REPO_ROOT, bundle_bytes
from diffopt_core.io.motion import load_motion

pytestmark = pytest.mark.service
TINY = json.dumps({"fast": {"iters": {"warmup": 6, "guidance": 3, "finetune": 3}}})


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def env_for(data_dir: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if not k.startswith("DIFFOPT_") and k not in ("DATABASE_URL", "BROKER_URL", "UPLOAD_DIR")}
    env.update(DIFFOPT_DATA_DIR=str(data_dir), DIFFOPT_FIT_OVERRIDES=TINY, DIFFOPT_TORCH_THREADS="1",
               DIFFOPT_HEARTBEAT_INTERVAL_S="0.5", PYTHONPATH=str(REPO_ROOT))
    return env


def diffopt(*args: str, env: dict) -> list[str]:
    return [sys.executable, "-m", "diffopt_core.cli", *args]


class Serve:
    def __init__(self, env: dict, port: int, workers: int, log: Path, *extra: str) -> None:
        self.log, self.url = log, f"http://127.0.0.1:{port}"
        self.fh = log.open("ab")
        self.proc = subprocess.Popen(diffopt("serve", "--port", str(port), "--workers", str(workers), *extra,
                                             env=env),
                                     cwd=REPO_ROOT, env=env, stdout=self.fh, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        deadline = time.monotonic() + 90
        while True:
            try:
                if httpx.get(self.url + "/readyz", timeout=2).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError("diffopt serve did not become ready:\n" + log.read_text()[-4000:])
            time.sleep(0.3)
        if workers:
            while b" ready." not in log.read_bytes():
                if time.monotonic() > deadline:
                    raise AssertionError("the worker did not start:\n" + log.read_text()[-4000:])
                time.sleep(0.3)

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self.fh.close()


def poll(url: str, headers: dict, job_id: str, log: Path, timeout: float = 180) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = httpx.get(f"{url}/v1/jobs/{job_id}", headers=headers, timeout=10).json()
        if job["status"] in ("succeeded", "failed", "canceled"):
            return job
        time.sleep(0.3)
    raise AssertionError(f"job {job_id} still {job['status']}:\n{log.read_text()[-4000:]}")


async def concurrent_polls(url: str, headers: dict, job_id: str, n: int) -> list[int]:
    limits = httpx.Limits(max_connections=n, max_keepalive_connections=0)
    async with httpx.AsyncClient(base_url=url, timeout=120, limits=limits) as c:
        rs = await asyncio.gather(*(c.get(f"/v1/jobs/{job_id}", headers=headers) for _ in range(n)))
    return [r.status_code for r in rs]


@pytest.mark.slow
def test_keys_cli_then_serve_survives_a_restart_with_a_queued_job(tmp_path: Path) -> None:
    data = tmp_path / "diffopt-data"
    env = env_for(data)
    created = subprocess.run(diffopt("keys", "create", "--name", "lab-a", env=env), cwd=REPO_ROOT, env=env,
                             capture_output=True, text=True, timeout=120)
    assert created.returncode == 0, created.stderr
    key = created.stdout.split()[-1]
    assert key.startswith("dk_") and (data / "diffopt.sqlite3").is_file()
    h = {"X-API-Key": key}
    port, log = free_port(), tmp_path / "serve.log"

    api_only = Serve(env, port, workers=0, log=log)
    try:
        r = httpx.post(api_only.url + "/v1/jobs", headers=h, files={"file": ("walk.npz", bundle_bytes(frames=14))},
                       data={"preset": "fast", "exports": "npz,bvh"}, timeout=60)
        assert r.status_code == 202, r.text
        job_id = r.json()["id"]
    finally:
        api_only.stop()
    assert (data / "broker.sqlite3").is_file() and (data / "uploads" / f"{job_id}.npz").is_file()

    served = Serve(env, port, workers=1, log=log)
    try:
        done = poll(served.url, h, job_id, log)
        assert done["status"] == "succeeded", done
        arts = httpx.get(f"{served.url}/v1/jobs/{job_id}/artifacts", headers=h).json()["items"]
        assert {a["name"] for a in arts} == {"motion.npz", "motion.bvh", "motion.bvh.json"}
        npz = httpx.get(f"{served.url}/v1/jobs/{job_id}/artifacts/motion.npz", headers=h)
        assert npz.status_code == 200 and npz.headers["content-type"] == "application/x-npz"
        (tmp_path / "motion.npz").write_bytes(npz.content)
        motion = load_motion(tmp_path / "motion.npz")
        assert motion.root_trans.shape == (14, 3) and motion.local_rotmats.shape == (14, 22, 3, 3)
        bvh = httpx.get(f"{served.url}/v1/jobs/{job_id}/artifacts/motion.bvh", headers=h).text
        assert bvh.startswith("HIERARCHY") and "Frames: 14" in bvh
        assert not (data / "uploads" / f"{job_id}.npz").exists()
        r = httpx.post(served.url + "/v1/jobs", headers=h, files={"file": ("b.npz", bundle_bytes(frames=8))},
                       data={"preset": "fast", "exports": "npz"}, timeout=60)
        assert r.status_code == 202
        assert poll(served.url, h, r.json()["id"], log)["status"] == "succeeded"
        assert "diffopt_jobs{status=\"succeeded\"} 2.0" in httpx.get(served.url + "/metrics").text
        codes = asyncio.run(concurrent_polls(served.url, h, job_id, 150))  # > threadpool (40) and pool (64)
        assert codes == [200] * 150
    finally:
        served.stop()


def test_keys_list_and_revoke(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    from app.settings import get_settings
    from diffopt_core.cli import main

    for name in ("DATABASE_URL", "BROKER_URL"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("DIFFOPT_DATA_DIR", str(tmp_path))
    get_settings.cache_clear()
    try:
        assert main(["keys", "create", "--name", "lab-a"]) == 0
        key = capsys.readouterr().out.split()[-1]
        assert main(["keys", "list"]) == 0
        out = capsys.readouterr().out
        assert "lab-a" in out and key not in out and key[:11] in out  # the prefix is shown, never the secret
        assert main(["keys", "revoke", "1"]) == 0 and "Revoked" in capsys.readouterr().out
        assert main(["keys", "revoke", "7"]) == 2 and "no API key with id 7" in capsys.readouterr().err
        assert main(["keys", "create", "--name", " "]) == 2
        from app.auth import lookup_key
        from service.db.session import session_scope

        with session_scope(get_settings().resolved_database_url) as s:
            assert lookup_key(s, key) is None  # revoked
    finally:
        get_settings.cache_clear()


def test_the_data_dir_flag_leaves_the_environment_alone(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture) -> None:
    from app.cli import cli_settings, worker_env
    from diffopt_core.cli import main

    for name in ("DATABASE_URL", "BROKER_URL", "DIFFOPT_DATA_DIR"):
        monkeypatch.delenv(name, raising=False)
    before = dict(os.environ)
    assert main(["keys", "--data-dir", str(tmp_path), "create", "--name", "lab-b"]) == 0
    assert (tmp_path / "diffopt.sqlite3").is_file() and dict(os.environ) == before
    assert worker_env(cli_settings(str(tmp_path)))["DIFFOPT_DATA_DIR"] == str(tmp_path.resolve())

