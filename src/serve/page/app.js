// flat360 serve: the examiner's page. Every picture comes from the server's engine; this
// script only asks for them, draws clicks and outlines over them, and sends the examiner's
// choices back. The token comes from the page's own address and goes in every request.
"use strict";
const TOKEN = new URLSearchParams(location.search).get("token") || "";
const $ = (id) => document.getElementById(id);
const SVGNS = "http://www.w3.org/2000/svg";

const st = {
  cameras: [], camera: null, recordings: [], rec: null,
  frame: 0, frames: 0, rate: 10, playing: false, skipped: 0,
  views: [], active: 0, nextView: 1,
  mode: "look",
  clicks: { on: null, points: [], verticals: [], pending: null }, // on: "source" | view index
  lastMeasure: null,
};
window.flat360 = st; // read by the browser test

function q(params) {
  const p = new URLSearchParams(params);
  p.set("token", TOKEN);
  return p.toString();
}
async function api(path, params, body) {
  const opts = { headers: { Authorization: "Bearer " + TOKEN } };
  if (body !== undefined) {
    opts.method = "POST";
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  const r = await fetch(path + (params ? "?" + q(params) : ""), opts);
  const j = await r.json();
  if (!r.ok) throw new Error(j.error || r.status);
  return j;
}
function status(text, bad) {
  $("status").textContent = text;
  $("status").className = bad ? "error" : "muted";
}
const base = () => ({ camera: st.camera.name, recording: st.rec.id, at: "frame:" + st.frame });
const viewParams = (v) => ({
  azimuth: v.azimuth.toFixed(4), elevation: v.elevation.toFixed(4), roll: v.roll.toFixed(4),
  hfov: v.hfov.toFixed(4), size: v.size[0] + "x" + v.size[1], type: v.type || "flat",
});
const viewJson = (v) => ({ name: v.name, type: v.type || "flat", azimuth: v.azimuth, elevation: v.elevation, roll: v.roll, hfov: v.hfov, size: v.size });

// ---- cameras and recordings ----
async function loadCameras() {
  st.cameras = await api("/api/cameras");
  const sel = $("camera");
  sel.innerHTML = "";
  for (const c of st.cameras) sel.add(new Option(c.name + " (" + c.projection + ")", c.name));
  await pickCamera();
}
async function pickCamera() {
  st.camera = st.cameras.find((c) => c.name === $("camera").value) || st.cameras[0];
  if (!st.camera) return status("no camera in the configuration", true);
  st.recordings = await api("/api/recordings", { camera: st.camera.name });
  const sel = $("recording");
  sel.innerHTML = "";
  for (const r of st.recordings) {
    const d = r.duration != null ? r.duration.toFixed(2) + " s" : "?";
    sel.add(new Option(r.name + " — " + (r.frames ?? "?") + " frames, " + d + (r.origin === "case" ? " (case)" : ""), r.id));
  }
  if (st.views.length === 0) configViews();
  await pickRecording();
}
async function pickRecording() {
  st.rec = st.recordings.find((r) => r.id === $("recording").value) || st.recordings[0];
  if (!st.rec) return status("no recording in this camera's watch folder", true);
  st.frames = st.rec.frames || 1;
  st.rate = st.rec.frame_rate || 10;
  $("timeline").max = Math.max(0, st.frames - 1);
  clearClicks();
  await seek(0);
  loadBookmarks();
}

// ---- the player ----
let seekSerial = 0;
async function seek(n, quick) {
  n = Math.max(0, Math.min(st.frames - 1, Math.round(n)));
  st.frame = n;
  $("timeline").value = n;
  const serial = ++seekSerial;
  const p = api("/api/position", base()).then((pos) => {
    if (serial !== seekSerial) return;
    $("frameinfo").textContent = "frame " + pos.index + "/" + (pos.frames - 1) + "  pts " + pos.pts + " (" + pos.time_base + ")  t " +
      pos.at + "  wall clock " + (pos.wall_clock || "not in the container");
    $("frameinfo").dataset.frame = pos.index;
  }).catch((e) => status(e.message, true));
  $("source").src = "/api/frame?" + q({ ...base(), max: 1024 });
  const renders = st.views.map((v) => renderView(v, quick));
  await Promise.all([p, ...renders, new Promise((res) => { $("source").onload = res; $("source").onerror = res; })]);
  drawSource();
}
function step(d) { stop(); seek(st.frame + d); }
function stop() { st.playing = false; $("play").textContent = "▶"; }
async function play() {
  if (st.playing) return stop();
  st.playing = true; st.skipped = 0;
  $("play").textContent = "❚❚";
  const t0 = performance.now(), f0 = st.frame;
  let shown = f0;
  while (st.playing) {
    const want = f0 + Math.floor((performance.now() - t0) / 1000 * st.rate);
    if (want >= st.frames) break;
    if (want > shown + 1) st.skipped += want - shown - 1;
    $("skipped").textContent = st.skipped ? "skipped " + st.skipped + " frames (the machine did not keep up)" : "";
    shown = want;
    await seek(want, true);
    const next = t0 + (shown + 1 - f0) * 1000 / st.rate;
    const wait = next - performance.now();
    if (wait > 0) await new Promise((r) => setTimeout(r, wait));
  }
  stop();
  seek(st.frame);
}

// ---- views ----
function addView(v, noRender) {
  const view = { name: v.name || "view" + st.nextView++, type: v.type || "flat", azimuth: v.azimuth || 0, elevation: v.elevation || 0, roll: v.roll || 0,
    hfov: v.hfov || 90, size: v.size || [1280, 720], inflight: 0, serial: 0 };
  st.views.push(view);
  buildViews();
  if (!noRender && st.rec) renderView(view);
  return view;
}
function configViews() {
  st.views = [];
  const cv = (st.camera && st.camera.views) || [];
  for (const v of cv) addView({ ...v, type: v.type === "flat" ? "flat" : v.type }, true);
  if (st.views.length === 0) addView({ name: "view1", azimuth: 0, elevation: -20, hfov: 90 }, true);
  st.active = 0;
  buildViews();
  if (st.rec) st.views.forEach((v) => renderView(v));
}
function quad() {
  st.views = [];
  for (const a of [0, 90, 180, 270]) addView({ name: "quad" + a, azimuth: a, elevation: -20, hfov: 90, size: [960, 540] }, true);
  st.active = 0;
  buildViews();
  st.views.forEach((v) => renderView(v));
}
function buildViews() {
  const box = $("views");
  box.innerHTML = "";
  st.views.forEach((v, k) => {
    const el = document.createElement("div");
    el.className = "view" + (k === st.active ? " active" : "");
    el.innerHTML = '<div class="picture"><img alt="view"><svg class="overlay"></svg></div><div class="caption"><span class="params"></span><button title="remove">✕</button></div>';
    el.dataset.index = k;
    v.el = el;
    v.img = el.querySelector("img");
    v.img.id = "view-" + k;
    v.img.draggable = false;
    v.svg = el.querySelector("svg");
    el.querySelector("button").onclick = () => { st.views.splice(k, 1); st.active = 0; buildViews(); drawSource(); };
    wireView(v, k);
    box.appendChild(el);
    caption(v);
  });
}
function caption(v) {
  v.el.querySelector(".params").textContent = v.name + "  az " + v.azimuth.toFixed(2) + "°  el " + v.elevation.toFixed(2) + "°  roll " +
    v.roll.toFixed(1) + "°  hfov " + v.hfov.toFixed(1) + "°  " + v.size[0] + "×" + v.size[1];
}
function renderView(v, preview) {
  if (!st.rec) return Promise.resolve();
  caption(v);
  const serial = ++v.serial;
  const params = { ...base(), ...viewParams(v) };
  if (preview) params.quality = "preview";
  return new Promise((res) => {
    const im = new Image();
    im.onload = () => {
      if (serial >= (v.shown || 0)) {
        v.shown = serial;
        v.img.src = im.src;
        v.img.dataset.quality = preview ? "preview" : "full";
        v.img.dataset.frame = st.frame;
        v.img.dataset.serial = serial;
      }
      res();
    };
    im.onerror = () => { status("view " + v.name + ": could not render", true); res(); };
    im.src = "/api/view?" + q(params);
  });
}
let restTimer = null;
function changed(v) {
  caption(v);
  drawSource();
  if (!v.busy) {
    v.busy = true;
    renderView(v, true).then(() => { v.busy = false; if (v.dirty) { v.dirty = false; changed(v); } });
  } else v.dirty = true;
  clearTimeout(restTimer);
  restTimer = setTimeout(() => renderView(v).then(drawSource), 250);
}
function setActive(k) {
  if (st.active === k) return;
  st.active = k;
  st.views.forEach((v, i) => v.el.classList.toggle("active", i === k));
  drawSource();
}
function vfov(v) {
  return 2 * Math.atan(Math.tan(v.hfov * Math.PI / 360) * v.size[1] / v.size[0]) * 180 / Math.PI;
}
function pixelOf(img, ev, w, h) {
  const r = img.getBoundingClientRect();
  return [(ev.clientX - r.left) * w / r.width, (ev.clientY - r.top) * h / r.height];
}
function wireView(v, k) {
  const pic = v.el.querySelector(".picture");
  let drag = null;
  pic.addEventListener("pointerdown", (ev) => {
    if (ev.target.classList && ev.target.classList.contains("handle")) return;
    ev.preventDefault(); // no native image drag: it would cancel the pointer
    setActive(k);
    if (st.mode === "measure") { addClick(k, pixelOf(v.img, ev, v.size[0], v.size[1])); return; }
    drag = { x: ev.clientX, y: ev.clientY, az: v.azimuth, el: v.elevation, moved: false };
    pic.setPointerCapture(ev.pointerId);
    pic.style.cursor = "grabbing";
  });
  pic.addEventListener("pointermove", (ev) => {
    if (!drag) return;
    const r = v.img.getBoundingClientRect();
    const dx = ev.clientX - drag.x, dy = ev.clientY - drag.y;
    if (Math.abs(dx) + Math.abs(dy) > 3) drag.moved = true;
    if (!drag.moved) return;
    v.azimuth = ((drag.az - dx * v.hfov / r.width) % 360 + 540) % 360 - 180;
    v.elevation = Math.max(-90, Math.min(90, drag.el + dy * vfov(v) / r.height));
    changed(v);
  });
  pic.addEventListener("pointerup", async (ev) => {
    if (!drag) return;
    pic.style.cursor = "";
    const moved = drag.moved;
    drag = null;
    if (moved) return;
    // A click without a drag aims the view at the point clicked.
    const [u, w] = pixelOf(v.img, ev, v.size[0], v.size[1]);
    try {
      const a = await api("/api/aim", { camera: st.camera.name, recording: st.rec.id, on: "view", u, v: w, ...viewParams(v) });
      v.azimuth = a.azimuth; v.elevation = a.elevation;
      changed(v);
    } catch (e) { status(e.message, true); }
  });
  pic.addEventListener("wheel", (ev) => {
    ev.preventDefault();
    setActive(k);
    v.hfov = Math.max(5, Math.min(170, v.hfov * Math.exp(ev.deltaY * 0.001)));
    changed(v);
  }, { passive: false });
}

// ---- the source frame, the footprint, aiming ----
let fpSerial = 0;
async function drawSource() {
  const svg = $("source-overlay");
  const v = st.views[st.active];
  if (!st.rec) return;
  const [W, H] = st.rec.size || [1, 1];
  svg.setAttribute("viewBox", "0 0 " + W + " " + H);
  svg.setAttribute("preserveAspectRatio", "none");
  const serial = ++fpSerial;
  let lines = [];
  if (v) {
    try { lines = (await api("/api/footprint", { camera: st.camera.name, recording: st.rec.id, ...viewParams(v) })).lines; } catch (e) { status(e.message, true); }
  }
  if (serial !== fpSerial) return;
  svg.innerHTML = "";
  for (const l of lines) {
    const pl = document.createElementNS(SVGNS, "polyline");
    pl.setAttribute("points", l.map((p) => p[0] + "," + p[1]).join(" "));
    pl.setAttribute("fill", "none"); pl.setAttribute("stroke", "#f0c674"); pl.setAttribute("stroke-width", W / 400);
    pl.setAttribute("vector-effect", "non-scaling-stroke");
    pl.setAttribute("class", "footprint");
    svg.appendChild(pl);
  }
  drawClicks();
}
$("source-box").addEventListener("pointerdown", async (ev) => {
  if (!st.rec || (ev.target.classList && ev.target.classList.contains("handle"))) return;
  const [W, H] = st.rec.size;
  const [u, w] = pixelOf($("source"), ev, W, H);
  if (st.mode === "measure") return addClick("source", [u, w]);
  const v = st.views[st.active];
  if (!v) return;
  try {
    const a = await api("/api/aim", { camera: st.camera.name, recording: st.rec.id, u, v: w });
    v.azimuth = a.azimuth; v.elevation = a.elevation;
    changed(v);
  } catch (e) { status(e.message, true); }
});

// ---- measuring ----
const ORDER = () => ($("reference").value === "object" ? ["feet", "head", "reference base", "reference top"] : ["feet", "head"]);
function clearClicks() {
  st.clicks = { on: null, points: [], verticals: [], pending: null };
  st.lastMeasure = null;
  $("measure-result").textContent = "";
  drawClicks();
}
function addClick(on, p) {
  if (!st.clicks.verticals) Object.assign(st.clicks, { verticals: [], pending: null });
  if (st.clicks.on !== null && st.clicks.on !== on) st.clicks = { on: null, points: [], verticals: [], pending: null };
  st.clicks.on = on;
  // A vertical being added takes the next two clicks: its bottom, then its top.
  if (st.clicks.pending) {
    st.clicks.pending.push(p);
    if (st.clicks.pending.length === 2) {
      const [a, b] = st.clicks.pending;
      st.clicks.verticals.push([a[0], a[1], b[0], b[1]]);
      st.clicks.pending = null;
    }
    drawClicks();
    measureNow();
    return;
  }
  if (st.clicks.points.length >= ORDER().length) st.clicks.points = [];
  st.clicks.points.push(p);
  drawClicks();
  measureNow();
}
function overlayOf(on) {
  if (on === "source") return { svg: $("source-overlay"), size: st.rec.size, img: $("source") };
  const v = st.views[on];
  return v ? { svg: v.svg, size: v.size, img: v.img } : null;
}
function drawClicks() {
  document.querySelectorAll(".click-mark").forEach((e) => e.remove());
  const names = ORDER();
  const n = st.clicks.points.length;
  const pending = st.clicks.pending;
  $("next-click").textContent = st.mode !== "measure" ? "" :
    pending ? "next click: " + (pending.length ? "top" : "bottom") + " of the vertical" :
    (n < names.length ? "next click: " + names[n] : "drag a point to refine");
  const vs = st.clicks.verticals || [];
  $("verticals").textContent = vs.length ? vs.length + (vs.length === 1 ? " vertical" : " verticals") + " levelling the camera" : "";
  if (st.clicks.on === null) return;
  const o = overlayOf(st.clicks.on);
  if (!o) return;
  const [W, H] = o.size;
  o.svg.setAttribute("viewBox", "0 0 " + W + " " + H);
  o.svg.setAttribute("preserveAspectRatio", "none");
  const pts = st.clicks.points;
  const r = W / 160;
  if (pts.length >= 2) line(o.svg, pts[0], pts[1], "#cc6666");
  if (pts.length >= 4) line(o.svg, pts[2], pts[3], "#8abeb7");
  for (const q of vs) line(o.svg, [q[0], q[1]], [q[2], q[3]], "#f0c674");
  for (const q of pending || []) {
    const c = document.createElementNS(SVGNS, "circle");
    c.setAttribute("cx", q[0]); c.setAttribute("cy", q[1]); c.setAttribute("r", r / 2);
    c.setAttribute("fill", "#f0c674"); c.setAttribute("class", "click-mark");
    o.svg.appendChild(c);
  }
  pts.forEach((p, k) => {
    const c = document.createElementNS(SVGNS, "circle");
    c.setAttribute("cx", p[0]); c.setAttribute("cy", p[1]); c.setAttribute("r", r);
    c.setAttribute("fill", "none"); c.setAttribute("stroke", k < 2 ? "#cc6666" : "#8abeb7"); c.setAttribute("stroke-width", r / 3);
    c.setAttribute("class", "click-mark handle");
    c.dataset.k = k;
    c.addEventListener("pointerdown", (ev) => {
      ev.stopPropagation();
      c.setPointerCapture(ev.pointerId);
      const move = (e2) => { pts[k] = pixelOf(o.img, e2, W, H); c.setAttribute("cx", pts[k][0]); c.setAttribute("cy", pts[k][1]); };
      const up = () => { c.removeEventListener("pointermove", move); c.removeEventListener("pointerup", up); drawClicks(); measureNow(); };
      c.addEventListener("pointermove", move);
      c.addEventListener("pointerup", up);
    });
    o.svg.appendChild(c);
    const t = document.createElementNS(SVGNS, "text");
    t.setAttribute("x", p[0] + r * 1.5); t.setAttribute("y", p[1]); t.setAttribute("fill", "#fff");
    t.setAttribute("font-size", r * 3); t.setAttribute("class", "click-mark");
    t.textContent = names[k] || "";
    o.svg.appendChild(t);
  });
}
function line(svg, a, b, colour) {
  const l = document.createElementNS(SVGNS, "line");
  l.setAttribute("x1", a[0]); l.setAttribute("y1", a[1]); l.setAttribute("x2", b[0]); l.setAttribute("y2", b[1]);
  l.setAttribute("stroke", colour); l.setAttribute("stroke-dasharray", "4 3"); l.setAttribute("class", "click-mark");
  l.setAttribute("vector-effect", "non-scaling-stroke");
  svg.appendChild(l);
}
function measureBody() {
  const pts = st.clicks.points;
  if (pts.length < ORDER().length) return null;
  const h = parseFloat($("reference-height").value);
  const body = { feet: pts[0], head: pts[1] };
  if ($("reference").value === "object") Object.assign(body, { reference_base: pts[2], reference_top: pts[3], reference_height: h });
  else body.camera_height = h;
  if (st.clicks.on !== "source") body.view = viewJson(st.views[st.clicks.on]);
  if ((st.clicks.verticals || []).length) body.verticals = st.clicks.verticals.map((q) => q.slice());
  return body;
}
async function measureNow() {
  const body = measureBody();
  if (!body) return;
  // Answers can come back out of order (a drag sends many): only the latest one is shown.
  const seq = (st.measureSeq = (st.measureSeq || 0) + 1);
  try {
    const m = await api("/api/measure", null, { ...base(), ...body });
    if (seq !== st.measureSeq) return;
    st.lastMeasure = body;
    const el = $("measure-result");
    el.textContent = "height " + m.height.toFixed(1) + " ± " + m.height_sigma.toFixed(1) + " (one sigma)\n" +
      "camera height " + m.camera_height.toFixed(1) + " ± " + m.camera_height_sigma.toFixed(1) + "\n" +
      "ground distance " + m.ground_distance.toFixed(1) + " ± " + m.ground_distance_sigma.toFixed(1) + "\n" +
      "dominated by " + (m.dominant || "—");
    el.dataset.height = m.height;
    el.dataset.sigma = m.height_sigma;
  } catch (e) { if (seq === st.measureSeq) $("measure-result").textContent = e.message; }
}

// ---- bookmarks ----
async function loadBookmarks() {
  let list = [];
  try { list = await api("/api/bookmarks"); } catch (e) { status(e.message, true); }
  const ul = $("bookmarks");
  ul.innerHTML = "";
  list.forEach((b, i) => { b.index = i; });
  for (const b of list) {
    if (st.camera && b.camera !== st.camera.name) continue;
    const li = document.createElement("li");
    const a = document.createElement("a");
    a.textContent = b.name + " — frame " + b.frame + (b.note ? " — " + b.note : "");
    a.onclick = async () => {
      if (b.recording !== st.rec.id) { $("recording").value = b.recording; await pickRecording(); }
      if (b.view && st.views[st.active]) Object.assign(st.views[st.active], b.view);
      await seek(b.frame);
    };
    li.appendChild(a);
    const del = document.createElement("button");
    del.textContent = "×";
    del.title = "delete this bookmark";
    del.className = "bookmark-delete";
    del.onclick = async () => {
      try {
        await api("/api/bookmarks", null, { delete: b.index, name: b.name });
        loadBookmarks();
      } catch (e) { status(e.message, true); }
    };
    li.appendChild(del);
    ul.appendChild(li);
  }
}
$("bookmark-add").onclick = async () => {
  const v = st.views[st.active];
  try {
    await api("/api/bookmarks", null, { name: $("bookmark-name").value || "frame " + st.frame, camera: st.camera.name, recording: st.rec.id,
      frame: st.frame, view: v ? viewJson(v) : null, note: $("bookmark-note").value });
    loadBookmarks();
  } catch (e) { status(e.message, true); }
};

// ---- export ----
$("export").onclick = async () => {
  const out = $("export-result");
  out.className = "mono";
  out.textContent = "exporting…";
  const body = { ...base(), views: st.views.map(viewJson), note: $("note").value || null };
  if (st.lastMeasure) {
    body.measurement = { ...st.lastMeasure };
    if (body.measurement.view) body.measurement.view = { ...body.measurement.view };
  }
  try {
    const r = await api("/api/export", null, body);
    const v = r.verification;
    out.className = "mono " + (v.ok ? "ok" : "bad");
    out.textContent = "written to the case:\n" + r.files.map((f) => "  " + f.path + "  sha256 " + f.sha256.slice(0, 16) + "…").join("\n") +
      "\nledger: " + r.ledger + "\nreport: " + r.report + "\nverification: " + (v.ok ? "passed — " + v.summary : "FAILED — " + v.error);
    out.dataset.ok = v.ok;
  } catch (e) { out.className = "mono bad"; out.textContent = e.message; }
};

// ---- keys and controls ----
document.addEventListener("keydown", (ev) => {
  if (ev.target.tagName === "INPUT" || ev.target.tagName === "SELECT") return;
  const v = st.views[st.active];
  const fine = ev.altKey ? 0.1 : 1;
  const k = ev.key;
  if (k === "ArrowLeft") step(ev.shiftKey ? -Math.round(st.rate) : -1);
  else if (k === "ArrowRight") step(ev.shiftKey ? Math.round(st.rate) : 1);
  else if (k === " ") play();
  else if (v && "wasdqe+-".includes(k.toLowerCase())) {
    const s = { a: [-fine, 0, 0, 0], d: [fine, 0, 0, 0], w: [0, fine, 0, 0], s: [0, -fine, 0, 0], q: [0, 0, -fine, 0], e: [0, 0, fine, 0], "+": [0, 0, 0, -fine], "-": [0, 0, 0, fine] }[k.toLowerCase()];
    v.azimuth += s[0]; v.elevation = Math.max(-90, Math.min(90, v.elevation + s[1])); v.roll += s[2]; v.hfov = Math.max(5, Math.min(170, v.hfov + s[3] * 2));
    changed(v);
  } else return;
  ev.preventDefault();
});
$("camera").onchange = () => { st.views = []; pickCamera(); };
$("recording").onchange = pickRecording;
$("timeline").addEventListener("input", () => { stop(); seek(+$("timeline").value, true); });
$("timeline").addEventListener("change", () => seek(+$("timeline").value));
$("back-frame").onclick = () => step(-1);
$("fwd-frame").onclick = () => step(1);
$("back-second").onclick = () => step(-Math.round(st.rate));
$("fwd-second").onclick = () => step(Math.round(st.rate));
$("play").onclick = play;
$("add-view").onclick = () => { const v = st.views[st.active] || {}; addView({ azimuth: (v.azimuth || 0) + 45, elevation: v.elevation || 0, hfov: v.hfov || 90 }); };
$("quad").onclick = quad;
$("config-views").onclick = configViews;
$("measure-clear").onclick = clearClicks;
$("vertical-add").onclick = () => {
  if (!st.clicks.verticals) Object.assign(st.clicks, { verticals: [], pending: null });
  st.clicks.pending = [];
  drawClicks();
};
$("reference").onchange = clearClicks;
document.querySelectorAll('input[name="mode"]').forEach((r) => r.addEventListener("change", () => { st.mode = r.value; drawClicks(); }));

$("source").draggable = false;
loadCameras().then(() => status("ready")).catch((e) => status(e.message, true));
