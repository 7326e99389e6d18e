"""Integration on the production stack that runs here: a real Celery worker process (prefork pool) on the real
Redis broker and a PostgreSQL database of its own, the API in-process, the real fit (iteration counts shrunk
through the `fit_overrides` setting)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from app.auth import create_key
from app.main import create_app
from conftest import REDIS_URL, REPO_ROOT, bundle_bytes, service_settings, settings_env
from diffopt_core.io.motion import load_motion
from service.db.models import Job
from service.db.session import session_scope

pytestmark = [pytest.mark.service, pytest.mark.slow]  # a real Celery worker per test

TINY = {"iters": {"warmup": 6, "guidance": 3, "finetune": 3}}
# "default" is made so long that a job is surely still running when the test cancels or kills it; "best" is long
# enough (seconds of warm-up) that a job seen early in its warm-up cannot finish before the kill lands, yet short
# enough for its retry to run to the end.
OVERRIDES = json.dumps({"fast": TINY, "default": {"iters": {"warmup": 20000, "guidance": 3, "finetune": 3}},
                        "best": {"iters": {"warmup": 3000, "guidance": 3, "finetune": 3}}})


def early_in_the_fit(job: dict) -> bool:
    """The job is in its fit's warm-up and less than half way through the whole pipeline."""
    return (job["stage"] or "").startswith("fit:warmup") and job["progress"] < 50.0


class Worker:
    """A `celery worker` process with the test's settings; its log goes to a file shown on failure."""

    def __init__(self, settings, log: Path) -> None:  # noqa: ANN001
        self.settings, self.log = settings, log
        self.proc: subprocess.Popen | None = None

    def start(self) -> None:
        from app.cli import worker_command

        self.fh = self.log.open("ab")
        self.proc = subprocess.Popen(worker_command(1, self.settings.task_queue), cwd=REPO_ROOT,
                                     env=settings_env(self.settings), stdout=self.fh, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        deadline = time.monotonic() + 90
        while b" ready." not in self.log.read_bytes():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError("worker did not start:\n" + self.log.read_text()[-4000:])
            time.sleep(0.2)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self.fh.close()


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory, pg_url: str) -> Iterator[tuple]:
    tmp = tmp_path_factory.mktemp("redis-pg")
    settings = service_settings(tmp, pg_url, broker_url=REDIS_URL, heartbeat_interval_s=0.5, heartbeat_timeout_s=20,
                                reaper_interval_s=1.0, max_attempts=2, torch_threads=1, fit_overrides=OVERRIDES,
                                max_active_jobs_per_key=20)
    with session_scope(pg_url) as s:
        key = create_key(s, "lab-a")[1]
        other = create_key(s, "lab-b")[1]
    worker = Worker(settings, tmp / "worker.log")
    worker.start()
    client = TestClient(create_app(settings))
    try:
        yield settings, client, {"X-API-Key": key}, {"X-API-Key": other}, worker
    finally:
        worker.stop()


def submit(client: TestClient, headers: dict, content: bytes, **fields: str) -> dict:
    r = client.post("/v1/jobs", headers=headers, files={"file": ("clip.npz", content)}, data=fields)
    assert r.status_code == 202, r.text
    return r.json()


def wait_for(client: TestClient, headers: dict, job_id: str, statuses: set[str], timeout: float, log: Path,
             predicate=None) -> dict:  # noqa: ANN001
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job_id}", headers=headers).json()
        if job["status"] in statuses and (predicate is None or predicate(job)):
            return job
        time.sleep(0.2)
    raise AssertionError(f"job {job_id} is {job['status']} after {timeout} s:\n{log.read_text()[-4000:]}")


def test_upload_poll_download_npz(stack: tuple, walk_bundle: bytes) -> None:
    settings, client, h, other, worker = stack
    job = submit(client, h, walk_bundle, preset="fast", exports="glb,bvh,report", foot_lock="strict")
    done = wait_for(client, h, job["id"], {"succeeded", "failed"}, 180, worker.log)
    assert done["status"] == "succeeded", done["error"]
    assert done["progress"] == 100.0 and done["attempts"] == 1 and done["finished_at"]
    arts = {a["name"]: a for a in client.get(f"/v1/jobs/{job['id']}/artifacts", headers=h).json()["items"]}
    assert set(arts) == {"motion.npz", "motion.glb", "motion.bvh", "motion.bvh.json", "report.json"}
    assert arts["motion.glb"]["media_type"] == "model/gltf-binary"
    r = client.get(arts["motion.npz"]["url"], headers=h)
    assert r.status_code == 200 and r.headers["etag"] == arts["motion.npz"]["etag"]
    (settings.data_dir / "motion.npz").write_bytes(r.content)
    motion = load_motion(settings.data_dir / "motion.npz")
    assert motion.local_rotmats.shape == (24, 22, 3, 3) and motion.joints_world.shape == (24, 22, 3)
    assert np.isfinite(motion.joints_world).all() and motion.fps == 30.0
    report = client.get(arts["report.json"]["url"], headers=h).json()
    options = report["config"]["options"]
    assert report["input_kind"] == "bundle" and options["preset"] == "fast"
    assert options["fit_overrides"] == TINY  # the worker's configuration reached the fit
    assert options["foot_lock"] == "strict" and report["fit"]["foot_lock"] == "strict"  # so did the job's
    assert report["config"]["fit"]["foot_lock"] == "strict" and report["config"]["glb"] is not None
    assert options["prior"] == "bandai-cmu"  # the default prior, by name
    assert client.get(arts["motion.glb"]["url"], headers=h).content[:4] == b"glTF"
    assert client.get(arts["motion.npz"]["url"], headers=h | {"If-None-Match": r.headers["etag"]}).status_code == 304
    part = client.get(arts["motion.npz"]["url"], headers=h | {"Range": "bytes=10-99"})
    assert part.status_code == 206 and part.content == r.content[10:100]
    assert part.headers["content-range"] == f"bytes 10-99/{len(r.content)}"
    assert client.get(arts["motion.npz"]["url"], headers=h | {"Range": "bytes=-5"}).content == r.content[-5:]
    assert client.get(arts["motion.npz"]["url"], headers=h | {"Range": f"bytes={len(r.content)}-"}).status_code == 416
    assert client.get(arts["motion.npz"]["url"], headers=other).status_code == 404
    assert not any(settings.resolved_upload_dir.glob("*.npz"))  # the input is removed when the job ends


def test_cancel_a_running_job(stack: tuple) -> None:
    settings, client, h, _, worker = stack
    job = submit(client, h, bundle_bytes(frames=16), preset="default", exports="npz")
    wait_for(client, h, job["id"], {"running"}, 60, worker.log, early_in_the_fit)
    r = client.post(f"/v1/jobs/{job['id']}/cancel", headers=h)
    assert r.status_code == 202 and r.json()["status"] == "running"  # stops at its next check point
    done = wait_for(client, h, job["id"], {"canceled", "succeeded", "failed"}, 30, worker.log)
    assert done["status"] == "canceled" and done["error"]["code"] == "canceled"
    assert client.get(f"/v1/jobs/{job['id']}/artifacts", headers=h).json()["items"] == []


def test_sigkill_of_the_pool_process_retries_the_job(stack: tuple) -> None:
    settings, client, h, _, worker = stack
    job = submit(client, h, bundle_bytes(frames=16), preset="best", exports="npz")
    wait_for(client, h, job["id"], {"running"}, 60, worker.log, early_in_the_fit)
    with session_scope(settings.resolved_database_url) as s:
        pid = s.scalar(select(Job.worker_pid).where(Job.id == job["id"]))
    assert pid and pid != worker.proc.pid
    os.kill(pid, signal.SIGKILL)
    done = wait_for(client, h, job["id"], {"succeeded", "failed"}, 180, worker.log)
    assert done["status"] == "succeeded" and done["attempts"] == 2, done


def test_jobs_that_keep_killing_their_worker_fail_after_the_attempt_cap(stack: tuple) -> None:
    settings, client, h, _, worker = stack
    job = submit(client, h, bundle_bytes(frames=16), preset="default", exports="npz")
    for attempt in (1, 2):
        wait_for(client, h, job["id"], {"running"}, 60, worker.log,
                 lambda j, a=attempt: j["attempts"] == a and early_in_the_fit(j))
        with session_scope(settings.resolved_database_url) as s:
            pid = s.scalar(select(Job.worker_pid).where(Job.id == job["id"]))
        os.kill(pid, signal.SIGKILL)
    done = wait_for(client, h, job["id"], {"succeeded", "failed", "canceled"}, 60, worker.log)
    assert done["status"] == "failed" and done["error"]["code"] == "worker_lost", done
    assert "died 2 times (limit 2)" in done["error"]["message"]


def test_duplicate_post_with_an_idempotency_key_runs_once(stack: tuple) -> None:
    settings, client, h, other, worker = stack
    content = bundle_bytes(frames=10)
    first = client.post("/v1/jobs", headers=h | {"Idempotency-Key": "dup-1"}, files={"file": ("a.npz", content)},
                        data={"preset": "fast", "exports": "npz"})
    second = client.post("/v1/jobs", headers=h | {"Idempotency-Key": "dup-1"}, files={"file": ("a.npz", content)},
                         data={"preset": "fast", "exports": "npz"})
    assert first.status_code == second.status_code == 202
    assert first.json()["id"] == second.json()["id"] and second.headers["idempotent-replayed"] == "true"
    with session_scope(settings.resolved_database_url) as s:
        assert len(list(s.scalars(select(Job).where(Job.input_sha256 == first.json()["input"]["sha256"])))) == 1
    assert client.get(f"/v1/jobs/{first.json()['id']}", headers=other).status_code == 404
    assert client.post(f"/v1/jobs/{first.json()['id']}/cancel", headers=other).status_code == 404
    client.post(f"/v1/jobs/{first.json()['id']}/cancel", headers=h)
    done = wait_for(client, h, first.json()["id"], {"succeeded", "failed", "canceled"}, 60, worker.log)
    assert done["attempts"] <= 1
