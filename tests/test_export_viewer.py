"""The viewer pages: routes, static files, and a headless Chromium screenshot test of the animated figure.

The page is served by `app.viewer.routes.router` inside a small FastAPI app whose JSON endpoints stand in for the
service's (same paths, same `X-API-Key` header, same bodies as app/schemas.py) and serve a GLB exported from the
real walk. Chromium (Debian `chromium`) is driven by playwright-core from npm with the system executable.
"""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from fastapi import FastAPI, Header, HTTPException
from fastapi.responses import Response
from fastapi.testclient import TestClient
from test_export_common import REPO, node_path, real_motion
from viewer_assets import crawl

from app.viewer.routes import VENDOR_DIR, router
from diffopt_core.body.canonical import JOINT_NAMES
from diffopt_core.io.glb import export_glb
from diffopt_core.io.previews import PreviewConfig, write_overlay_video

KEY = "test-key-123"
JOB = "0123456789abcdef0123456789abcdef"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--use-angle=swiftshader",
                  "--enable-unsafe-swiftshader"]

_SHOT_JS = r"""
const { chromium } = require(require('path').join(process.argv[1], 'node_modules', 'playwright-core'));
const [, , url, out, exe, flags] = process.argv;
(async () => {
  const browser = await chromium.launch({ executablePath: exe, args: JSON.parse(flags), headless: true });
  const page = await browser.newPage({ viewport: { width: 800, height: 600 } });
  const errors = [];
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  page.on('pageerror', (e) => errors.push(String(e)));
  page.on('requestfailed', (r) => errors.push('request failed: ' + r.url()));
  await page.goto(url);
  await page.waitForFunction(() => document.getElementById('status').textContent === 'running', null, { timeout: 20000 });
  const running = await page.evaluate(() => ({ progress: document.getElementById('progress').value,
    stage: document.getElementById('stage').textContent, message: document.getElementById('message').textContent,
    keyInUrl: window.location.href.includes('key=') }));
  await page.waitForFunction(() => window.diffoptViewer && (window.diffoptViewer.ready || window.diffoptViewer.error),
                             null, { timeout: 60000 });
  const state1 = await page.evaluate(() => ({ ...window.diffoptViewer }));
  await page.waitForTimeout(400);
  await page.locator('#viewport canvas').screenshot({ path: out + '/a.png' });
  await page.waitForTimeout(900);
  await page.locator('#viewport canvas').screenshot({ path: out + '/b.png' });
  await page.click('#play');
  const paused = await page.evaluate(() => window.diffoptViewer.time);
  await page.waitForTimeout(500);
  const stillPaused = await page.evaluate(() => window.diffoptViewer.time);
  const positions = await page.evaluate(() => window.diffoptViewer.positions(['pelvis', 'head', 'left_wrist', 'right_foot', 'camera']));
  await page.$eval('#scrub', (el) => { el.value = '2.5'; el.dispatchEvent(new Event('input')); });
  await page.waitForTimeout(200);
  const scrubbed = await page.evaluate(() => window.diffoptViewer.time);
  await page.check('#view-camera');
  await page.waitForTimeout(300);
  await page.locator('#viewport canvas').screenshot({ path: out + '/c.png' });
  const status = await page.textContent('#status');
  const formOnJobPage = await page.evaluate(() => document.getElementById('key-form').checkVisibility());
  // Read in the same evaluation that sees a decoded frame: the looping video drops to HAVE_METADATA while it seeks
  // back to the start, and on a loaded machine a later read can land in that gap.
  const overlay = await (await page.waitForFunction(() => { const v = document.getElementById('overlay');
    return v.readyState >= 2 && { readyState: v.readyState, width: v.videoWidth, height: v.videoHeight,
                                  duration: v.duration, error: v.error ? v.error.code : null,
                                  visible: v.checkVisibility() }; }, null, { timeout: 20000 })).jsonValue();
  // The jobs page in a fresh tab (no stored key): the form asks for it, refuses a wrong one, lists with the right one.
  const list = await browser.newPage();
  list.on('pageerror', (e) => errors.push(String(e)));
  await list.goto(url.replace(/\/v1\/jobs\/[^#]+/, '/v1/view').replace(/#.*/, ''));
  await list.waitForSelector('#key-form:not([hidden])', { timeout: 20000 });
  await list.fill('#key-input', 'wrong-key');
  await list.click('#key-form button');
  await list.waitForFunction(() => document.getElementById('key-error').textContent.includes('not accepted'));
  await list.fill('#key-input', url.split('#key=')[1]);
  await list.click('#key-form button');
  await list.waitForSelector('#jobs tbody tr', { timeout: 20000 });
  const formAfterKey = await list.evaluate(() => document.getElementById('key-form').checkVisibility());
  const rows = await list.locator('#jobs tbody tr').count();
  const link = await list.getAttribute('#jobs tbody tr a', 'href');
  await browser.close();
  console.log(JSON.stringify({ errors, running, state1, paused, stillPaused, scrubbed, positions, status, rows, link,
                               overlay, formAfterKey, formOnJobPage }));
})().catch((e) => { console.error(String(e)); process.exit(3); });
"""


def _job_body(status: str = "succeeded") -> dict:
    return {"id": JOB, "status": status, "stage": None, "progress": 100.0, "frames": 150, "queue_position": None,
            "attempts": 1, "options": {}, "input": {"kind": "bundle", "name": "walk.npz", "size": 1, "sha256": "0",
                                                    "info": {}},
            "error": None, "created_at": "2026-12-16T17:00:00Z", "started_at": None, "finished_at": None,
            "links": {}}


def _service(glb: bytes, overlay: bytes | None = None) -> FastAPI:
    """The service's job endpoints as the page sees them; the job reports `running` on its first poll."""
    app = FastAPI()
    app.include_router(router)
    polls = {"n": 0}

    def check(key: str | None) -> None:
        if key != KEY:
            raise HTTPException(status_code=401, detail="missing or unknown API key")

    @app.get("/v1/jobs")
    def jobs(x_api_key: str | None = Header(None)) -> dict:
        check(x_api_key)
        return {"items": [_job_body()], "next_cursor": None}

    @app.get("/v1/jobs/{job_id}")
    def job(job_id: str, x_api_key: str | None = Header(None)) -> dict:
        check(x_api_key)
        if job_id != JOB:
            raise HTTPException(status_code=404, detail="no such job")
        polls["n"] += 1
        if polls["n"] == 1:
            return {**_job_body("running"), "stage": "fit:warmup", "progress": 42.0, "eta_s": 75.4}
        return _job_body()

    @app.get("/v1/jobs/{job_id}/artifacts")
    def artifacts(job_id: str, x_api_key: str | None = Header(None)) -> dict:
        check(x_api_key)
        files = {"motion.glb": ("model/gltf-binary", glb), "overlay.mp4": ("video/mp4", overlay)}
        return {"items": [{"name": name, "media_type": media, "size": len(data), "sha256": "0", "etag": '"0"',
                           "url": f"/v1/jobs/{job_id}/artifacts/{name}"}
                          for name, (media, data) in files.items() if data is not None]}

    @app.get("/v1/jobs/{job_id}/artifacts/{name}")
    def artifact(job_id: str, name: str, x_api_key: str | None = Header(None)) -> Response:
        check(x_api_key)
        if name == "overlay.mp4" and overlay is not None:
            return Response(overlay, media_type="video/mp4")
        return Response(glb, media_type="model/gltf-binary")

    return app


def test_routes_serve_pages_and_refuse_traversal() -> None:
    client = TestClient(_service(b""))
    page = client.get(f"/v1/jobs/{JOB}/view")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert f"Job <code>{JOB}</code>" in page.text and "{{" not in page.text
    assert "cdn" not in page.text.lower() and "https://" not in page.text
    assert client.get("/v1/view").status_code == 200
    assert client.get("/v1/jobs/bad%20id/view").status_code == 404
    js = client.get("/v1/viewer/static/job.js")
    assert js.status_code == 200 and js.headers["content-type"].startswith("text/javascript")
    for bad in ("../routes.py", "..%2Froutes.py", "vendor/../../routes.py", ".gitignore", "vendor/addons/../../x",
                "vendor/missing.js"):
        assert client.get(f"/v1/viewer/static/{bad}").status_code == 404, bad


def _fetch(client: TestClient):  # noqa: ANN202
    def fetch(path: str) -> tuple[int, str, str]:
        r = client.get(path)
        return r.status_code, r.headers.get("content-type", ""), r.text
    return fetch


def test_every_asset_the_pages_load_is_served_from_the_package() -> None:
    """three.js is vendored (no npm, no CDN): every module the pages import, recursively, answers 200."""
    assets = crawl(_fetch(TestClient(_service(b""))), [f"/v1/jobs/{JOB}/view", "/v1/view"])
    assert {p: s for p, (s, _) in assets.items() if s != 200} == {}
    scripts = {p.rsplit("/v1/viewer/static/", 1)[-1] for p in assets if p.endswith(".js")}
    assert scripts == {"job.js", "jobs.js", "api.js", "vendor/three.module.js", "vendor/three.core.js",
                       "vendor/addons/loaders/GLTFLoader.js", "vendor/addons/controls/OrbitControls.js",
                       "vendor/addons/utils/BufferGeometryUtils.js", "vendor/addons/utils/SkeletonUtils.js"}
    assert all(assets[p][1].startswith("text/javascript") for p in assets if p.endswith(".js"))
    assert (VENDOR_DIR / "VERSION").read_text() == "three 0.187.0\n"
    assert "const REVISION = '187';" in (VENDOR_DIR / "three.core.js").read_text(encoding="utf-8")[:2000]
    assert (VENDOR_DIR / "LICENSE").read_text(encoding="utf-8").startswith("The MIT License")


@pytest.mark.slow
def test_viewer_module_does_not_import_torch() -> None:
    code = "import sys, app.viewer.routes; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


def _serve(app: FastAPI) -> tuple[str, object]:
    import uvicorn

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    threading.Thread(target=server.run, daemon=True).start()
    deadline = time.time() + 20
    while not server.started and time.time() < deadline:
        time.sleep(0.05)
    assert server.started
    return f"http://127.0.0.1:{port}", server


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install -y "
                                             "--no-install-recommends chromium): no headless browser to drive")
def test_headless_chromium_shows_the_animated_figure(tmp_path: Path) -> None:
    node = node_path()
    assert node and (REPO / "node_modules" / "playwright-core").is_dir(), "needs Node.js and `npm ci`"
    glb = tmp_path / "motion.glb"
    export_glb(real_motion(), glb)
    overlay = tmp_path / "overlay.mp4"
    write_overlay_video(real_motion(), overlay, config=PreviewConfig(max_width=320, max_frames=60))
    base, server = _serve(_service(glb.read_bytes(), overlay.read_bytes()))
    try:
        proc = subprocess.run([node, "-e", _SHOT_JS, str(REPO), f"{base}/v1/jobs/{JOB}/view#key={KEY}", str(tmp_path),
                               CHROMIUM, json.dumps(CHROMIUM_FLAGS)], capture_output=True, text=True, timeout=150,
                              check=False)
    finally:
        server.should_exit = True
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["errors"] == [], result["errors"]
    assert result["running"] == {"progress": 42, "stage": "fit:warmup", "message": "running: 42 %, about 75 s left",
                                 "keyInUrl": False}
    assert result["state1"]["ready"] and result["state1"]["frames"] == 150
    assert abs(result["state1"]["duration"] - 149 / 30) < 1e-3
    assert result["status"] == "succeeded"
    assert result["paused"] == result["stillPaused"], "pause stops the animation"
    assert abs(result["scrubbed"] - 2.5) < 1e-6, "the slider sets the time"
    # three.js reads the file as the exporter meant it: its joints match the motion at the paused time.
    m = real_motion()
    f = result["paused"] * m.fps
    i, u = min(int(f), m.num_frames - 2), f - min(int(f), m.num_frames - 2)
    for name in ("pelvis", "head", "left_wrist", "right_foot"):
        j = JOINT_NAMES.index(name)
        expected = (1 - u) * m.joints_world[i, j] + u * m.joints_world[i + 1, j]
        assert np.abs(np.array(result["positions"][name]) - expected).max() < 0.02, name
    centre = -m.cam_R[i].T @ m.cam_t[i]
    assert np.abs(np.array(result["positions"]["camera"]) - centre).max() < 0.05
    assert result["rows"] == 1 and result["link"].endswith(f"/v1/jobs/{JOB}/view")
    assert result["formAfterKey"] is False and result["formOnJobPage"] is False, "the key form hides once accepted"
    # overlay.mp4 (H.264) decodes in Chromium: a frame is there (HAVE_CURRENT_DATA) at the encoded size.
    ov = result["overlay"]
    assert ov["readyState"] >= 2 and ov["error"] is None and ov["visible"], ov
    assert ov["width"] == 320 and abs(ov["duration"] - 60 / 30) < 0.1, ov
    a = cv2.imread(str(tmp_path / "a.png"))
    b = cv2.imread(str(tmp_path / "b.png"))
    assert a is not None and a.shape[0] > 100
    assert a.reshape(-1, 3).std(0).max() > 10, "the canvas is blank"
    assert len(np.unique(a.reshape(-1, 3) // 16, axis=0)) > 20, "the canvas shows a real scene"
    changed = (np.abs(a.astype(int) - b.astype(int)).max(-1) > 30).mean()
    assert changed > 0.002, f"two screenshots 0.9 s apart should differ (changed pixels: {changed:.4%})"
    # Through the recovered camera, which looks at the pelvis, the body fills the middle of the picture.
    c = cv2.cvtColor(cv2.imread(str(tmp_path / "c.png")), cv2.COLOR_BGR2GRAY)
    h, w = c.shape
    middle = c[int(h * 0.45):int(h * 0.55), int(w * 0.48):int(w * 0.52)]
    assert (middle > 100).mean() > 0.5, "the figure is not at the centre of the recovered camera's view"
