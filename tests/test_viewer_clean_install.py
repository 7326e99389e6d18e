"""The README's first command on a clean clone: the install alone serves a working viewer.

The repository is cloned (what is committed, nothing ignored or built here), a fresh virtual environment gets
the README's `pip install -e '.[video]'`, and `diffopt serve --workers 0` from that environment answers the job
page, the jobs page and every script, stylesheet and module they load (`viewer_assets.crawl`) with 200. No npm,
no node_modules. A wheel built from the clone carries the same files (package data), so a non-editable install
serves them too.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import httpx
import pytest
from conftest import REPO_ROOT
from viewer_assets import crawl

JOB = "0123456789abcdef0123456789abcdef"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run(cmd: list[str], cwd: Path, timeout: float, env: dict | None = None) -> str:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False)
    assert proc.returncode == 0, f"{cmd} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
    return proc.stdout


@pytest.mark.slow  # 242 s with a warm pip cache: the install is most of it
def test_the_readme_install_on_a_clean_clone_serves_every_viewer_asset(tmp_path: Path) -> None:
    clone, venv = tmp_path / "clone", tmp_path / "venv"
    _run(["git", "clone", "-q", "--no-hardlinks", str(REPO_ROOT), str(clone)], tmp_path, 120)
    assert not (clone / "node_modules").exists()
    _run([sys.executable, "-m", "venv", str(venv)], tmp_path, 120)
    _run([str(venv / "bin" / "pip"), "install", "-q", "--disable-pip-version-check", "-e", ".[video]"], clone, 1500)
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("DIFFOPT_", "PYTHON", "VIRTUAL_ENV")) and k not in ("DATABASE_URL", "BROKER_URL")}
    env["DIFFOPT_DATA_DIR"] = str(tmp_path / "data")
    where = _run([str(venv / "bin" / "python"), "-c", "import app.viewer.routes as r; print(r.STATIC_DIR)"],
                 tmp_path, 60, env).strip()
    assert Path(where) == clone / "app" / "viewer" / "static", f"the viewer must come from the clone: {where}"

    port, log = _free_port(), (tmp_path / "serve.log").open("wb")
    serve = subprocess.Popen([str(venv / "bin" / "diffopt"), "serve", "--port", str(port), "--workers", "0"],
                             cwd=tmp_path, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                if httpx.get(base + "/readyz", timeout=2).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert serve.poll() is None and time.monotonic() < deadline, (tmp_path / "serve.log").read_text()[-4000:]
            time.sleep(0.5)

        def fetch(path: str) -> tuple[int, str, str]:
            r = httpx.get(base + path, timeout=30)
            return r.status_code, r.headers.get("content-type", ""), r.text

        assets = crawl(fetch, [f"/v1/jobs/{JOB}/view", "/v1/view"])
        licence = httpx.get(base + "/v1/viewer/static/vendor/LICENSE", timeout=30)
    finally:
        os.killpg(serve.pid, signal.SIGTERM)
        serve.wait(timeout=60)
        log.close()
    assert {p: s for p, (s, _) in assets.items() if s != 200} == {}
    assert any(p.endswith("/vendor/three.core.js") for p in assets)
    assert any(p.endswith("/vendor/addons/loaders/GLTFLoader.js") for p in assets)
    assert len([p for p in assets if p.endswith(".js")]) == 9
    assert licence.status_code == 200 and "MIT License" in licence.text


def test_the_wheel_ships_the_viewer_and_three_js(tmp_path: Path) -> None:
    clone = tmp_path / "clone"
    _run(["git", "clone", "-q", "--no-hardlinks", str(REPO_ROOT), str(clone)], tmp_path, 120)
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(tmp_path / "dist"),
          str(clone)], tmp_path, 600)
    wheel = next((tmp_path / "dist").glob("diffopt-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    static = "app/viewer/static/"
    expected = {"job.html", "jobs.html", "job.js", "jobs.js", "api.js", "viewer.css", "vendor/LICENSE",
                "vendor/VERSION", "vendor/three.module.js", "vendor/three.core.js",
                "vendor/addons/loaders/GLTFLoader.js", "vendor/addons/controls/OrbitControls.js",
                "vendor/addons/utils/BufferGeometryUtils.js", "vendor/addons/utils/SkeletonUtils.js"}
    assert {static + n for n in expected} <= names, sorted({static + n for n in expected} - names)
