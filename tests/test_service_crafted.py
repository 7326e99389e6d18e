"""Crafted inputs against the real app (issue #13): every file of the corpus (tests/crafted_corpus.py, counted
here) is a 4xx problem+json naming the field and the limit, and leaves no file and no row; a zip bomb is refused without inflating it (peak RSS bounded); an
over-limit video is refused before any frame is decoded."""

from __future__ import annotations

import base64
import hashlib
import json
import logging
import types
from pathlib import Path

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient
from starlette.requests import ClientDisconnect

import app.validation
from conftest import bundle_bytes
from crafted_corpus import (BUNDLE_CASES, ISSUE_CLASSES, VIDEO_CASES, Case, Where, avi_declaring, good_arrays,
                            mjpeg)
from crafted_inputs import bundle_members, deflated, zeros_bomb, zip_bytes
from test_service_api import Api, api, assert_problem  # noqa: F401  (api: the fixture)


def _post_case(case: Case, tmp_path: Path, shared_data: Path, sqlite_url: str) -> None:
    """Post the case's file to an app with the case's limits; it must be refused, leaving nothing behind."""
    where = Where(tmp_path / "make", shared_data)
    where.tmp.mkdir()
    api = Api(tmp_path, sqlite_url, **case.settings)
    body = assert_problem(api.post(case.make(where), case.name), case.status, *case.words)
    assert body["reason"] == case.reason
    if "limits" in case.reason:
        assert body["limit"] and all(isinstance(v, (int, float)) for v in body["limit"].values())
    assert api.leftovers() == ([], 0)
    assert not where.canary.exists(), "an object array's pickle was loaded"


@pytest.mark.parametrize("case", sorted(BUNDLE_CASES))
def test_crafted_bundles_are_4xx_problems_naming_field_and_limit(tmp_path: Path, shared_data: Path,
                                                                 sqlite_url: str, case: str) -> None:
    _post_case(BUNDLE_CASES[case], tmp_path, shared_data, sqlite_url)


@pytest.mark.parametrize("case", sorted(VIDEO_CASES))
def test_crafted_videos_are_4xx_problems(tmp_path: Path, shared_data: Path, sqlite_url: str, case: str) -> None:
    _post_case(VIDEO_CASES[case], tmp_path, shared_data, sqlite_url)


def test_the_corpus_holds_at_least_50_distinct_files_of_every_class(tmp_path: Path, shared_data: Path) -> None:
    """Issue #13 asks for 50 or more crafted files, every class it lists among them: counted by content, so two
    names for one file count once."""
    where = Where(tmp_path, shared_data)
    digests = {hashlib.sha256(c.make(where)).hexdigest() for c in (*BUNDLE_CASES.values(), *VIDEO_CASES.values())}
    assert len(digests) >= 50, f"{len(digests)} distinct crafted files"
    assert set(ISSUE_CLASSES["bundle"]) <= set(BUNDLE_CASES) and set(ISSUE_CLASSES["video"]) <= set(VIDEO_CASES)


def test_crafted_archives_of_a_good_bundle_are_accepted(api: Api) -> None:
    """The hand-built ZIP writer itself makes a bundle the API accepts (stored and deflated members)."""
    members = bundle_members(good_arrays())
    assert api.post(zip_bytes(members)).status_code == 202
    assert api.post(zip_bytes([deflated(m.name, m.payload) for m in members])).status_code == 202


def test_a_whole_mkv_is_accepted(api: Api, tmp_path: Path) -> None:
    r = api.post(mjpeg(tmp_path / "v.mkv", (64, 48), frames=30), "v.mkv")
    assert r.status_code == 202, r.text
    assert r.json()["input"]["info"]["container"] == "matroska"


def test_an_over_limit_video_is_refused_before_any_frame_is_decoded(tmp_path: Path, sqlite_url: str,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    reads: list[str] = []

    class CountingCapture:
        def __init__(self, path: str) -> None:
            self._cap = cv2.VideoCapture(path)

        def __getattr__(self, name: str) -> object:
            return getattr(self._cap, name)

        def read(self) -> tuple[bool, np.ndarray]:
            reads.append("read")
            return self._cap.read()

    props = {k: getattr(cv2, k) for k in dir(cv2) if k.startswith("CAP_PROP")}
    monkeypatch.setattr(app.validation, "cv2", types.SimpleNamespace(VideoCapture=CountingCapture, **props))
    api = Api(tmp_path, sqlite_url, max_video_side=100)
    body = assert_problem(api.post(mjpeg(tmp_path / "big.avi", (160, 96)), "big.avi"), 422, "160x96", "100 px")
    assert body["reason"] == "video-limits" and body["limit"]["max_side"] == 100
    assert reads == []
    huge = avi_declaring(Where(tmp_path, tmp_path), 10_000, 10_000)  # the issue's 10000x10000, as declared
    assert assert_problem(api.post(huge, "huge.avi"), 422, "10000x10000")["reason"] == "video-limits"
    assert reads == []
    assert api.post(mjpeg(tmp_path / "small.avi", (96, 64)), "small.avi").status_code == 202
    assert reads == ["read"]  # within the limits, the first frame is decoded (the codec is readable)


def _proc_status_bytes(field: str) -> int:
    """VmRSS (now) or VmHWM (the peak since the last reset) of this process, the API's, in bytes."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) * 1024
    raise AssertionError(f"no {field} in /proc/self/status")


def test_a_zip_bomb_is_refused_with_the_api_peak_rss_bounded(api: Api) -> None:
    """A 3 MB .npz that inflates to 3 GiB (as the issue's 2 MB one did to 2.26 GB of API memory)."""
    bomb = zip_bytes([zeros_bomb("keypoints.npy", 3 << 30), *bundle_members(good_arrays())[1:]])
    assert len(bomb) < 8 << 20
    for variant in (bomb, zip_bytes([zeros_bomb("keypoints.npy", 1 << 30, declared=4000)])):
        Path("/proc/self/clear_refs").write_text("5")  # reset the peak (VmHWM) to the current RSS
        idle = _proc_status_bytes("VmRSS")
        r = api.post(variant, "bomb.npz")
        growth = _proc_status_bytes("VmHWM") - idle
        assert 400 <= r.status_code < 500 and r.headers["content-type"].startswith("application/problem+json")
        assert "keypoints.npy" in r.json()["detail"]
        assert growth < 150 << 20, f"peak RSS grew by {growth / 2**20:.0f} MB"
    assert api.post(bomb, "bomb.npz").json()["limit"]["max_member_bytes"] > 0
    assert api.leftovers() == ([], 0)


def _cursor(created: str, job_id: str) -> str:
    return base64.urlsafe_b64encode(json.dumps([created, job_id]).encode()).decode().rstrip("=")


NUL_CASES = {  # case -> (path and query, status, words in detail)
    "job_id_path": ("/v1/jobs/%00", 400, ("the path contains a NUL",)),
    "artifacts_path": ("/v1/jobs/ab%00cd/artifacts", 400, ("the path contains a NUL",)),
    "cursor_query": ("/v1/jobs?cursor=%00", 400, ("query parameter 'cursor' contains a NUL",)),
    "status_query": ("/v1/jobs?status=queued%00", 400, ("query parameter 'status' contains a NUL",)),
    "cursor_holding_nul": ("/v1/jobs?cursor=" + _cursor("2026-01-01T00:00:00+00:00", "\u0000"), 422,
                           ("invalid cursor", "512 characters")),
    "cursor_holding_other_id": ("/v1/jobs?cursor=" + _cursor("2026-01-01T00:00:00+00:00", "x'; --"), 422,
                                ("invalid cursor",)),
}


@pytest.fixture(params=["sqlite", "postgresql"])
def any_db_api(request: pytest.FixtureRequest, tmp_path: Path) -> Api:
    return Api(tmp_path, request.getfixturevalue("sqlite_url" if request.param == "sqlite" else "pg_url"))


@pytest.mark.parametrize("case", sorted(NUL_CASES))
def test_nul_characters_are_refused_before_they_reach_the_database(any_db_api: Api, case: str) -> None:
    target, status, words = NUL_CASES[case]
    body = assert_problem(any_db_api.client.get(target, headers=any_db_api.h()), status, *words)
    if status == 400:
        assert body["field"] in body["detail"]
        assert body["limit"] == "no U+0000 characters"


def test_nul_in_form_values_and_the_file_name(any_db_api: Api) -> None:
    api = any_db_api
    assert_problem(api.post(bundle_bytes(), preset="fast\x00"), 422, "form field(s) preset", "NUL")
    boundary = "b0undary"  # by hand: httpx would percent-encode the NUL in the file name
    raw = (f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="walk\x00.npz"\r\n'
           "Content-Type: application/octet-stream\r\n\r\n").encode() + bundle_bytes() \
        + f"\r\n--{boundary}--\r\n".encode()
    r = api.client.post("/v1/jobs", content=raw,
                        headers={**api.h(), "Content-Type": f"multipart/form-data; boundary={boundary}"})
    assert r.status_code == 202, r.text
    assert r.json()["input"]["name"] == "walk.npz"


def test_a_500_carries_a_request_id_in_body_header_and_log(api: Api, monkeypatch: pytest.MonkeyPatch,
                                                          caplog: pytest.LogCaptureFixture) -> None:
    import app.routes.jobs

    def broken(*_args: object) -> None:
        raise RuntimeError("a bug")

    monkeypatch.setattr(app.routes.jobs, "poll_job", broken)
    client = TestClient(api.client.app, raise_server_exceptions=False)
    with caplog.at_level(logging.ERROR, logger="diffopt.api"):
        r = client.get("/v1/jobs/" + "0" * 32, headers=api.h())
    body = assert_problem(r, 500, "request id")
    rid = body["request_id"]
    assert len(rid) == 32 and r.headers["x-request-id"] == rid and rid in body["detail"]
    assert any(rid in rec.getMessage() and rec.exc_info for rec in caplog.records)
    ok = api.client.get("/healthz", headers={"X-Request-ID": "trace-12345678"})
    assert ok.headers["x-request-id"] == "trace-12345678"
    assert len(api.client.get("/healthz", headers={"X-Request-ID": "bad id\n"}).headers["x-request-id"]) == 32


def test_a_client_disconnect_is_not_counted_as_a_500(api: Api, monkeypatch: pytest.MonkeyPatch) -> None:
    import app.routes.jobs
    from app.metrics import REGISTRY

    async def gone(*_args: object) -> None:
        raise ClientDisconnect()

    def count(status: str) -> float:
        labels = {"method": "POST", "route": "/v1/jobs", "status": status}
        return REGISTRY.get_sample_value("diffopt_http_requests_total", labels) or 0.0

    before = count("500"), count("499")
    monkeypatch.setattr(app.routes.jobs, "receive_upload", gone)
    assert api.post(bundle_bytes()).status_code == 499
    assert (count("500"), count("499")) == (before[0], before[1] + 1)


def test_a_failed_insert_removes_the_stored_file(api: Api, monkeypatch: pytest.MonkeyPatch) -> None:
    """The row insert fails for real (a duplicate primary key) after the file was stored: nothing stays."""
    import app.admission

    first = api.post(bundle_bytes()).json()
    real_new_job = app.admission.new_job

    def duplicate_id(*args: object) -> object:
        job = real_new_job(*args)
        job.id = first["id"]  # the database refuses the second row with this id
        return job

    monkeypatch.setattr(app.admission, "new_job", duplicate_id)
    client = TestClient(api.client.app, raise_server_exceptions=False)
    r = client.post("/v1/jobs", headers=api.h(), files={"file": ("b.npz", bundle_bytes(frames=13))})
    assert r.status_code == 500 and r.json()["request_id"]
    files, count = api.leftovers()
    assert [p.name for p in files] == [f"{first['id']}.npz"] and count == 1


def test_concurrent_submissions_past_the_cap_admit_exactly_the_cap(any_db_api: Api) -> None:
    """12 POSTs at once for one key with max_active_jobs_per_key=4: the cap is checked again under the key's row
    lock with the insert, so exactly 4 are admitted (all 12 were, before) and the 8 others leave nothing."""
    from concurrent.futures import ThreadPoolExecutor
    from threading import Barrier

    api = any_db_api
    assert api.settings.max_active_jobs_per_key == 4
    key, start = api.new_key("burst"), Barrier(12)

    def submit(i: int) -> int:
        start.wait()
        return api.post(bundle_bytes(frames=12 + i), key=key).status_code

    with ThreadPoolExecutor(12) as pool:
        statuses = sorted(pool.map(submit, range(12)))
    assert statuses == [202] * 4 + [429] * 8
    ids = {j["id"] for j in api.client.get("/v1/jobs", headers=api.h(key)).json()["items"]}
    stored = {p.stem for p in api.settings.resolved_upload_dir.glob("*.npz")}
    assert len(ids) == 4 and stored == ids


def test_a_huge_frame_size_is_refused_without_decoding_memory(api: Api, tmp_path: Path) -> None:
    """A small MJPEG of 6000x6000 frames (the issue's 10000x10000 one cost +735 MB): one decoded frame would take
    over 100 MB (BGR) plus the decoder's own; refused from the declared size, the API grows by far less."""
    content = mjpeg(tmp_path / "huge.avi", (6000, 6000), frames=2)
    assert len(content) < 4 << 20
    Path("/proc/self/clear_refs").write_text("5")
    idle = _proc_status_bytes("VmRSS")
    body = assert_problem(api.post(content, "huge.avi"), 422, "6000x6000", "4096 px")
    growth = _proc_status_bytes("VmHWM") - idle
    assert body["reason"] == "video-limits" and growth < 60 << 20, f"peak RSS grew by {growth / 2**20:.0f} MB"
    assert api.leftovers() == ([], 0)
