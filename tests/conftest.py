"""Shared fixtures: the shared data folder, isolated databases (a migrated SQLite file per test, a PostgreSQL
database per session), service settings, and small real input files."""

from __future__ import annotations

import io
import json
import os
import uuid
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("DIFFOPT_SHARED_DATA", REPO_ROOT.parent / "shared" / "data"))
PG_ADMIN_URL = os.environ.get("DIFFOPT_TEST_PG_URL", "postgresql+psycopg2://postgres@127.0.0.1:5432/test")
REDIS_URL = os.environ.get("DIFFOPT_TEST_REDIS_URL", "redis://127.0.0.1:6379/0")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.fail(f"shared data folder {SHARED_DATA} is missing (set DIFFOPT_SHARED_DATA)")
    return SHARED_DATA


@pytest.fixture(scope="session")
def _migrated_sqlite(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from service.db.session import upgrade

    path = tmp_path_factory.mktemp("sqlite-template") / "template.sqlite3"
    upgrade(f"sqlite:///{path}")
    return path


@pytest.fixture
def sqlite_url(tmp_path: Path, _migrated_sqlite: Path) -> str:
    """A fresh SQLite database for this test: a copy of one migrated with `alembic upgrade head`."""
    import shutil

    path = tmp_path / "service.sqlite3"
    shutil.copyfile(_migrated_sqlite, path)
    return f"sqlite:///{path}"


@pytest.fixture(scope="session")
def pg_url() -> Iterator[str]:
    """A PostgreSQL database created for this test session, migrated to head, dropped at the end."""
    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url

    from service.db.session import upgrade

    name = f"diffopt_test_{uuid.uuid4().hex[:12]}"
    admin = create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    url = make_url(PG_ADMIN_URL).set(database=name).render_as_string(hide_password=False)
    try:
        upgrade(url)
        yield url
    finally:
        from service.db.session import get_engine

        get_engine(url).dispose()
        with admin.connect() as conn:
            conn.execute(text("SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = :n"), {"n": name})
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}"'))
        admin.dispose()


def stack_settings_class() -> type:
    """One settings class for a whole test stack: the API's fields and the worker's (one object configures both,
    as one environment configures a deployment)."""
    from app.settings import ApiSettings
    from worker.settings import WorkerSettings

    class StackSettings(ApiSettings, WorkerSettings):
        """ApiSettings and WorkerSettings together."""

    return StackSettings


def service_settings(tmp_path: Path, database_url: str, broker_url: str | None = None, **overrides: object):
    """Settings for a test service rooted in `tmp_path` (no environment involved)."""

    values = {"data_dir": tmp_path / "data", "database_url": database_url, "task_queue": f"t-{uuid.uuid4().hex[:8]}"}
    values["broker_url"] = broker_url or f"sqla+sqlite:///{tmp_path / 'broker.sqlite3'}"
    values.update(overrides)
    return stack_settings_class()(**values)


def settings_env(settings) -> dict[str, str]:  # noqa: ANN001
    """The environment that reproduces `settings` in a child process (worker, `diffopt serve`)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("DIFFOPT_")}
    for name, value in settings.model_dump().items():
        if isinstance(value, (list, tuple, dict)):
            env[f"DIFFOPT_{name.upper()}"] = json.dumps(value)  # pydantic-settings reads complex fields as JSON
        elif value is not None:
            env[f"DIFFOPT_{name.upper()}"] = str(value)
    env.pop("DATABASE_URL", None)
    env.pop("BROKER_URL", None)
    env["PYTHONPATH"] = str(REPO_ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def bundle_bytes(frames: int = 12, fps: float = 30.0, **replace: np.ndarray) -> bytes:
    """A small valid track bundle (docs/bundle.md) as .npz bytes: a person standing 4 m in front of a camera
    that moves sideways; `replace` swaps or adds arrays (e.g. to make a wrong shape)."""
    T, W, H = frames, 640, 480
    rng = np.random.default_rng(0)
    keypoints = np.concatenate([rng.uniform(200, 400, (T, 17, 2)), np.full((T, 17, 1), 0.9)], axis=-1)
    rot = np.tile(np.eye(3), (T, 22, 1, 1))
    rot[:, 0] = np.diag([-1.0, -1.0, 1.0])  # pelvis upright in the camera frame (+Y down), facing the camera
    arrays = {
        "format_version": np.int64(1), "fps": np.float64(fps), "image_size": np.array([W, H]),
        "keypoints": keypoints, "init_local_rotmats": rot, "cam_R": np.tile(np.eye(3), (T, 1, 1)),
        "cam_t": np.stack([np.linspace(0, 0.5, T), np.zeros(T), np.full(T, 4.0)], axis=-1),
        "cam_intrinsics": np.tile([500.0, 500.0, W / 2, H / 2], (T, 1)),
    }
    arrays.update(replace)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


@pytest.fixture(scope="session")
def walk_bundle(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """A track bundle made by the project's scenario generator from a real mocap walk (CMU 02_01): 24 frames at
    30 fps, emdb-like keypoint/pose/SLAM noise. Returns the .npz bytes."""
    from diffopt_core.eval.clips import load_mocap_clip
    from diffopt_core.eval.scenario import make_scenario
    from diffopt_core.eval.scenario_config import scenario_preset
    from diffopt_core.io.bundle import save_bundle

    clip = load_mocap_clip(shared_data / "mocap" / "cmu" / "asfamc" / "02" / "02_01.amc.gz")
    scene = make_scenario(clip, scenario_preset("emdb-like"), seed=0, start=0, num_frames=24)
    path = tmp_path_factory.mktemp("walk") / "walk.npz"
    save_bundle(scene.bundle, path)
    return path.read_bytes()
