"""API behaviour on a migrated SQLite database and the SQLite broker (no worker): admission, auth, errors,
idempotency, quotas, listing, cancel, health, metrics, OpenAPI."""

from __future__ import annotations

import time
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event, func, select, update

from app.auth import create_key
from app.main import create_app
from conftest import bundle_bytes, service_settings
from service.db.models import ApiKey, IdempotencyRecord, Job, utcnow
from service.db.session import get_engine, session_scope

PROBLEM = "application/problem+json"


class Api:
    def __init__(self, tmp_path: Path, url: str, **overrides: object) -> None:
        self.settings = service_settings(tmp_path, url, **overrides)
        self.url = url
        self.client = TestClient(create_app(self.settings))
        self.key = self.new_key("lab-a")

    def new_key(self, name: str) -> str:
        with session_scope(self.url) as s:
            return create_key(s, name)[1]

    def h(self, key: str | None = None, **extra: str) -> dict[str, str]:
        return {"X-API-Key": key or self.key, **extra}

    def post(self, content: bytes, name: str = "input.npz", key: str | None = None, headers: dict | None = None,
             **fields: str):
        return self.client.post("/v1/jobs", headers={**self.h(key), **(headers or {})},
                                files={"file": (name, content)}, data=fields)

    def leftovers(self) -> tuple[list[Path], int]:
        root = self.settings.resolved_upload_dir
        files = [p for p in root.rglob("*") if p.is_file()]
        with session_scope(self.url) as s:
            return files, s.scalar(select(func.count()).select_from(Job))


@pytest.fixture
def api(tmp_path: Path, sqlite_url: str) -> Api:
    return Api(tmp_path, sqlite_url)


def assert_problem(r, status: int, *words: str) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    body = r.json()
    assert body["status"] == status and body["type"].startswith("https://") and body["title"]
    for w in words:
        assert w in body["detail"], (w, body["detail"])
    return body


def test_create_bundle_job_and_read_it_back(api: Api) -> None:
    r = api.post(bundle_bytes(), preset="fast", exports="glb,bvh", fps="25")
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["location"] == f"/v1/jobs/{job['id']}"
    assert job["status"] == "queued" and job["queue_position"] == 0 and job["frames"] == 12
    assert job["options"]["preset"] == "fast" and job["options"]["fps"] == 25.0
    assert job["options"]["exports"] == ["npz", "glb", "bvh"] and job["options"]["foot_lock"] == "auto"
    assert job["input"]["kind"] == "bundle" and job["input"]["size"] == len(bundle_bytes())
    second = api.post(bundle_bytes(frames=20), options='{"preset": "best", "trim_end_s": 0.5, "foot_lock": "off", '
                                                       '"height_m": 1.64}').json()
    assert second["queue_position"] == 1 and second["options"]["trim_end_s"] == 0.5
    assert second["options"]["foot_lock"] == "off" and second["options"]["height_m"] == 1.64
    assert job["options"]["height_m"] is None
    assert job["options"]["rig"] == "canonical" and job["options"]["prior"] == "bandai-cmu"
    third = api.post(bundle_bytes(frames=16), rig="mixamo").json()
    assert third["options"]["rig"] == "mixamo"
    got = api.client.get(f"/v1/jobs/{job['id']}", headers=api.h()).json()
    assert got["id"] == job["id"] and got["status"] == "queued"
    files, count = api.leftovers()
    assert count == 3 and sorted(p.name for p in files) == sorted(f"{j['id']}.npz" for j in (job, second, third))


def test_real_videos_are_admitted_with_their_properties(api: Api, shared_data: Path) -> None:
    portrait = api.post((shared_data / "videos" / "dribble_handheld.mp4").read_bytes(), "clip.mp4")
    assert portrait.status_code == 202, portrait.text
    info = portrait.json()["input"]["info"]
    assert portrait.json()["input"]["kind"] == "video"
    assert (info["frames"], info["fps"], info["width"], info["height"]) == (40, 12.0, 1080, 1920)
    avi = api.post((shared_data / "videos" / "walker_crowd_handheld.avi").read_bytes(), "clip.avi")
    assert avi.status_code == 202 and avi.json()["input"]["info"]["fps"] == 50.0


def test_missing_and_wrong_api_keys_get_401_and_other_keys_404(api: Api) -> None:
    job = api.post(bundle_bytes()).json()
    assert_problem(api.client.get("/v1/jobs"), 401, "X-API-Key")
    assert_problem(api.client.get("/v1/jobs", headers={"X-API-Key": "dk_nope_nope"}), 401, "not valid")
    other = api.new_key("lab-b")
    for method, path in (("get", f"/v1/jobs/{job['id']}"), ("post", f"/v1/jobs/{job['id']}/cancel"),
                         ("get", f"/v1/jobs/{job['id']}/artifacts"),
                         ("get", f"/v1/jobs/{job['id']}/artifacts/motion.npz")):
        assert_problem(getattr(api.client, method)(path, headers=api.h(other)), 404, job["id"])
    assert api.client.get("/v1/jobs", headers=api.h(other)).json()["items"] == []


@pytest.mark.parametrize("tools", [(), ("blender",)])
def test_fbx_is_refused_with_the_missing_tool_named(tmp_path: Path, sqlite_url: str, tools: tuple[str, ...]) -> None:
    api = Api(tmp_path, sqlite_url, export_tools=tools)
    r = api.post(bundle_bytes(), exports="glb,fbx")
    if tools:
        assert r.status_code == 202, r.text
        assert r.json()["options"]["exports"] == ["npz", "glb", "fbx"]
        return
    body = assert_problem(r, 422, "fbx needs blender", "not installed")
    assert body["errors"] == [{"loc": ["body", "exports"], "msg": "fbx needs blender, not installed"}]
    assert api.leftovers() == ([], 0)
    assert api.post(bundle_bytes(), exports="glb").status_code == 202  # the rest still works


def test_a_poll_is_one_query_and_counts_the_queue_only_while_queued(api: Api) -> None:
    first, second = api.post(bundle_bytes()).json(), api.post(bundle_bytes(frames=20)).json()
    api.client.get(f"/v1/jobs/{first['id']}", headers=api.h())  # the key is now cached
    statements: list[str] = []
    engine = get_engine(api.url)

    def count(_conn, _cursor, statement, *_args) -> None:  # noqa: ANN001
        statements.append(statement)

    event.listen(engine, "before_cursor_execute", count)
    try:
        got = api.client.get(f"/v1/jobs/{second['id']}", headers=api.h()).json()
    finally:
        event.remove(engine, "before_cursor_execute", count)
    assert len(statements) == 1, statements
    assert got == {**second, "queue_position": 1}
    api.client.post(f"/v1/jobs/{first['id']}/cancel", headers=api.h())
    assert api.client.get(f"/v1/jobs/{second['id']}", headers=api.h()).json()["queue_position"] == 0
    assert api.client.get(f"/v1/jobs/{first['id']}", headers=api.h()).json()["queue_position"] is None


def test_a_revoked_key_is_refused_once_its_cache_entry_expires(tmp_path: Path, sqlite_url: str) -> None:
    api = Api(tmp_path, sqlite_url, key_cache_ttl_s=0.5)
    assert api.client.get("/v1/jobs", headers=api.h()).status_code == 200
    with session_scope(api.url) as s:
        s.execute(update(ApiKey).values(revoked_at=utcnow()))
    assert api.client.get("/v1/jobs", headers=api.h()).status_code == 200  # cached: at most the TTL longer
    time.sleep(0.6)
    assert_problem(api.client.get("/v1/jobs", headers=api.h()), 401, "not valid")
    uncached = Api(tmp_path / "b", sqlite_url, key_cache_ttl_s=0)
    assert uncached.client.get("/v1/jobs", headers=uncached.h()).status_code == 200
    with session_scope(uncached.url) as s:
        s.execute(update(ApiKey).values(revoked_at=utcnow()))
    assert_problem(uncached.client.get("/v1/jobs", headers=uncached.h()), 401, "not valid")


@pytest.mark.parametrize("case", ["not_a_video", "truncated_moov_missing", "truncated_faststart", "empty",
                                  "wrong_shapes", "unknown_option", "bad_option_value", "uninstalled_prior",
                                  "unknown_body_model", "no_file"])
def test_bad_inputs_get_the_right_status_and_leave_nothing(api: Api, shared_data: Path, case: str) -> None:
    follow = (shared_data / "videos" / "runner_pan.mp4").read_bytes()  # index ('moov') at the end
    faststart = (shared_data / "videos" / "walker_follow.mp4").read_bytes()  # index first
    if case == "not_a_video":
        body = assert_problem(api.post(b"hello, this is a text file\n" * 10, "notes.mp4"), 415, "neither")
        assert body["reason"] == "not-a-video"
    elif case == "truncated_moov_missing":
        assert_problem(api.post(follow[: len(follow) // 2], "cut.mp4"), 422, "truncated")
    elif case == "truncated_faststart":
        body = assert_problem(api.post(faststart[: len(faststart) * 2 // 3], "cut.mp4"), 422, "truncated", "mdat")
        assert body["reason"] == "truncated-video"
    elif case == "empty":
        assert assert_problem(api.post(b"", "empty.mp4"), 422, "empty")["reason"] == "empty-file"
    elif case == "wrong_shapes":
        bad = bundle_bytes(cam_R=np.tile(np.eye(3), (5, 1, 1)), keypoints=np.zeros((12, 16, 3)))
        body = assert_problem(api.post(bad), 422, "cam_R", "keypoints")
        assert len(body["errors"]) >= 2
    elif case == "unknown_option":
        assert_problem(api.post(bundle_bytes(), smoothing="3"), 422, "unknown option(s): smoothing", "preset")
    elif case == "bad_option_value":
        assert_problem(api.post(bundle_bytes(), preset="turbo"), 422, "preset")
        assert_problem(api.post(bundle_bytes(), trim_start_s="3", trim_end_s="1"), 422, "trim_end_s")
        assert_problem(api.post(bundle_bytes(), foot_lock="always"), 422, "foot_lock")
        assert_problem(api.post(bundle_bytes(), rig="maya"), 422, "rig")
        assert_problem(api.post(bundle_bytes(), prior="humanml3d"), 422, "prior")
        for height in ("0.3", "2.6", "tall"):  # the subject's height: metres within jobspec.HEIGHT_RANGE_M
            assert_problem(api.post(bundle_bytes(), height_m=height), 422, "height_m")
    elif case == "uninstalled_prior":  # a known prior whose checkpoint this server lacks
        import diffopt_core.jobspec as jobspec

        empty = jobspec.PRIOR_DIR.parent / "no-such-checkpoints"
        with mock.patch.object(jobspec, "PRIOR_DIR", empty):
            assert_problem(api.post(bundle_bytes(), prior="cmu"), 422, "prior 'cmu' is not installed")
    elif case == "unknown_body_model":  # only bodies the operator installed (settings.body_models) are accepted
        assert_problem(api.post(bundle_bytes(), body_model="smpl-neutral"), 422, "'smpl-neutral' is not installed",
                       "anny-canonical-22")
    elif case == "no_file":
        r = api.client.post("/v1/jobs", headers=api.h(), files={"other": ("x", b"1")}, data={"preset": "fast"})
        assert_problem(r, 422)
        r = api.client.post("/v1/jobs", headers=api.h(), data={"preset": "fast"}, files={"file2": ("a", b"")})
        assert_problem(r, 422)
    files, count = api.leftovers()
    assert files == [] and count == 0


def test_upload_over_the_byte_cap_is_cut_off_with_413(tmp_path: Path, sqlite_url: str) -> None:
    api = Api(tmp_path, sqlite_url, max_upload_bytes=10_000)
    body = assert_problem(api.post(bundle_bytes(frames=40)), 413, "10000 bytes")
    assert body["limit"] == 10_000
    assert api.leftovers() == ([], 0)
    assert api.post(bundle_bytes(frames=2)).status_code == 202  # under the cap: accepted


def test_video_limits_come_from_configuration(tmp_path: Path, sqlite_url: str, shared_data: Path) -> None:
    api = Api(tmp_path, sqlite_url, max_video_fps=30.0, max_video_duration_s=5.0)
    video = (shared_data / "videos" / "walker_crowd_handheld.avi").read_bytes()  # 50 fps
    body = assert_problem(api.post(video, "v.avi"), 422, "50.000 fps", "[5.0, 30.0]")
    assert body["limit"]["max_fps"] == 30.0
    assert_problem(api.post((shared_data / "videos" / "walker_follow.mp4").read_bytes(), "v.mp4"), 422,
                   "7.4 s", "5.0 s")
    assert api.leftovers() == ([], 0)


def test_idempotency_key_replays_conflicts_and_mismatches(api: Api) -> None:
    first = api.post(bundle_bytes(), headers={"Idempotency-Key": "k1"}, preset="fast")
    again = api.post(bundle_bytes(), headers={"Idempotency-Key": "k1"}, preset="fast")
    assert first.status_code == again.status_code == 202
    assert again.json() == first.json() and again.headers["idempotent-replayed"] == "true"
    assert_problem(api.post(bundle_bytes(frames=13), headers={"Idempotency-Key": "k1"}, preset="fast"), 422,
                   "different")
    assert_problem(api.post(bundle_bytes(), headers={"Idempotency-Key": "k1"}, preset="best"), 422, "different")
    other = api.new_key("lab-b")  # keys are per API key: the same string is a fresh request for another key
    assert api.post(bundle_bytes(), key=other, headers={"Idempotency-Key": "k1"}).json()["id"] != first.json()["id"]
    from app.admission import claim_idempotency
    from service.db.models import ApiKey

    with session_scope(api.url) as s:  # a first request with key "k2" is in flight
        owner = s.scalar(select(ApiKey).where(ApiKey.name == "lab-a"))
        assert claim_idempotency(s, owner, "k2", api.settings) is None
    body = assert_problem(api.post(bundle_bytes(), headers={"Idempotency-Key": "k2"}), 409, "still being processed")
    assert body["status"] == 409
    files, count = api.leftovers()
    assert count == 2
    assert_problem(api.post(b"", headers={"Idempotency-Key": "k3"}), 422, "empty")  # a rejection frees the key
    with session_scope(api.url) as s:
        assert s.scalar(select(IdempotencyRecord).where(IdempotencyRecord.key == "k3")) is None


def test_concurrency_cap_answers_429_with_retry_after(tmp_path: Path, sqlite_url: str) -> None:
    api = Api(tmp_path, sqlite_url, max_active_jobs_per_key=2, retry_after_s=17)
    jobs = [api.post(bundle_bytes()).json() for _ in range(2)]
    r = api.post(bundle_bytes())
    assert_problem(r, 429, "limit 2")
    assert r.headers["retry-after"] == "17"
    assert api.new_key("lab-b") and api.post(bundle_bytes(), key=api.new_key("lab-c")).status_code == 202
    api.client.post(f"/v1/jobs/{jobs[0]['id']}/cancel", headers=api.h())
    assert api.post(bundle_bytes()).status_code == 202


def test_list_is_newest_first_with_cursor_pages_and_status_filter(tmp_path: Path, sqlite_url: str) -> None:
    api = Api(tmp_path, sqlite_url, max_active_jobs_per_key=50)
    ids = [api.post(bundle_bytes(frames=2 + i)).json()["id"] for i in range(7)]
    seen, cursor = [], None
    while True:
        page = api.client.get("/v1/jobs", headers=api.h(), params={"limit": 3, **({"cursor": cursor} if cursor else {})})
        assert page.status_code == 200
        seen += [j["id"] for j in page.json()["items"]]
        cursor = page.json()["next_cursor"]
        if cursor is None:
            break
    assert seen == ids[::-1]
    for job_id in ids[:2]:
        canceled = api.client.post(f"/v1/jobs/{job_id}/cancel", headers=api.h())
        assert canceled.status_code == 202 and canceled.json()["status"] == "canceled"
        assert api.client.post(f"/v1/jobs/{job_id}/cancel", headers=api.h()).json()["status"] == "canceled"
    got = api.client.get("/v1/jobs", headers=api.h(), params={"status": "canceled"}).json()["items"]
    assert [j["id"] for j in got] == ids[:2][::-1]
    both = api.client.get("/v1/jobs", headers=api.h(), params=[("status", "canceled"), ("status", "queued")])
    assert len(both.json()["items"]) == 7
    assert_problem(api.client.get("/v1/jobs", headers=api.h(), params={"status": "done"}), 422, "unknown status")
    assert_problem(api.client.get("/v1/jobs", headers=api.h(), params={"cursor": "garbage!"}), 422, "cursor")
    files, _ = api.leftovers()  # inputs of the canceled jobs are removed at once (retention 0)
    assert sorted(p.stem for p in files) == sorted(ids[2:])


@pytest.mark.parametrize("name", ["..%2Fetc%2Fpasswd", "..%5C..%5Cx", "...", "%2E%2E", "a%5Cb", ".hidden", "motion.npz%00.txt"])
def test_path_like_artifact_names_are_rejected(api: Api, name: str) -> None:
    job = api.post(bundle_bytes()).json()
    r = api.client.get(f"/v1/jobs/{job['id']}/artifacts/{name}", headers=api.h())
    assert r.status_code in ((400,) if "%00" in name else (404, 422)), r.text  # a NUL: app/nul_guard.py
    assert r.headers["content-type"].startswith(PROBLEM)
    if r.status_code == 422:
        assert "no paths" in r.json()["detail"]


def test_artifact_name_check_refuses_traversal() -> None:
    from app.problems import Unprocessable
    from app.routes.artifacts import check_name

    for bad in ("..", "../motion.npz", "/etc/passwd", "a/b", "a\\b", "", ".env", "x" * 200, "m\x00.npz"):
        with pytest.raises(Unprocessable):
            check_name(bad)
    assert check_name("motion.npz") == "motion.npz" and check_name("overlay.mp4") == "overlay.mp4"


def test_unknown_artifact_and_job_are_404(api: Api) -> None:
    job = api.post(bundle_bytes()).json()
    assert_problem(api.client.get(f"/v1/jobs/{job['id']}/artifacts/motion.npz", headers=api.h()), 404, "motion.npz")
    assert api.client.get(f"/v1/jobs/{job['id']}/artifacts", headers=api.h()).json() == {"items": []}
    assert_problem(api.client.get("/v1/jobs/0123456789abcdef", headers=api.h()), 404, "no job")


def test_health_readiness_metrics_and_openapi(api: Api, tmp_path: Path, sqlite_url: str) -> None:
    assert api.client.get("/healthz").json() == {"status": "ok"}
    ready = api.client.get("/readyz")
    assert ready.status_code == 200 and ready.json()["checks"] == {"database": "ok", "broker": "ok"}
    api.post(bundle_bytes())
    api.post(b"")
    text = api.client.get("/metrics").text
    assert 'diffopt_jobs{status="queued"} 1.0' in text
    assert 'diffopt_jobs_rejected_total{reason="empty-file"}' in text
    assert 'diffopt_http_requests_total{method="POST",route="/v1/jobs",status="202"}' in text
    schema = api.client.get("/openapi.json").json()
    body = schema["paths"]["/v1/jobs"]["post"]["requestBody"]["content"]["multipart/form-data"]
    assert body["schema"]["required"] == ["file"] and "examples" in body
    assert schema["components"]["schemas"]["JobRead"]["examples"]
    broken = Api(tmp_path / "b", sqlite_url, broker_url="redis://127.0.0.1:1/0")
    body = assert_problem(broken.client.get("/readyz"), 503, "broker")
    assert body["checks"]["database"] == "ok"


def test_app_refuses_an_unmigrated_database(tmp_path: Path) -> None:
    from diffopt_core.errors import ConfigError

    with pytest.raises(ConfigError, match="alembic upgrade head"):
        create_app(service_settings(tmp_path, f"sqlite:///{tmp_path / 'empty.sqlite3'}"))


def test_a_body_model_the_operator_installed_is_accepted(tmp_path: Path, sqlite_url: str,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    from app.settings import ApiSettings

    monkeypatch.setenv("DIFFOPT_BODY_MODELS", '["anny-canonical-22", "smpl-neutral"]')
    assert ApiSettings().body_models == ("anny-canonical-22", "smpl-neutral")
    api = Api(tmp_path, sqlite_url, body_models=("anny-canonical-22", "smpl-neutral"))
    r = api.post(bundle_bytes(), body_model="smpl-neutral")
    assert r.status_code == 202, r.text
    assert r.json()["options"]["body_model"] == "smpl-neutral"
