"""The worker's job-state rules on a migrated SQLite database: claiming, lost-worker detection, the attempt cap,
the reaper, removal of inputs when jobs end, and the time-left estimate the heartbeat writes."""

from __future__ import annotations

import datetime as dt
import os
import time
from pathlib import Path

import pytest
from kombu import Connection

from app.auth import create_key
from app.repository import to_read
from conftest import service_settings
from diffopt_core.pipeline import eta_seconds
from service.db.models import ApiKey, Job, utcnow
from service.db.session import session_scope
from service.storage import LocalUploadStore
from worker import jobstate
from worker.reaper import reap_once, remove_orphan_uploads


def add_job(url: str, **values: object) -> str:
    with session_scope(url) as s:
        owner = s.query(ApiKey).first() or create_key(s, "lab-a")[0]
        job = Job(owner_id=owner.id, options={"preset": "fast"}, input_kind="bundle", input_name="b.npz",
                  input_size=1, input_sha256="0" * 64, input_info={}, **values)
        s.add(job)
        s.flush()
        return job.id


def status(url: str, job_id: str) -> Job:
    with session_scope(url) as s:
        return s.get(Job, job_id)


def test_claim_counts_attempts_and_refuses_ended_or_canceled_jobs(tmp_path: Path, sqlite_url: str) -> None:
    settings = service_settings(tmp_path, sqlite_url, max_attempts=2)
    queued = add_job(sqlite_url)
    with session_scope(sqlite_url) as s:
        c = jobstate.claim(s, queued, settings)
        assert c is not None and c.attempt == 1
        assert jobstate.claim(s, queued, settings) is None  # running here, pid alive: not claimable twice
    done = add_job(sqlite_url, status="succeeded")
    canceled = add_job(sqlite_url, cancel_requested=True)
    with session_scope(sqlite_url) as s:
        assert jobstate.claim(s, done, settings) is None
        assert jobstate.claim(s, canceled, settings) is None
    assert status(sqlite_url, canceled).status == "canceled"
    dead = add_job(sqlite_url, status="running", attempts=1, worker_host=jobstate.HOST, worker_pid=2**22 + 7)
    with session_scope(sqlite_url) as s:
        assert jobstate.claim(s, dead, settings).attempt == 2  # its worker died: a redelivery may take it
    used_up = add_job(sqlite_url, status="running", attempts=2, worker_host=jobstate.HOST, worker_pid=2**22 + 7)
    with session_scope(sqlite_url) as s:
        assert jobstate.claim(s, used_up, settings) is None
    job = status(sqlite_url, used_up)
    assert job.status == "failed" and job.error_code == "worker_lost" and "died 2 times" in job.error_message


def test_reaper_requeues_lost_jobs_fails_used_up_ones_and_leaves_live_ones(tmp_path: Path, sqlite_url: str) -> None:
    settings = service_settings(tmp_path, sqlite_url, max_attempts=3, heartbeat_timeout_s=30)
    old = utcnow() - dt.timedelta(minutes=5)
    dead_pid = add_job(sqlite_url, status="running", attempts=1, worker_host=jobstate.HOST, worker_pid=2**22 + 7,
                       heartbeat_at=utcnow())
    silent = add_job(sqlite_url, status="running", attempts=2, worker_host="other-node", worker_pid=1,
                     heartbeat_at=old)
    used_up = add_job(sqlite_url, status="running", attempts=3, worker_host="other-node", worker_pid=1,
                      heartbeat_at=old)
    alive = add_job(sqlite_url, status="running", attempts=1, worker_host="other-node", worker_pid=1,
                    heartbeat_at=utcnow())
    counts = reap_once(settings)
    assert counts["requeued"] == 2 and counts["failed"] == 1
    assert status(sqlite_url, dead_pid).status == status(sqlite_url, silent).status == "queued"
    assert status(sqlite_url, used_up).status == "failed" and status(sqlite_url, alive).status == "running"
    with Connection(settings.resolved_broker_url) as conn:  # the re-queued jobs were sent again, by task name
        queue = conn.SimpleQueue(settings.task_queue)
        messages = [queue.get(timeout=5) for _ in range(2)]
        queue.close()
    assert {m.headers["task"] for m in messages} == {"diffopt.run_job"}
    assert sorted(m.payload[0][0] for m in messages) == sorted([dead_pid, silent])


def test_inputs_of_ended_jobs_are_removed_after_the_retention(tmp_path: Path, sqlite_url: str) -> None:
    settings = service_settings(tmp_path, sqlite_url, upload_retention_s=3600)
    store = LocalUploadStore(settings.resolved_upload_dir)
    ids = []
    for finished in (utcnow() - dt.timedelta(hours=2), utcnow()):
        staged = store.staging_dir / "x.part"
        staged.write_bytes(b"123")
        job_id = add_job(sqlite_url, status="succeeded", finished_at=finished)
        key = f"{job_id}.npz"
        store.put(staged, key)
        with session_scope(sqlite_url) as s:
            s.get(Job, job_id).input_key = key
        ids.append(job_id)
    assert reap_once(settings)["inputs_removed"] == 1
    assert not store.exists(f"{ids[0]}.npz") and store.exists(f"{ids[1]}.npz")
    assert status(sqlite_url, ids[0]).input_key is None


def test_orphaned_upload_files_are_removed_after_the_grace_period(tmp_path: Path, sqlite_url: str) -> None:
    """An upload no job row names (its request failed after storing it) goes once older than the grace period."""
    settings = service_settings(tmp_path, sqlite_url, orphan_upload_grace_s=600)
    store = LocalUploadStore(settings.resolved_upload_dir)
    owned, orphan_old, orphan_young = "a" * 32 + ".video", "b" * 32 + ".npz", "c" * 32 + ".video"
    job_id = add_job(sqlite_url, status="queued", input_key=owned)
    for key in (owned, orphan_old, orphan_young):
        staged = store.staging_dir / "x.part"
        staged.write_bytes(b"123")
        store.put(staged, key)
    an_hour_ago = time.time() - 3600
    for key in (owned, orphan_old):
        os.utime(store.root / key, (an_hour_ago, an_hour_ago))
    (store.root / "notes.txt").write_text("not an upload key: never touched")
    assert reap_once(settings)["orphans_removed"] == 1
    assert not store.exists(orphan_old)
    assert store.exists(owned) and store.exists(orphan_young) and (store.root / "notes.txt").exists()
    assert remove_orphan_uploads(settings, now=time.time() + 3600, batch=1) == 1  # later; one key per batch
    assert store.exists(owned) and not store.exists(orphan_young)
    assert status(sqlite_url, job_id).status == "queued"


def test_a_job_that_lost_its_worker_runs_before_the_jobs_queued_after_it(tmp_path: Path, sqlite_url: str) -> None:
    """A message only wakes a worker; the worker claims the oldest queued job, so a re-queued job keeps its place."""
    settings = service_settings(tmp_path, sqlite_url, max_attempts=3)
    early = utcnow() - dt.timedelta(minutes=10)
    lost = add_job(sqlite_url, status="running", attempts=1, worker_host=jobstate.HOST, worker_pid=2**22 + 7,
                   created_at=early, heartbeat_at=utcnow())
    later = [add_job(sqlite_url, created_at=early + dt.timedelta(minutes=m)) for m in (1, 2)]
    assert reap_once(settings)["requeued"] == 1
    with session_scope(sqlite_url) as s:
        order = [jobstate.claim_next(s, settings).job_id for _ in range(3)]
        assert jobstate.claim_next(s, settings) is None
    assert order == [lost, *later]
    assert status(sqlite_url, lost).attempts == 2


def test_a_lost_job_is_sent_once_and_consumed_messages_leave_the_broker(tmp_path: Path, sqlite_url: str) -> None:
    from sqlalchemy import create_engine, text

    from service.queue import queue_size, send_job
    from worker.reaper import recover_lost

    settings = service_settings(tmp_path, sqlite_url, max_attempts=3)
    queued = add_job(sqlite_url)
    send_job(settings, queued)
    lost = add_job(sqlite_url, status="running", attempts=1, worker_host=jobstate.HOST, worker_pid=2**22 + 7)
    counts = recover_lost(settings)
    assert counts == {"requeued": 1, "failed": 0, "woken": 1} and queue_size(settings) == 2
    assert recover_lost(settings) == {"requeued": 0, "failed": 0, "woken": 0}  # a second pass sends nothing more
    assert reap_once(settings)["woken"] == 0 and queue_size(settings) == 2
    with Connection(settings.resolved_broker_url) as conn:
        queue = conn.SimpleQueue(settings.task_queue)
        names = []
        for _ in range(2):
            message = queue.get(timeout=5)
            names.append(message.payload[0][0])
            message.ack()
        queue.close()
    assert names == [queued, lost]
    engine = create_engine(settings.resolved_broker_url.removeprefix("sqla+"))
    with engine.connect() as c:  # consumed messages are deleted, not kept as invisible rows
        assert c.execute(text("SELECT count(*) FROM kombu_message")).scalar() == 0
    engine.dispose()
    send_job(settings, lost)  # one of the two queued jobs has a message again (a shutdown put it back): one more
    assert recover_lost(settings)["woken"] == 1 and queue_size(settings) == 2


def test_the_heartbeat_writes_the_time_left_that_the_api_counts_down_and_an_ended_job_drops(
        tmp_path: Path, sqlite_url: str) -> None:
    settings = service_settings(tmp_path, sqlite_url)
    job_id = add_job(sqlite_url)
    with session_scope(sqlite_url) as s:
        assert jobstate.claim(s, job_id, settings) is not None
        assert to_read(s, s.get(Job, job_id)).eta_s is None  # nothing measured yet
    with session_scope(sqlite_url) as s:  # a quarter done in 30 s: 90 s to go at that rate
        assert jobstate.heartbeat(s, job_id, "fit:warmup", 0.25, 12, eta_seconds(30.0, 0.25)) == (True, False)
    with session_scope(sqlite_url) as s:
        job = s.get(Job, job_id)
        assert job.eta_s == pytest.approx(90.0)
        job.heartbeat_at = utcnow() - dt.timedelta(seconds=10)  # read 10 s after the heartbeat wrote it
        assert to_read(s, job).eta_s == pytest.approx(80.0, abs=0.5)
    with session_scope(sqlite_url) as s:
        assert jobstate.finish(s, job_id, "succeeded")
    with session_scope(sqlite_url) as s:
        job = s.get(Job, job_id)
        assert job.eta_s is None and to_read(s, job).eta_s is None
