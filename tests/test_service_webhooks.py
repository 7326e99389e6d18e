"""Webhooks: a job's callback_url is admitted only on the operator's allowlist (422 naming the field and the rule
otherwise), and once the job ends the worker's delivery POSTs an HMAC-signed body to a local receiver, retries it
with back-off after a failure and shows every attempt in the job's JSON."""

from __future__ import annotations

import datetime as dt
import http.server
import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.auth import create_key
from app.main import create_app
from conftest import bundle_bytes, service_settings
from service.db.models import Job, utcnow
from service.db.session import session_scope
from service.webhooks import SIGNATURE_HEADER, TIMESTAMP_HEADER, backoff_s, verify
from worker.webhooks import deliver_due

SECRET = "s" * 40


class Receiver(http.server.ThreadingHTTPServer):
    """A local webhook receiver: answers `codes` in turn (the last one from then on) and keeps every request."""

    def __init__(self, codes: list[int]) -> None:
        self.codes, self.requests = list(codes), []
        receiver = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802
                body = self.rfile.read(int(self.headers["Content-Length"]))
                receiver.requests.append((dict(self.headers), body, time.time()))
                code = receiver.codes.pop(0) if len(receiver.codes) > 1 else receiver.codes[0]
                self.send_response(code)
                self.send_header("Content-Length", "0")
                self.end_headers()

            def log_message(self, *_: object) -> None:
                pass

        super().__init__(("127.0.0.1", 0), Handler)
        threading.Thread(target=self.serve_forever, daemon=True).start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}/hooks/diffopt"


@pytest.fixture
def receiver() -> Iterator[Receiver]:
    server = Receiver([500, 204])  # the first delivery fails, the second is accepted
    try:
        yield server
    finally:
        server.shutdown()
        server.server_close()


def stack(tmp_path: Path, url: str, port: int) -> tuple:
    settings = service_settings(tmp_path, url, webhook_allowed_hosts=(f"127.0.0.1:{port}", "*.lab-a.org"),
                                webhook_secret=SECRET, webhook_backoff_s=0.2, webhook_max_attempts=3)
    with session_scope(url) as s:
        key = create_key(s, "lab-a")[1]
    return settings, TestClient(create_app(settings)), {"X-API-Key": key}


def submit(client: TestClient, h: dict, **fields: str):
    return client.post("/v1/jobs", headers=h, files={"file": ("a.npz", bundle_bytes(frames=8))},
                       data={"preset": "fast", **fields})


def test_callback_urls_off_the_allowlist_are_refused_with_422(tmp_path: Path, sqlite_url: str) -> None:
    settings, client, h = stack(tmp_path, sqlite_url, 9)
    for url, words in (("ftp://127.0.0.1:9/x", "http:// or https://"),
                       ("http://127.0.0.1:8000/x", "not in the server's webhook_allowed_hosts"),
                       ("http://169.254.169.254/latest/meta-data", "not in the server's webhook_allowed_hosts"),
                       ("https://evil.org/?h=lab-a.org", "not in the server's webhook_allowed_hosts"),
                       ("http://user:pw@127.0.0.1:9/", "no user or password")):
        r = submit(client, h, callback_url=url)
        assert r.status_code == 422 and r.headers["content-type"].startswith("application/problem+json"), r.text
        body = r.json()
        assert words in body["detail"] and body["errors"][0]["loc"] == ["body", "callback_url"], body
        assert body["allowed_hosts"] == ["127.0.0.1:9", "*.lab-a.org"]
    assert submit(client, h, callback_url="https://hooks.lab-a.org/diffopt").status_code == 202
    plain = service_settings(tmp_path / "plain", sqlite_url)  # no allowlist: webhooks are off
    r = TestClient(create_app(plain)).post("/v1/jobs", headers=h, files={"file": ("a.npz", bundle_bytes(frames=8))},
                                           data={"callback_url": "https://hooks.lab-a.org/x"})
    assert r.status_code == 422 and "webhooks are not enabled" in r.json()["detail"]
    with pytest.raises(ValueError, match="DIFFOPT_WEBHOOK_SECRET"):
        service_settings(tmp_path, sqlite_url, webhook_allowed_hosts=("a.org",), webhook_secret="short")


def test_a_webhook_is_delivered_signed_and_retried_after_a_failure(tmp_path: Path, sqlite_url: str,
                                                                   receiver: Receiver) -> None:
    settings, client, h = stack(tmp_path, sqlite_url, receiver.server_address[1])
    r = submit(client, h, callback_url=receiver.url)
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    assert r.json()["webhook"] == {"url": receiver.url, "state": "pending", "next_attempt_at": None,
                                   "deliveries": []}
    assert deliver_due(settings) == 0  # nothing is sent while the job is queued
    with session_scope(sqlite_url) as s:
        job = s.get(Job, job_id)
        job.status, job.finished_at, job.progress = "succeeded", utcnow(), 1.0
    assert deliver_due(settings) == 1  # first attempt: the receiver answers 500
    first = client.get(f"/v1/jobs/{job_id}", headers=h).json()["webhook"]
    assert first["state"] == "pending" and [d["status_code"] for d in first["deliveries"]] == [500]
    assert first["deliveries"][0]["error"] == "HTTP 500" and first["next_attempt_at"]
    assert deliver_due(settings) == 0  # the back-off has not passed yet
    time.sleep(backoff_s(1, settings) + 0.1)
    assert deliver_due(settings) == 1  # second attempt: accepted
    done = client.get(f"/v1/jobs/{job_id}", headers=h).json()["webhook"]
    assert done["state"] == "delivered" and done["next_attempt_at"] is None
    assert [(d["attempt"], d["status_code"], d["error"]) for d in done["deliveries"]] == [(1, 500, "HTTP 500"),
                                                                                         (2, 204, None)]
    assert deliver_due(settings) == 0 and len(receiver.requests) == 2  # delivered: never sent again
    (h1, b1, t1), (h2, b2, t2) = receiver.requests
    assert t2 - t1 >= backoff_s(1, settings)
    for headers, body, at in receiver.requests:
        stamp = int(headers[TIMESTAMP_HEADER])
        assert verify(SECRET, stamp, body, headers[SIGNATURE_HEADER], now=at)
        assert not verify("another secret" * 3, stamp, body, headers[SIGNATURE_HEADER], now=at)
        assert not verify(SECRET, stamp, body + b" ", headers[SIGNATURE_HEADER], now=at)  # a changed body
        assert not verify(SECRET, stamp, body, headers[SIGNATURE_HEADER], now=at + 3600)  # a replay, later
        assert headers["X-DiffOpt-Event"] == "job.succeeded"
        assert headers["X-DiffOpt-Delivery"] == f"{job_id}.job.succeeded"  # the same on every retry
    sent = json.loads(b2)
    assert sent["event"] == "job.succeeded" and sent["attempt"] == 2
    assert sent["job"]["id"] == job_id and sent["job"]["status"] == "succeeded"
    assert sent["job"]["links"]["artifacts"] == f"/v1/jobs/{job_id}/artifacts"


def test_a_webhook_gives_up_after_the_attempt_cap_and_unreachable_hosts_count(tmp_path: Path,
                                                                              sqlite_url: str) -> None:
    gone = Receiver([204])
    port = gone.server_address[1]
    gone.shutdown()
    gone.server_close()  # nothing listens on the port now: every attempt is a refused connection
    settings, client, h = stack(tmp_path, sqlite_url, port)
    job_id = submit(client, h, callback_url=f"http://127.0.0.1:{port}/x").json()["id"]
    with session_scope(sqlite_url) as s:
        job = s.get(Job, job_id)
        job.status, job.finished_at = "canceled", utcnow()
    for _ in range(settings.webhook_max_attempts):
        with session_scope(sqlite_url) as s:  # skip the back-off
            s.get(Job, job_id).webhook_next_at = utcnow() - dt.timedelta(seconds=1)
        assert deliver_due(settings) == 1
    hook = client.get(f"/v1/jobs/{job_id}", headers=h).json()["webhook"]
    assert hook["state"] == "failed" and len(hook["deliveries"]) == settings.webhook_max_attempts == 3
    assert all(d["status_code"] is None and "ConnectError" in d["error"] for d in hook["deliveries"])
    assert {d["event"] for d in hook["deliveries"]} == {"job.canceled"}
    assert deliver_due(settings) == 0
    assert [backoff_s(n, settings) for n in (1, 2, 3)] == [0.2, 0.4, 0.8]
