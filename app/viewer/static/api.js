// Key handling and JSON API calls shared by the viewer pages. The key is read from `#key=`, `?key=` or the
// page's form, kept in sessionStorage (this tab only) and sent as the X-API-Key header.
const STORE = 'diffopt-api-key';
export const BASE = document.body.dataset.base || '';

export function takeKeyFromUrl() {
  const url = new URL(window.location.href);
  const hash = new URLSearchParams(url.hash.replace(/^#/, ''));
  const key = hash.get('key') || url.searchParams.get('key');
  if (key) {
    sessionStorage.setItem(STORE, key);
    url.searchParams.delete('key');
    hash.delete('key');
    url.hash = hash.toString();
    window.history.replaceState(null, '', url.toString());
  }
  return sessionStorage.getItem(STORE);
}

export class ApiError extends Error {
  constructor(status, message) { super(message); this.status = status; }
}

export async function api(path, { key, as = 'json' } = {}) {
  const res = await fetch(BASE + path, { headers: { 'X-API-Key': key || '' }, cache: 'no-store' });
  if (!res.ok) {
    let detail = res.statusText;
    try { const body = await res.json(); detail = body.detail || body.title || detail; } catch (e) { /* not JSON */ }
    throw new ApiError(res.status, `${res.status}: ${detail}`);
  }
  return as === 'json' ? res.json() : res.arrayBuffer();
}

// Shows the key form; resolves with the key the user enters.
export function askForKey(message) {
  const form = document.getElementById('key-form');
  document.getElementById('key-error').textContent = message || '';
  form.hidden = false;
  return new Promise((resolve) => {
    form.onsubmit = (ev) => {
      ev.preventDefault();
      const key = document.getElementById('key-input').value.trim();
      if (!key) return;
      sessionStorage.setItem(STORE, key);
      form.hidden = true;
      resolve(key);
    };
  });
}

export function forgetKey() { sessionStorage.removeItem(STORE); }

export function setStatus(job) {
  const el = document.getElementById('status');
  el.textContent = job.status;
  el.className = `status ${job.status}`;
}
