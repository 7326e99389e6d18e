// The jobs of a key, newest first, refreshed every 3 s while any is queued or running.
import { api, askForKey, forgetKey, takeKeyFromUrl, BASE } from './api.js';

let key = takeKeyFromUrl();
const body = document.querySelector('#jobs tbody');
let cursor = null;

function row(job) {
  const tr = document.createElement('tr');
  const cells = [
    new Date(job.created_at).toLocaleString(), null, job.input ? job.input.name : '', job.status,
    `${Math.round(job.progress || 0)} %`, job.stage || (job.error ? job.error.message : ''),
  ];
  for (const value of cells) {
    const td = document.createElement('td');
    if (value === null) {
      const a = document.createElement('a');
      a.href = `${BASE}/v1/jobs/${encodeURIComponent(job.id)}/view`;
      a.textContent = job.id.slice(0, 12);
      td.appendChild(a);
    } else {
      td.textContent = value;
    }
    tr.appendChild(td);
  }
  return tr;
}

async function load(append) {
  const query = append && cursor ? `?cursor=${encodeURIComponent(cursor)}` : '';
  const page = await api(`/v1/jobs${query}`, { key });
  if (!append) body.replaceChildren();
  for (const job of page.items) body.appendChild(row(job));
  cursor = page.next_cursor;
  document.getElementById('more').hidden = !cursor;
  document.getElementById('jobs').hidden = false;
  document.getElementById('status').textContent = `${body.children.length} jobs`;
  return page.items.some((j) => j.status === 'queued' || j.status === 'running');
}

async function main() {
  for (;;) {
    if (!key) key = await askForKey();
    try {
      const active = await load(false);
      if (!active) break;
      await new Promise((r) => setTimeout(r, 3000));
    } catch (err) {
      if (err.status === 401) { forgetKey(); key = await askForKey('That key was not accepted.'); continue; }
      document.getElementById('status').textContent = String(err.message);
      await new Promise((r) => setTimeout(r, 5000));
    }
  }
}

document.getElementById('more').onclick = () => load(true);
main();
