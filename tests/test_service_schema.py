"""A bounded schemathesis run over every operation of the OpenAPI schema: no input may cause a server error."""

from __future__ import annotations

from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings

from app.auth import create_key
from app.main import create_app
from conftest import bundle_bytes, service_settings
from service.db.session import session_scope

pytestmark = pytest.mark.service


@pytest.fixture
def api_schema(tmp_path_factory: pytest.TempPathFactory, _migrated_sqlite: Path):  # noqa: ANN201
    import shutil

    tmp = tmp_path_factory.mktemp("schemathesis")
    shutil.copyfile(_migrated_sqlite, tmp / "db.sqlite3")
    url = f"sqlite:///{tmp / 'db.sqlite3'}"
    app = create_app(service_settings(tmp, url, max_upload_bytes=200_000, max_active_jobs_per_key=1000))
    with session_scope(url) as s:
        app.state.test_key = create_key(s, "fuzz")[1]
    from fastapi.testclient import TestClient

    job = TestClient(app).post("/v1/jobs", headers={"X-API-Key": app.state.test_key},
                               files={"file": ("b.npz", bundle_bytes())}).json()
    app.state.test_job = job["id"]
    return schemathesis.openapi.from_asgi("/openapi.json", app)


def test_no_server_errors_in_a_bounded_run(api_schema) -> None:  # noqa: ANN001
    app = api_schema.app
    operations = [r.ok() for r in api_schema.get_all_operations()]
    assert len(operations) >= 9
    seen: dict[str, set[int]] = {}
    for op in operations:

        @given(case=op.as_strategy())
        @settings(max_examples=12, deadline=None, derandomize=True, database=None,
                  suppress_health_check=list(HealthCheck))
        def check(case: schemathesis.Case) -> None:
            if "job_id" in (case.path_parameters or {}) and case.path_parameters["job_id"][:1] in "0123":
                case.path_parameters["job_id"] = app.state.test_job  # reach an existing job too
            response = case.call(headers={"X-API-Key": app.state.test_key})
            seen.setdefault(op.label, set()).add(response.status_code)
            assert response.status_code < 500, (op.label, case.formatted_path, response.status_code,
                                                response.text[:500])
            if response.status_code >= 400 and op.path != "/readyz":
                assert response.headers["content-type"][0].startswith("application/problem+json")

        check()
    # random bytes in `file` reach the content checks (415: not a video), other parts the option checks (422)
    assert {415, 422} <= seen["POST /v1/jobs"], seen
