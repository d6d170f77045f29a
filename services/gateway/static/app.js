// lostcargo live view: the newest left image with the fused stixels drawn over it, coloured by
// distance (near red, far green), a status row per service instance, stage latencies, a config form.
"use strict";

const NEAR_M = 5, FAR_M = 60;
const canvas = document.getElementById("canvas");
const ctx = canvas.getContext("2d");
// what the page has drawn, read by the browser test and handy when debugging
const view = (window.lostcargo = { framesDrawn: 0, stixelsDrawn: 0, lastFrameId: null, statusRows: 0, errors: [] });
let latest = null, loading = false;

function distanceColour(d) {
  if (d === null || !isFinite(d)) return "rgb(160,160,160)";
  const t = Math.min(1, Math.max(0, (d - NEAR_M) / (FAR_M - NEAR_M)));
  return `hsl(${Math.round(120 * t)}, 100%, 50%)`;
}

function drawLegend() {
  const bar = document.getElementById("legend-bar"), c = bar.getContext("2d");
  for (let x = 0; x < bar.width; x++) {
    c.fillStyle = distanceColour(NEAR_M + (FAR_M - NEAR_M) * x / (bar.width - 1));
    c.fillRect(x, 0, 1, bar.height);
  }
  document.getElementById("legend-near").textContent = `${NEAR_M} m`;
  document.getElementById("legend-far").textContent = `≥ ${FAR_M} m`;
}

function draw(img, det) {
  if (canvas.width !== img.naturalWidth || canvas.height !== img.naturalHeight) {
    canvas.width = img.naturalWidth; canvas.height = img.naturalHeight;
  }
  ctx.drawImage(img, 0, 0);
  let n = 0;
  if (det && det.stixels) {
    ctx.lineWidth = Math.max(1, canvas.width / 512);
    for (const s of det.stixels) {
      const h = s.v_bottom - s.v_top + 1;
      ctx.fillStyle = distanceColour(s.distance_m);
      ctx.globalAlpha = 0.45; ctx.fillRect(s.u, s.v_top, s.width, h);
      ctx.globalAlpha = 1; ctx.strokeStyle = ctx.fillStyle; ctx.strokeRect(s.u, s.v_top, s.width, h);
      n++;
    }
  }
  view.framesDrawn++; view.stixelsDrawn += n; view.lastFrameId = det ? det.frame_id : null;
  const info = det ? `frame ${det.frame_id} · ${n} stixels${det.degraded ? " · degraded, missing " + det.missing.join(", ") : ""}` : "no fused frame yet";
  document.getElementById("frame-info").textContent = info;
}

function refreshImage() {
  if (loading) return;
  loading = true;
  const det = latest;
  const img = new Image();
  img.onload = () => { loading = false; draw(img, det); };
  img.onerror = () => { loading = false; };
  img.src = "/frames/latest.jpg" + (det ? `?frame_id=${det.frame_id}` : "") + (det ? "&" : "?") + "t=" + Date.now();
}

function onDetections(det) { latest = det; refreshImage(); }

function startStream() {
  if (!window.EventSource) { setInterval(pollDetections, 500); return; }
  const es = new EventSource("/stream");
  es.addEventListener("detections", (e) => onDetections(JSON.parse(e.data)));
  es.onerror = () => { view.errors.push("stream error"); };
}

async function pollDetections() {
  const r = await fetch("/detections/latest");
  if (r.ok) onDetections(await r.json());
}

function cell(tr, text) { const td = document.createElement("td"); td.textContent = text; tr.appendChild(td); }
const fmt = (x, d = 1) => (x === null || x === undefined ? "–" : Number(x).toFixed(d));

async function refreshStatus() {
  try {
    const st = await (await fetch("/status")).json();
    const body = document.querySelector("#status-table tbody");
    body.replaceChildren();
    for (const i of st.instances) {
      const tr = document.createElement("tr");
      tr.dataset.service = i.service; tr.className = i.up ? "up" : "down";
      const errs = Object.values(i.errors || {}).reduce((a, b) => a + b, 0);
      [i.service, i.instance, i.up ? "up" : "down", i.state ?? "–", fmt(i.fps), i.frames_in ?? "–",
       i.frames_out ?? "–", i.frames_dropped ?? "–", fmt(i.latency_p50_ms), fmt(i.latency_p95_ms), errs,
       i.config_revision ?? "–", i.restarts].forEach((t) => cell(tr, t));
      body.appendChild(tr);
    }
    view.statusRows = st.instances.length;
    view.services = [...new Set(st.instances.map((i) => i.service))];
    const lat = document.querySelector("#latency-table tbody");
    lat.replaceChildren();
    for (const [name, s] of Object.entries(st.pipeline.stages)) {
      const tr = document.createElement("tr");
      [name, fmt(s.age_p50_ms), fmt(s.age_p95_ms), fmt(s.compute_p50_ms)].forEach((t) => cell(tr, t));
      lat.appendChild(tr);
    }
    const ready = await fetch("/readyz");
    const badge = document.getElementById("ready");
    badge.textContent = ready.ok ? "ready" : "not ready";
    badge.className = "badge " + (ready.ok ? "ok" : "bad");
  } catch (e) { view.errors.push(String(e)); }
}

async function loadConfigServices() {
  const cfg = await (await fetch("/config")).json();
  const sel = document.getElementById("config-service");
  for (const name of Object.keys(cfg.services)) {
    const o = document.createElement("option"); o.value = o.textContent = name; sel.appendChild(o);
  }
  if (cfg.services.fusion) sel.value = "fusion";
}

document.getElementById("config-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  const out = document.getElementById("config-result");
  let patch;
  try { patch = JSON.parse(document.getElementById("config-patch").value); }
  catch (err) { out.textContent = "not JSON: " + err; return; }
  const service = document.getElementById("config-service").value;
  const r = await fetch(`/config/${encodeURIComponent(service)}`, {
    method: "PATCH", body: JSON.stringify(patch),
    headers: { "Content-Type": "application/json",
               "Authorization": "Bearer " + document.getElementById("config-token").value },
  });
  out.textContent = `${r.status} ${JSON.stringify(await r.json(), null, 1)}`;
});

drawLegend();
loadConfigServices();
refreshStatus();
setInterval(refreshStatus, 1000);
pollDetections().finally(startStream);
refreshImage();
