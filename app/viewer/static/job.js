// One job: its status while it runs, then its GLB played with three.js, the root trajectory and camera path.
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { api, askForKey, forgetKey, setStatus, takeKeyFromUrl, BASE } from './api.js';

const jobId = document.body.dataset.job;
const message = (text) => { document.getElementById('message').textContent = text; };
const state = { ready: false, error: null, time: 0, duration: 0, playing: true, frames: 0, fps: 0 };
window.diffoptViewer = state; // read by the screenshot test and handy in the console

async function waitForJob(key) {
  for (;;) {
    const job = await api(`/v1/jobs/${encodeURIComponent(jobId)}`, { key });
    setStatus(job);
    document.getElementById('progress').value = job.progress || 0;
    const where = job.status === 'queued' && job.queue_position != null ? `queue position ${job.queue_position}` : '';
    document.getElementById('stage').textContent = job.stage || where;
    if (job.status === 'succeeded') return job;
    if (job.status === 'failed' || job.status === 'canceled') {
      message(job.error ? `${job.status}: ${job.error.message}` : job.status);
      return null;
    }
    const eta = job.eta_s == null ? '' : `, about ${job.eta_s < 90 ? `${Math.round(job.eta_s)} s` : `${Math.round(job.eta_s / 60)} min`} left`;
    message(`${job.status}: ${Math.round(job.progress || 0)} %${eta}`);
    await new Promise((r) => setTimeout(r, 2000));
  }
}

function lineFromTrack(track, color, lift) {
  const v = track.values;
  const pts = [];
  for (let i = 0; i < v.length; i += 3) pts.push(new THREE.Vector3(v[i], v[i + 1] + lift, v[i + 2]));
  const line = new THREE.Line(new THREE.BufferGeometry().setFromPoints(pts),
    new THREE.LineBasicMaterial({ color }));
  line.name = 'path';
  return line;
}

function trackOf(clip, name) { return clip.tracks.find((t) => t.name === name); }

function show(gltf, artifacts) {
  const container = document.getElementById('viewport');
  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  container.appendChild(renderer.domElement);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0x2a2d31);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 2.0));
  const sun = new THREE.DirectionalLight(0xffffff, 2.0);
  sun.position.set(3, 6, 4);
  scene.add(sun);
  scene.add(gltf.scene);
  // The skinned body's bounds are those of its rest pose at the origin: never cull it as it walks away.
  gltf.scene.traverse((o) => { if (o.isSkinnedMesh) o.frustumCulled = false; });

  const clip = gltf.animations[0];
  const mixer = new THREE.AnimationMixer(gltf.scene);
  const action = mixer.clipAction(clip);
  action.play();
  const extras = gltf.asset.extras || {};
  state.duration = clip.duration;
  state.frames = extras.frames || 0;
  state.fps = extras.fps || 0;

  // Root trajectory: the floor bone carries (x, 0, z); the pelvis adds its height.
  const root = trackOf(clip, 'root.position');
  if (root) scene.add(lineFromTrack(root, 0x3da5ff, 0.01));
  const camTrack = trackOf(clip, 'camera.position');
  if (camTrack) scene.add(lineFromTrack(camTrack, 0xffa23d, 0));
  const box = new THREE.Box3();
  scene.traverse((o) => { if (o.name === 'path') box.expandByObject(o); });
  box.expandByPoint(new THREE.Vector3(0, 1.8, 0));
  const center = box.getCenter(new THREE.Vector3());
  const size = Math.max(3, box.getSize(new THREE.Vector3()).length());

  const orbit = new THREE.PerspectiveCamera(45, 1, 0.05, 500);
  orbit.position.set(center.x + size * 0.6, 1.6 + size * 0.35, center.z + size * 0.8);
  const controls = new OrbitControls(orbit, renderer.domElement);
  controls.target.set(center.x, 0.9, center.z);
  controls.update();
  const recovered = gltf.cameras.length ? gltf.cameras[0] : null;
  const camBox = document.getElementById('view-camera');
  camBox.disabled = !recovered;
  const camNode = gltf.scene.getObjectByName('camera');
  let marker = null;
  if (camNode) { // a small frustum outline where the recovered camera is, looking down its -Z
    const d = 0.35, w = 0.2, h = 0.12;
    const p = [[0, 0, 0], [-w, -h, -d], [w, -h, -d], [w, h, -d], [-w, h, -d]].map((v) => new THREE.Vector3(...v));
    const edges = [0, 1, 0, 2, 0, 3, 0, 4, 1, 2, 2, 3, 3, 4, 4, 1].map((i) => p[i]);
    marker = new THREE.LineSegments(new THREE.BufferGeometry().setFromPoints(edges),
      new THREE.LineBasicMaterial({ color: 0xffa23d }));
    camNode.add(marker);
  }

  const play = document.getElementById('play');
  const scrub = document.getElementById('scrub');
  const label = document.getElementById('time');
  scrub.max = String(clip.duration);
  play.onclick = () => { state.playing = !state.playing; play.textContent = state.playing ? 'Pause' : 'Play'; };
  scrub.oninput = () => { state.playing = false; play.textContent = 'Play'; mixer.setTime(Number(scrub.value)); };
  document.getElementById('controls').hidden = false;
  for (const a of artifacts) {
    const link = document.createElement('a');
    link.textContent = a.name;
    link.href = '#';
    link.onclick = (ev) => { ev.preventDefault(); download(a); };
    document.getElementById('downloads').append(link, ' ');
  }

  function resize() {
    const w = container.clientWidth || 640;
    const h = container.clientHeight || 480;
    renderer.setSize(w, h, false);
    orbit.aspect = w / h;
    orbit.updateProjectionMatrix();
    if (recovered) { recovered.aspect = w / h; recovered.updateProjectionMatrix(); }
  }
  window.addEventListener('resize', resize);
  resize();

  const clock = new THREE.Clock();
  renderer.setAnimationLoop(() => {
    const dt = clock.getDelta();
    if (state.playing) mixer.update(dt);
    state.time = action.time;
    if (state.playing) scrub.value = String(action.time);
    label.textContent = `${action.time.toFixed(2)} s` + (state.fps ? ` / frame ${Math.round(action.time * state.fps) + 1}` : '');
    const through = camBox.checked && recovered;
    if (marker) marker.visible = !through;
    renderer.render(scene, through ? recovered : orbit);
  });
  // World positions of named nodes (joints, camera) at the current time, for tests and the console.
  state.positions = (names) => Object.fromEntries(names.map((n) => {
    const o = gltf.scene.getObjectByName(n);
    return [n, o ? o.getWorldPosition(new THREE.Vector3()).toArray() : null];
  }));
  message('');
  state.ready = true;
}

let currentKey = null;
async function artifactUrl(artifact) { // artifacts need the X-API-Key header, so a <video src> cannot fetch them
  const buf = await api(`/v1/jobs/${encodeURIComponent(jobId)}/artifacts/${encodeURIComponent(artifact.name)}`,
    { key: currentKey, as: 'bytes' });
  return URL.createObjectURL(new Blob([buf], { type: artifact.media_type }));
}

// overlay.mp4 (H.264), the skeleton over the input video, plays in a corner of the viewport.
async function showOverlay(artifacts) {
  const mp4 = artifacts.find((a) => a.name === 'overlay.mp4');
  if (!mp4) return;
  const video = document.getElementById('overlay');
  video.src = await artifactUrl(mp4);
  video.hidden = false;
  video.play().catch(() => { /* autoplay refused: the controls still play it */ });
}

async function download(artifact) {
  const url = await artifactUrl(artifact);
  const a = document.createElement('a');
  a.href = url;
  a.download = artifact.name;
  a.click();
  setTimeout(() => URL.revokeObjectURL(url), 1000);
}

async function main() {
  let key = takeKeyFromUrl();
  for (;;) {
    if (!key) key = await askForKey();
    currentKey = key;
    try {
      const job = await waitForJob(key);
      if (!job) return;
      const list = await api(`/v1/jobs/${encodeURIComponent(jobId)}/artifacts`, { key });
      const glb = list.items.find((a) => a.name.endsWith('.glb'));
      if (!glb) { message('This job has no GLB artifact (it was not among the requested exports).'); return; }
      message('loading the motion ...');
      const bytes = await api(`/v1/jobs/${encodeURIComponent(jobId)}/artifacts/${encodeURIComponent(glb.name)}`,
        { key, as: 'bytes' });
      const gltf = await new GLTFLoader().parseAsync(bytes, '');
      show(gltf, list.items);
      await showOverlay(list.items);
      return;
    } catch (err) {
      if (err.status === 401) { forgetKey(); key = await askForKey('That key was not accepted.'); continue; }
      state.error = String(err.message || err);
      message(err.status === 404 ? 'No such job for this key.' : `Error: ${state.error}`);
      return;
    }
  }
}

document.getElementById('jobs-link').href = `${BASE}/v1/view`;
main();
