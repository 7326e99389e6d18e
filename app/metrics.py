"""Prometheus metrics: request counts and latencies per route, jobs created/rejected, and job counts by status
(read from the database at scrape time, so every API node reports the same truth)."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Iterator

from prometheus_client import CollectorRegistry, Counter, Histogram
from prometheus_client.core import GaugeMetricFamily
from sqlalchemy import func, select
from starlette.types import Message, Receive, Scope, Send

from app.asgi import HttpMiddleware
from service.db.models import JOB_STATUSES, Job
from service.db.session import session_scope

CLIENT_CLOSED_REQUEST = 499  # nginx's status for a request whose client closed the connection

REGISTRY = CollectorRegistry(auto_describe=True)
REQUESTS = Counter("diffopt_http_requests_total", "HTTP requests", ["method", "route", "status"], registry=REGISTRY)
LATENCY = Histogram("diffopt_http_request_seconds", "HTTP request latency", ["method", "route"], registry=REGISTRY,
                    buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60))
JOBS_CREATED = Counter("diffopt_jobs_created_total", "Jobs accepted", ["kind"], registry=REGISTRY)
JOBS_REJECTED = Counter("diffopt_jobs_rejected_total", "Job submissions rejected", ["reason"], registry=REGISTRY)
UPLOAD_BYTES = Counter("diffopt_upload_bytes_total", "Bytes of accepted uploads", registry=REGISTRY)


class JobStatusCollector:
    def __init__(self, database_url: str) -> None:
        self.database_url = database_url

    def collect(self) -> Iterator[GaugeMetricFamily]:
        gauge = GaugeMetricFamily("diffopt_jobs", "Jobs by status", labels=["status"])
        counts = dict.fromkeys(JOB_STATUSES, 0)
        try:
            with session_scope(self.database_url) as s:
                counts.update(dict(s.execute(select(Job.status, func.count()).group_by(Job.status)).all()))
        except Exception:  # a scrape must not fail because the database is down; /readyz reports that
            return
        for status, n in counts.items():
            gauge.add_metric([status], n)
        yield gauge


_collector: JobStatusCollector | None = None


def register_job_collector(database_url: str) -> None:
    """One collector per process, reading the database of the most recently created app."""
    global _collector
    if _collector is None:
        _collector = JobStatusCollector(database_url)
        REGISTRY.register(_collector)
    _collector.database_url = database_url


class MetricsMiddleware(HttpMiddleware):
    """Pure ASGI middleware (cheaper than BaseHTTPMiddleware): latency and count per route template. A request
    whose client disconnected counts as 499, not as a 500."""

    async def handle(self, scope: Scope, receive: Receive, send: Send) -> None:
        start, status = time.perf_counter(), [500]

        async def send_wrapper(message: Message) -> None:
            if message["type"] == "http.response.start":
                status[0] = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        except asyncio.CancelledError:  # the server cancelled the request because its client went away
            status[0] = CLIENT_CLOSED_REQUEST if status[0] == 500 else status[0]
            raise
        finally:
            path = getattr(scope.get("route"), "path", "unmatched")
            LATENCY.labels(scope["method"], path).observe(time.perf_counter() - start)
            REQUESTS.labels(scope["method"], path, str(status[0])).inc()
