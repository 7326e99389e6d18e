"""The job task: claim the row, run the pipeline with a heartbeat thread, store the outcome.

Outcomes are database states, so the task itself returns normally (and is acked) for succeeded, failed and
canceled jobs. Only transient database errors while claiming are retried by Celery; a bad input fails once with
the core's machine-readable code (BundleError -> invalid_bundle, VideoError -> invalid_video, ...).
"""

from __future__ import annotations

import dataclasses
import logging
import shutil
import tempfile
import threading
import time
from pathlib import Path

from celery.exceptions import SoftTimeLimitExceeded
from sqlalchemy.exc import OperationalError

from diffopt_core.errors import CancelledError, DiffoptError
from diffopt_core.jobspec import PipelineOptions
from diffopt_core.pipeline import eta_seconds
from service.db.session import get_sessionmaker
from service.queue import TASK_NAME
from service.storage import make_upload_store
from worker import jobstate
from worker.celery_app import celery
from worker.runtime import load_callable
from worker.settings import WorkerSettings, get_settings

log = logging.getLogger("diffopt.worker")


class Heartbeat(threading.Thread):
    """Writes the latest progress, the estimate of the time left and the heartbeat every interval; reads the
    cancel flag back."""

    def __init__(self, settings: WorkerSettings, job_id: str) -> None:
        super().__init__(name=f"heartbeat-{job_id[:8]}", daemon=True)
        self.settings, self.job_id = settings, job_id
        self.stage: str | None = "starting"
        self.fraction, self.frames = 0.0, None
        self.cancel = threading.Event()
        self.lost = False
        self._halt = threading.Event()
        self._t0 = time.monotonic()

    def update(self, progress: object) -> None:
        self.stage = getattr(progress, "stage", self.stage)
        self.fraction = float(getattr(progress, "fraction", self.fraction))
        self.frames = getattr(progress, "frames", None) or self.frames

    def beat(self) -> None:
        session = get_sessionmaker(self.settings.resolved_database_url)()
        try:
            ours, cancel = jobstate.heartbeat(session, self.job_id, self.stage, self.fraction, self.frames,
                                              eta_seconds(time.monotonic() - self._t0, self.fraction))
        finally:
            session.close()
        if not ours:
            self.lost = True
        if cancel or not ours:
            self.cancel.set()

    def run(self) -> None:
        while not self._halt.wait(self.settings.heartbeat_interval_s):
            try:
                self.beat()
            except Exception:
                log.exception("heartbeat of job %s failed", self.job_id)

    def stop(self) -> None:
        self._halt.set()


def job_options(raw: dict, settings: WorkerSettings) -> PipelineOptions:
    """The pipeline options of a stored job: the job spec's own mapping, plus the operator's fit overrides for
    the job's preset."""
    options = PipelineOptions.from_dict(raw)
    return dataclasses.replace(options, fit_overrides=settings.fit_overrides_for(options.preset))


@celery.task(name=TASK_NAME, bind=True, autoretry_for=(OperationalError,), retry_backoff=True, max_retries=5)
def run_job(self, job_id: str) -> str:  # noqa: ANN001
    settings = get_settings()
    session = get_sessionmaker(settings.resolved_database_url)()
    try:
        claim = jobstate.claim_next(session, settings)  # the oldest queued job; `job_id` only woke us
    finally:
        session.close()
    if claim is None:
        log.info("woken for job %s: no queued job left (ended, canceled, or taken by another worker)", job_id)
        return "skipped"
    log.info("job %s: attempt %d (woken for %s)", claim.job_id, claim.attempt, job_id)
    outcome = execute(settings, claim)
    log.info("job %s: %s", claim.job_id, outcome)
    return outcome


def execute(settings: WorkerSettings, claim: jobstate.Claim) -> str:
    from diffopt_core.runtime import quiet_python_noise, set_threads  # torch: loaded only where a job runs

    set_threads(settings.torch_threads, inter_op=1)
    quiet_python_noise()  # protobuf's deprecation warning and absl's Python logger (fd 2 is the worker's log)
    store = make_upload_store(settings)
    beat = Heartbeat(settings, claim.job_id)
    beat.start()
    out_dir = Path(tempfile.mkdtemp(prefix=f"diffopt-{claim.job_id[:8]}-"))
    status, code, message, artifacts = "failed", "internal_error", "", []
    try:
        pipeline = load_callable(settings.pipeline)
        with store.materialize(claim.input_key) as input_path:
            artifacts = pipeline(input_path, out_dir, job_options(claim.options, settings),
                                 on_progress=beat.update, should_cancel=beat.cancel.is_set,
                                 body_dir=settings.body_dir)
        status, code, message = "succeeded", None, None
    except CancelledError as exc:
        status, code, message = "canceled", "canceled", str(exc) or "canceled by the owner"
    except DiffoptError as exc:
        status, code, message = "failed", exc.code, str(exc)
    except SoftTimeLimitExceeded:
        status, code, message = "failed", "time_limit", f"the job ran past its time limit of {settings.soft_time_limit_s:.0f} s"
    except FileNotFoundError as exc:
        status, code, message = "failed", "input_missing", f"the uploaded input is gone from the store: {exc}"
    except Exception as exc:
        log.exception("job %s crashed", claim.job_id)
        status, code, message = "failed", "internal_error", f"{exc.__class__.__name__}: {exc}"[:2000]
    finally:
        beat.stop()
    try:
        if beat.lost:
            return "lost"
        if not _record(settings, claim.job_id, status, code, message, artifacts if status == "succeeded" else []):
            return "lost"
        if settings.upload_retention_s <= 0 and claim.input_key:
            store.delete(claim.input_key)
        return status
    finally:
        shutil.rmtree(out_dir, ignore_errors=True)


def _record(settings: WorkerSettings, job_id: str, status: str, code: str | None, message: str | None,
            artifacts: list) -> bool:
    """Store the outcome; if the artifacts cannot be stored, the job fails with that reason instead."""
    session = get_sessionmaker(settings.resolved_database_url)()
    try:
        try:
            return jobstate.finish(session, job_id, status, code, message, artifacts)
        except OperationalError:
            raise
        except Exception as exc:
            log.exception("job %s: storing the outcome failed", job_id)
            session.rollback()
            return jobstate.finish(session, job_id, "failed", "storage_error",
                                   f"the results could not be stored: {exc.__class__.__name__}: {exc}"[:2000])
    finally:
        session.close()
