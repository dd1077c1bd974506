// glmono serve: the single-page app. Photo and map side by side, GCPs, calibration,
// live monoplotting both ways, read-outs and exports. Everything is saved by the server
// as it happens; reloading the page restores the project from its files.
import { TiledView, drawGeometry } from "./viewer.js";

const $ = (id) => document.getElementById(id);
const S = {                       // app state
  project: null, gcps: [], calib: null, registration: null, features: { photo: [], map: [] },
  mode: "navigate", pending: null, draft: null, preview: null,
  selected: null, hoverPhoto: null, hoverMap: null, overlay: "none", overlayImg: null,
  layerVisible: {}, busy: 0,
};
window.glmono = S;                // for tests and the curious

// ------------------------------------------------------------------ API + errors
function banner(msg, kind = "error") {
  $("banner-text").textContent = msg;
  $("banner").className = "banner" + (kind === "info" ? " info" : "");
}
$("banner-close").onclick = () => $("banner").classList.add("hidden");
window.addEventListener("error", (e) => banner("Unexpected error in the page: " + (e.message || e)));
window.addEventListener("unhandledrejection", (e) => {
  if (e.reason instanceof ApiError) { e.preventDefault(); return; }  // already in the banner
  banner("Unexpected error: " + (e.reason && e.reason.message || e.reason));
});

class ApiError extends Error {}

async function api(method, url, body, { quiet = false } = {}) {
  const opts = { method, headers: {} };
  if (body instanceof FormData) opts.body = body;
  else if (body !== undefined) { opts.body = JSON.stringify(body); opts.headers["Content-Type"] = "application/json"; }
  busy(1);
  let res;
  try { res = await fetch(url, opts); }
  catch (err) { busy(-1); banner("The glmono server does not answer (is `glmono serve` still running?)"); throw new ApiError(String(err)); }
  busy(-1);
  const type = res.headers.get("content-type") || "";
  const data = type.includes("json") ? await res.json() : await res.text();
  if (!res.ok) {
    const msg = (data && data.error) || `${res.status} ${res.statusText}`;
    if (!quiet) banner(msg);
    throw new ApiError(msg);
  }
  return data;
}

function busy(d) {
  S.busy += d;
  $("status").textContent = S.busy > 0 ? "working…" : "";
  document.body.style.cursor = S.busy > 0 ? "progress" : "";
}

function hint(text) { $("hint").textContent = text || ""; }

// ------------------------------------------------------------------ views
const photoView = new TiledView($("photo-canvas"));
const mapView = new TiledView($("map-canvas"), { flipY: true });
window.glmonoViews = { photo: photoView, map: mapView };  // for tests

function photoLayer(info) {
  return { id: "photo", width: info.width, height: info.height, levels: info.levels, tile: info.tile,
    transform: [1, 0, -0.5, 0, 1, -0.5], url: (z, x, y) => `/api/photo/tiles/${z}/${x}/${y}.jpg?k=${encodeURIComponent(info.name)}` };
}

function mapLayers(list) {
  const stamp = Date.now();
  return list.map((L) => ({ ...L, visible: S.layerVisible[L.id] ?? true,
    opacity: L.id === "hillshade" ? 1 : 0.85,
    url: (z, x, y) => `/api/map/${encodeURIComponent(L.id)}/tiles/${z}/${x}/${y}.png?t=${L.id === "ortho" ? S.orthoStamp : stamp}` }));
}

function renderLayerList() {
  const box = $("layer-list");
  box.innerHTML = "";
  for (const L of mapView.layers) {
    const lab = document.createElement("label");
    const cb = document.createElement("input");
    cb.type = "checkbox"; cb.checked = L.visible !== false; cb.dataset.layer = L.id;
    cb.onchange = () => { L.visible = cb.checked; S.layerVisible[L.id] = cb.checked; mapView.redraw(); };
    lab.append(cb, " " + L.name);
    box.append(lab);
  }
}

// ------------------------------------------------------------------ loading
async function load() {
  const p = await api("GET", "/api/project");
  S.project = p; S.gcps = p.gcps; S.calib = p.calibration; S.registration = p.registration;
  S.orthoStamp = Date.now();
  $("project-name").textContent = p.name;
  document.title = `glmono — ${p.name}`;
  if (p.photo) {
    photoView.setLayers([photoLayer(p.photo)]);
    photoView.fit(-0.5, -0.5, p.photo.width - 0.5, p.photo.height - 0.5);
    $("photo-info").textContent = `${p.photo.name} · ${p.photo.width}×${p.photo.height}`;
  } else {
    $("photo-info").textContent = "no photo: Project → Photo…";
  }
  setMapLayers(p.map_layers);
  if (p.dem) {
    const [l, b, r, t] = p.dem.bounds;
    mapView.fit(l, b, r, t);
    $("map-info").textContent = `${p.dem.crs}`;
    const s = p.dem.suspect_nodata;
    if (s) banner(`The DEM declares no nodata value but ${s.cells.toLocaleString()} cells hold exactly ${s.value} around terrain of ${Math.round(s.low)} to ${Math.round(s.high)} m: if they are missing data, enter ${s.value} in the nodata box next to DEM… and upload the DEM again.`, "info");
  } else if (p.dem_error) {
    $("map-info").textContent = "the DEM cannot be used: Project → DEM…";
    banner(p.dem_error);
  } else {
    $("map-info").textContent = "no DEM: Project → DEM…";
  }
  await loadFeatures();
  renderGcps(); renderCalib();
  showRegisterMask(p.register_mask);
  S.loaded = true;
  if (p.register_job && p.register_job.state === "running") {  // a reload while it runs
    $("find-camera").click();
    followRegisterJob().catch(() => {});
  }
  hint(p.photo && p.dem ? (p.gcps.length < 4 ? "Add GCPs: “Add GCP”, click a point on the photo, then its place on the map." : "") : "");
}

function setMapLayers(list) {
  mapView.setLayers(mapLayers(list));
  renderLayerList();
}

async function loadFeatures() {
  S.features = await api("GET", "/api/features");
  renderFeatures();
}

// ------------------------------------------------------------------ modes
function setMode(m) {
  S.mode = m; S.pending = null; S.draft = null; S.preview = null;
  $("gcp-form").classList.add("hidden");
  if (m !== "register") $("register-form").classList.add("hidden");
  for (const b of document.querySelectorAll("#modes button")) b.classList.toggle("active", b.dataset.mode === m);
  const hints = {
    navigate: "Drag to pan, wheel to zoom. Drag a GCP marker to move it.",
    gcp: "Click the point on the photo, then the same place on the map.",
    point: "Click on the photo (monoplotted to the map) or on the map (projected into the photo).",
    line: "Click vertices on the photo or the map; double-click or Enter to finish, Esc to cancel.",
    polygon: "Click vertices on the photo or the map; double-click or Enter to finish, Esc to cancel.",
    register: "Find camera: click the camera's position on the map, check the fields, then press Find camera.",
  };
  hint(hints[m]);
  redrawAll();
}
for (const b of document.querySelectorAll("#modes button")) b.onclick = () => setMode(b.dataset.mode);

function redrawAll() { photoView.redraw(); mapView.redraw(); }

// ------------------------------------------------------------------ GCP workflow
function nearestGcp(view, p, key) {
  let best = null, bd = 9;
  for (const g of S.gcps) {
    const [sx, sy] = key === "photo" ? view.toScreen(g.u, g.v) : view.toScreen(g.x, g.y);
    const d = Math.hypot(sx - p.sx, sy - p.sy);
    if (d < bd) { bd = d; best = g; }
  }
  return best;
}

function gcpDrag(view, key) {
  return (p) => {
    if (S.mode !== "navigate") return null;
    const g = nearestGcp(view, p, key);
    if (!g) return null;
    S.selected = g.id;
    return {
      move(q) { if (key === "photo") { g.u = q.x; g.v = q.y; } else { g.x = q.x; g.y = q.y; } redrawAll(); },
      async end(q) {
        const body = key === "photo" ? { u: q.x, v: q.y } : { x: q.x, y: q.y };
        try { await api("PUT", `/api/gcps/${encodeURIComponent(g.id)}`, body); }
        finally { S.gcps = await api("GET", "/api/gcps"); renderGcps(); redrawAll(); }
      },
    };
  };
}
photoView.onDragStart = gcpDrag(photoView, "photo");
mapView.onDragStart = gcpDrag(mapView, "map");

function showGcpForm() {
  const { u, v, x, y } = S.pending;
  $("gcp-form").classList.remove("hidden");
  $("gcp-form-coords").textContent = `photo (${u.toFixed(1)}, ${v.toFixed(1)}) → map (${x.toFixed(1)}, ${y.toFixed(1)})`;
  $("gcp-name").value = S.project.next_gcp_id;
  $("gcp-name").focus(); $("gcp-name").select();
  hint("Name the GCP and press Enter (or Save).");
}

async function saveGcp() {
  const { u, v, x, y } = S.pending;
  try {
    await api("POST", "/api/gcps", { id: $("gcp-name").value.trim(), u, v, x, y });
    $("gcp-form").classList.add("hidden");
    S.pending = null;
    hint("GCP saved. Click the next point on the photo.");
  } catch (e) {
    hint("The GCP was not saved (see the message above).");
  } finally {
    await refreshGcps();
  }
}
$("gcp-save").onclick = saveGcp;
$("gcp-cancel").onclick = () => { S.pending = null; $("gcp-form").classList.add("hidden"); redrawAll(); hint(""); };
$("gcp-name").addEventListener("keydown", (e) => { if (e.key === "Enter") saveGcp(); });

async function refreshGcps() {
  const p = await api("GET", "/api/project");
  S.project = p; S.gcps = p.gcps;
  renderGcps(); redrawAll();
}

function residualOf(id) {
  return S.calib ? S.calib.gcps.find((r) => r.id === id) : null;
}

function renderGcps() {
  const tb = $("gcp-table").querySelector("tbody");
  tb.innerHTML = "";
  for (const g of S.gcps) {
    const tr = document.createElement("tr");
    tr.dataset.id = g.id;
    const r = residualOf(g.id);
    tr.className = (g.use ? "" : "check") + (S.selected === g.id ? " selected" : "") +
      (r && r.outlier ? " bad" : "");
    const td = (txt, cls) => { const c = document.createElement("td"); c.textContent = txt; if (cls) c.className = cls; return c; };
    const use = document.createElement("input"); use.type = "checkbox"; use.checked = g.use;
    use.title = "fitted (unchecked: check point, reported but not fitted)";
    use.onchange = async () => { try { await api("PUT", `/api/gcps/${encodeURIComponent(g.id)}`, { use: use.checked }); } finally { await refreshGcps(); } };
    const name = document.createElement("input"); name.className = "name"; name.value = g.id;
    name.onchange = async () => { try { await api("PUT", `/api/gcps/${encodeURIComponent(g.id)}`, { id: name.value.trim() }); } finally { await refreshGcps(); } };
    const del = document.createElement("button"); del.textContent = "×"; del.title = "delete"; del.className = "del";
    del.onclick = async () => { try { await api("DELETE", `/api/gcps/${encodeURIComponent(g.id)}`); } finally { await refreshGcps(); } };
    const c0 = document.createElement("td"); c0.append(use);
    const c1 = document.createElement("td"); c1.className = "name"; c1.append(name);
    const c9 = document.createElement("td"); c9.append(del);
    tr.append(c0, c1, td(g.u.toFixed(1)), td(g.v.toFixed(1)), td(g.x.toFixed(0)), td(g.y.toFixed(0)),
      td(g.z == null ? "—" : g.z.toFixed(1)), td(r && r.residual_px != null ? r.residual_px.toFixed(2) : "", "res"),
      td(r && r.loo_px != null ? r.loo_px.toFixed(2) : "", "res loo"), c9);
    tr.onclick = (e) => {
      if (e.target.tagName === "INPUT" || e.target.tagName === "BUTTON") return;
      S.selected = g.id; renderGcps();
      photoView.centerOn(g.u, g.v); mapView.centerOn(g.x, g.y);
    };
    tb.append(tr);
  }
  const used = S.gcps.filter((g) => g.use).length;
  $("gcp-count").textContent = `${S.gcps.length} (${used} fitted, ${S.gcps.length - used} check)`;
}

function renderCalib() {
  const c = S.calib, box = $("calib-summary");
  if (!c) { box.textContent = "Not calibrated: add at least 4 GCPs and press Calibrate."; return; }
  const f = (v, d = 2) => (v == null ? "—" : Number(v).toFixed(d));
  const cam = c.camera;
  box.innerHTML = "";
  const lines = [
    `leave-one-out ${f(c.loo_rmse_px)} px (what a new point can expect) · RMSE ${f(c.rmse_px)} px · check ${f(c.check_rmse_px)} px`,
    `camera (${f(cam.position[0], 1)}, ${f(cam.position[1], 1)}, ${f(cam.position[2], 1)}) pan ${f(cam.pan)}° tilt ${f(cam.tilt)}° roll ${f(cam.roll)}° f ${f(cam.f, 1)} px`,
    `free: ${(c.free || []).join(", ")}`,
  ];
  if (c.position_note) lines.push(c.position_note);  // Calibrate kept Find camera's prior
  const r = S.registration;
  if (r) {
    lines.push(`found by Find camera: skyline RMS ${f(r.skyline_rmse_px)} px over ${f(100 * r.skyline_match, 0)} % of it · ambiguity ${f(r.ambiguity)} · ${r.auto_gcps} automatic GCPs` +
      (r.hand_picked ? ` + ${r.hand_picked} hand-picked` : "") + ` · ${f(Object.values(r.timings_s || {}).reduce((a, b) => a + b, 0), 1)} s` +
      (r.masked ? " · with the mask" : ""));
    const bands = (r.auto_mask && r.auto_mask.bands) || [];
    if (bands.length) lines.push(`left out as printed (not landscape): ${bands.map((b) => `${b.kind} (${b.side})`).join(", ")}, ${f(100 * r.auto_mask.fraction, 0)} % of the photo`);
  }
  for (const l of lines) { const d = document.createElement("div"); d.textContent = l; box.append(d); }
  for (const w of c.warnings || []) { const d = document.createElement("div"); d.style.color = "#ffb86b"; d.textContent = "⚠ " + w; box.append(d); }
}

$("calibrate").onclick = async () => {
  hint("Calibrating…");
  try {
    const res = await api("POST", "/api/calibrate", { robust: $("robust").checked });
    S.calib = res.calibration; S.registration = null;
    if (S.overlay === "registration") { S.overlay = "none"; $("overlay").value = "none"; }
    S.orthoStamp = Date.now();
    setMapLayers(res.map_layers);
    await refreshGcps();
    renderCalib(); await loadFeatures();
    S.overlayImg = null; loadOverlay();
    const loo = res.calibration.loo_rmse_px;
    hint(`Calibrated: leave-one-out ${loo == null ? "—" : loo.toFixed(2)} px, RMSE ${res.calibration.rmse_px.toFixed(2)} px. Residual vectors (×20) are drawn on the photo.`);
  } catch (e) { hint(""); }
};

// ------------------------------------------------------------------ Find camera
$("find-camera").onclick = () => {
  if (!S.project.photo || !S.project.dem) { banner("Find camera needs a photo and a DEM: Project → Photo…, DEM…"); return; }
  setMode("register");
  const sel = $("reg-ortho"), keep = sel.value;
  sel.innerHTML = '<option value="">DEM hillshade</option>';
  for (const L of mapView.layers.filter((m) => m.id.startsWith("base:"))) {
    const o = document.createElement("option"); o.value = L.name; o.textContent = L.name; sel.append(o);
  }
  sel.value = [...sel.options].some((o) => o.value === keep) ? keep : "";
  $("register-form").classList.remove("hidden");
};
$("reg-cancel").onclick = () => { S.regPos = null; setMode("navigate"); };

async function findCamera() {
  const num = (id) => { const t = $(id).value.trim(); return t === "" ? null : Number(t); };
  const body = { x: num("reg-x"), y: num("reg-y"), z: num("reg-z"), height_above_ground: num("reg-height"),
    position_sigma: num("reg-sigma"), hold_position: $("reg-hold").checked,
    fov: [num("reg-fov-min"), num("reg-fov-max")], ortho: $("reg-ortho").value || null };
  if (body.x == null || body.y == null) { hint("Click the camera's position on the map first."); return; }
  $("reg-run").disabled = true;
  try {
    showRegisterJob(await api("POST", "/api/register", body));
    await followRegisterJob();
  } catch (e) { hint("No camera found (the reason is in the banner above)."); }
  finally { $("reg-run").disabled = false; }
}

// Find camera runs as a job on the server: its progress is polled until it ends (the
// rest of the app keeps working meanwhile)
function showRegisterJob(job) {
  const running = job.state === "running";
  $("reg-progress").classList.toggle("hidden", !running);
  if (!running) return;
  $("reg-bar").max = job.total || 7; $("reg-bar").value = job.done;
  $("reg-stage").textContent = `${job.total ? `stage ${Math.min(job.done + 1, job.total)} of ${job.total}: ` : ""}${job.stage} · ${job.elapsed_s.toFixed(0)} s`;
  hint(`Finding the camera (${job.stage})… the app keeps working meanwhile.`);
}

async function followRegisterJob() {
  let job;
  for (;;) {
    job = await api("GET", "/api/register", undefined, { quiet: true });
    S.registerJob = job;
    showRegisterJob(job);
    if (job.state !== "running") break;
    await new Promise((r) => setTimeout(r, 500));
  }
  if (job.state !== "done") { banner(job.error, job.state === "cancelled" ? "info" : "error"); throw new ApiError(job.error); }
  S.registration = job.registration; S.calib = job.calibration;
  S.orthoStamp = Date.now();
  setMapLayers(job.map_layers);
  S.regPos = null; setMode("navigate");
  await refreshGcps();
  renderCalib(); await loadFeatures();
  S.overlay = "registration"; $("overlay").value = "registration"; S.overlayImg = null;
  photoView.redraw();
  const r = job.registration;
  hint(`Camera found in ${job.elapsed_s.toFixed(0)} s: skyline RMS ${r.skyline_rmse_px.toFixed(2)} px, ${r.auto_gcps} automatic GCPs in the table (edit them and press Calibrate to refit). Cyan: the photo's skyline; red: the DEM's at the camera found.`);
}
$("reg-stop").onclick = () => api("DELETE", "/api/register").then(showRegisterJob, () => {});

function showRegisterMask(mask) {
  $("reg-mask-name").textContent = mask ? `mask: ${mask.name}` : "no mask";
  $("reg-mask-remove").classList.toggle("hidden", !mask);
}
$("reg-mask-file").onchange = (e) => upload(e.target, "/api/register/mask", (res) => { showRegisterMask(res.register_mask); hint("Find camera ignores the mask's white pixels."); });
$("reg-mask-remove").onclick = () => api("DELETE", "/api/register/mask").then((res) => showRegisterMask(res.register_mask), () => {});
$("reg-hold").onchange = () => { $("reg-sigma").disabled = $("reg-hold").checked; };
$("reg-run").onclick = findCamera;

// ------------------------------------------------------------------ overlays
$("overlay").onchange = () => { S.overlay = $("overlay").value; S.overlayImg = null; loadOverlay(); };
function loadOverlay() {
  if (S.overlay === "none") { photoView.redraw(); return; }
  if (S.overlay === "registration") {
    if (!S.registration) { banner("No skyline found yet: use Find camera first.", "info"); $("overlay").value = "none"; S.overlay = "none"; }
    photoView.redraw(); return;
  }
  const img = new Image();
  img.onload = () => { S.overlayImg = img; photoView.redraw(); };
  api("GET", "/api/camera", undefined).then(() => { img.src = `/api/synthetic.png?mode=${S.overlay}&t=${Date.now()}`; })
    .catch(() => { $("overlay").value = "none"; S.overlay = "none"; });
}

photoView.overlays.push((ctx, v) => {
  if (S.overlayImg && S.overlay !== "none" && S.project.photo) {
    const W = S.project.photo.width, H = S.project.photo.height;
    const [x0, y0] = v.toScreen(-0.5, -0.5), [x1, y1] = v.toScreen(W - 0.5, H - 0.5);
    ctx.globalAlpha = S.overlay === "view" ? 0.5 : 1;
    ctx.drawImage(S.overlayImg, x0, y0, x1 - x0, y1 - y0);
    ctx.globalAlpha = 1;
  }
  if (S.overlay === "registration" && S.registration) {  // Find camera's skylines
    const lines = (list, colour, width) => {
      for (const l of list) drawGeometry(ctx, v, { type: "LineString", coordinates: l }, { stroke: colour, width });
    };
    lines(S.registration.photo_skyline, "#00e5ff", 3);   // detected in the photo
    lines(S.registration.dem_skyline, "#ff3b3b", 1.5);   // the DEM's, at the camera found
  }
  // features drawn on the photo, and map features projected into it
  for (const f of S.features.photo) drawGeometry(ctx, v, f.geometry, styleFor(f, "own"));
  for (const f of S.features.map) drawGeometry(ctx, v, f.counterpart, styleFor(f, "other"));
  drawDraft(ctx, v, "photo");
  drawGcps(ctx, v, "photo");
  if (S.hoverMap && S.hoverMap.u != null) cross(ctx, v, S.hoverMap.u, S.hoverMap.v, S.hoverMap.visible ? "#00e5ff" : "#888", S.hoverMap.visible ? "" : "hidden");
});

mapView.overlays.push((ctx, v) => {
  for (const f of S.features.map) drawGeometry(ctx, v, f.geometry, styleFor(f, "own"));
  for (const f of S.features.photo) drawGeometry(ctx, v, f.counterpart, styleFor(f, "other"));
  drawDraft(ctx, v, "map");
  drawGcps(ctx, v, "map");
  if (S.project && S.project.camera) {
    const [cx, cy] = S.project.camera.position;
    const [sx, sy] = v.toScreen(cx, cy);
    ctx.fillStyle = "#ff4fd8"; ctx.beginPath(); ctx.arc(sx, sy, 6, 0, 7); ctx.fill();
    const a = (S.project.camera.pan * Math.PI) / 180;
    ctx.strokeStyle = "#ff4fd8"; ctx.lineWidth = 2; ctx.beginPath(); ctx.moveTo(sx, sy);
    ctx.lineTo(sx + 40 * Math.sin(a), sy - 40 * Math.cos(a)); ctx.stroke();
  }
  if (S.hoverPhoto && S.hoverPhoto.hit) cross(ctx, v, S.hoverPhoto.x, S.hoverPhoto.y, "#00e5ff");
  if (S.mode === "register" && S.regPos) cross(ctx, v, S.regPos.x, S.regPos.y, "#ff4fd8", "camera?");
});

const CLASS_COLOURS = ["#ffd400", "#4dd0e1", "#ff8a65", "#aed581", "#ba68c8", "#f06292", "#90caf9"];
function classColour(c) {
  let h = 0; for (const ch of String(c)) h = (h * 31 + ch.charCodeAt(0)) >>> 0;
  return CLASS_COLOURS[h % CLASS_COLOURS.length];
}
function styleFor(f, which) {
  const col = classColour(f.class);
  const sel = S.selectedFeature && S.selectedFeature.space === f.space && S.selectedFeature.fid === f.fid;
  return { stroke: sel ? "#ffffff" : col, fill: col + (which === "own" ? "40" : "26"), width: sel ? 3 : 2,
    dash: which === "other" ? [6, 3] : null };
}

function cross(ctx, v, x, y, colour, label = "") {
  const [sx, sy] = v.toScreen(x, y);
  ctx.strokeStyle = colour; ctx.lineWidth = 2;
  ctx.beginPath(); ctx.moveTo(sx - 9, sy); ctx.lineTo(sx + 9, sy); ctx.moveTo(sx, sy - 9); ctx.lineTo(sx, sy + 9); ctx.stroke();
  if (label) { ctx.fillStyle = colour; ctx.font = "12px sans-serif"; ctx.fillText(label, sx + 10, sy - 6); }
}

function drawGcps(ctx, v, key) {
  ctx.font = "11px sans-serif";
  for (const g of S.gcps) {
    const [sx, sy] = key === "photo" ? v.toScreen(g.u, g.v) : v.toScreen(g.x, g.y);
    const r = residualOf(g.id);
    const colour = !g.use ? "#8fd3ff" : r && r.outlier ? "#ff6b6b" : "#ffe600";
    if (key === "photo" && r && r.du != null) {  // residual vector, exaggerated 20x
      const [ex, ey] = v.toScreen(g.u + 20 * r.du, g.v + 20 * r.dv);
      ctx.strokeStyle = "#ff3b3b"; ctx.lineWidth = 2;
      ctx.beginPath(); ctx.moveTo(sx, sy); ctx.lineTo(ex, ey); ctx.stroke();
    }
    ctx.strokeStyle = S.selected === g.id ? "#ffffff" : colour; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.arc(sx, sy, 5, 0, 7); ctx.stroke();
    ctx.fillStyle = colour; ctx.fillText(g.id, sx + 7, sy - 6);
  }
  if (S.pending) {
    const p = S.pending;
    const pt = key === "photo" ? [p.u, p.v] : p.x != null ? [p.x, p.y] : null;
    if (pt) cross(ctx, v, pt[0], pt[1], "#ff4fd8", "new");
  }
}

// ------------------------------------------------------------------ drawing features
function draftGeometry(d, closed) {
  const k = d.coords;
  if (d.kind === "point") return k.length ? { type: "Point", coordinates: k[0] } : null;
  if (d.kind === "line") return k.length >= 2 ? { type: "LineString", coordinates: k } : null;
  if (k.length >= 3) return { type: "Polygon", coordinates: [[...k, k[0]]] };
  return closed ? null : k.length === 2 ? { type: "LineString", coordinates: k } : null;
}

function drawDraft(ctx, v, key) {
  const d = S.draft;
  if (d && d.space === key) {
    const g = draftGeometry(d) || (d.coords.length ? { type: "MultiPoint", coordinates: d.coords } : null);
    drawGeometry(ctx, v, g, { stroke: "#ff4fd8", fill: "rgba(255,79,216,0.2)", width: 2 });
    for (const c of d.coords) drawGeometry(ctx, v, { type: "Point", coordinates: c }, { stroke: "#ff4fd8", fill: "#ff4fd8", radius: 3 });
  }
  if (S.preview && S.preview.space !== key) {
    drawGeometry(ctx, v, S.preview.geometry, { stroke: "#ff4fd8", fill: "rgba(255,79,216,0.25)", width: 2, dash: [4, 3] });
  }
}

let previewSeq = 0;
async function updatePreview() {
  const d = S.draft;
  if (!d || !S.project.camera) return;
  const g = draftGeometry(d);
  if (!g) return;
  const seq = ++previewSeq;
  try {
    const res = await api("POST", d.space === "photo" ? "/api/monoplot" : "/api/project", { geometry: g });
    if (seq === previewSeq && S.draft === d) { S.preview = { space: d.space, geometry: res.geometry }; redrawAll(); }
  } catch (e) { /* shown in the banner */ }
}

async function finishDraft() {
  const d = S.draft;
  if (!d) return;
  const g = draftGeometry(d, true);
  if (!g) { hint(d.kind === "polygon" ? "A polygon needs at least 3 vertices." : "A line needs at least 2 vertices."); return; }
  S.draft = null; S.preview = null;
  try {
    const f = await api("POST", `/api/features/${d.space}`, { geometry: g, class: $("feature-class").value.trim() });
    if (!f.counterpart && S.project.camera) banner(d.space === "photo" ? "The feature sees no terrain: nothing was mapped onto the map." : "The feature is hidden from the camera or outside the photo.", "info");
    if (!S.project.camera) banner("Saved. Calibrate the camera to see it in the other view.", "info");
  } finally { await loadFeatures(); redrawAll(); }
}

function drawClick(space, p) {
  const kind = S.mode;
  if (!S.draft || S.draft.space !== space || S.draft.kind !== kind) S.draft = { space, kind, coords: [] };
  S.draft.coords.push([p.x, p.y]);
  if (kind === "point") { finishDraft(); return; }
  updatePreview();
  redrawAll();
}

document.addEventListener("keydown", (e) => {
  if (e.target.tagName === "INPUT") return;
  if (e.key === "Enter") finishDraft();
  if (e.key === "Escape") { S.draft = null; S.preview = null; S.pending = null; $("gcp-form").classList.add("hidden"); redrawAll(); }
  if (e.key === "Backspace" && S.draft) { S.draft.coords.pop(); updatePreview(); redrawAll(); }
});

function renderFeatures() {
  const tb = $("feature-table").querySelector("tbody");
  tb.innerHTML = "";
  let n = 0;
  for (const space of ["photo", "map"]) {
    for (const f of S.features[space]) {
      n++;
      const tr = document.createElement("tr");
      tr.dataset.space = space; tr.dataset.fid = f.fid;
      const td = (t) => { const c = document.createElement("td"); c.textContent = t; return c; };
      const cls = document.createElement("input"); cls.value = f.class; cls.size = 10; cls.className = "class";
      cls.onchange = async () => { try { await api("PUT", `/api/features/${space}/${f.fid}`, { class: cls.value }); } finally { await loadFeatures(); redrawAll(); } };
      const del = document.createElement("button"); del.textContent = "×"; del.title = "delete";
      del.onclick = async () => { try { await api("DELETE", `/api/features/${space}/${f.fid}`); } finally { await loadFeatures(); redrawAll(); } };
      const c3 = document.createElement("td"); c3.append(cls);
      const c5 = document.createElement("td"); c5.append(del);
      const src = f.attributes && f.attributes.imported_from;
      const where = td(src ? "map (imported)" : space);
      if (src) where.title = `imported from ${src}`;
      tr.append(where, td(f.fid), td(f.geometry.type), c3,
        td(f.counterpart ? f.counterpart.type : S.project.camera ? (space === "photo" ? "no terrain" : "hidden") : "—"), c5);
      tr.onclick = (e) => {
        if (e.target.tagName === "INPUT" || e.target.tagName === "BUTTON") return;
        S.selectedFeature = { space, fid: f.fid }; redrawAll();
      };
      tb.append(tr);
    }
  }
  $("feature-count").textContent = `${n}`;
}

// ------------------------------------------------------------------ clicks
photoView.onClick = (p) => {
  if (!S.project.photo) return;
  if (S.mode === "gcp") {
    S.pending = { u: p.x, v: p.y, x: null, y: null };
    $("gcp-form").classList.add("hidden");
    hint("Now click the same place on the map.");
    redrawAll();
  } else if (["point", "line", "polygon"].includes(S.mode)) drawClick("photo", p);
};
photoView.onDblClick = () => { if (S.draft && S.draft.space === "photo") { S.draft.coords.pop(); finishDraft(); } };

mapView.onClick = (p) => {
  if (!S.project.dem) return;
  if (S.mode === "gcp") {
    if (!S.pending) { hint("Click the point on the photo first, then on the map."); return; }
    S.pending.x = p.x; S.pending.y = p.y;
    redrawAll();
    showGcpForm();
  } else if (S.mode === "register") {
    S.regPos = { x: p.x, y: p.y };
    $("reg-x").value = p.x.toFixed(2); $("reg-y").value = p.y.toFixed(2);
    hint("Press Find camera (it takes up to a minute), or click elsewhere on the map to move the position.");
    redrawAll();
  } else if (["point", "line", "polygon"].includes(S.mode)) drawClick("map", p);
};
mapView.onDblClick = () => { if (S.draft && S.draft.space === "map") { S.draft.coords.pop(); finishDraft(); } };

// ------------------------------------------------------------------ read-outs (throttled)
function throttled(fn) {
  let running = false, next = null;
  const go = async (arg) => {
    running = true;
    try { await fn(arg); } catch (e) { /* keep hovering */ }
    running = false;
    if (next !== null) { const a = next; next = null; go(a); }
  };
  return (arg) => { if (running) next = arg; else go(arg); };
}

const fmt = (v, d = 1) => (v == null ? "—" : Number(v).toFixed(d));

const photoReadout = throttled(async (p) => {
  if (!p) { S.hoverPhoto = null; mapView.redraw(); return; }
  const W = S.project.photo.width, H = S.project.photo.height;
  if (p.x < -0.5 || p.y < -0.5 || p.x > W - 0.5 || p.y > H - 0.5) { $("readout").textContent = "outside the photo"; return; }
  if (!S.project.camera) { $("readout").textContent = `photo (${fmt(p.x)}, ${fmt(p.y)}) — calibrate to see world coordinates`; return; }
  const r = await api("GET", `/api/readout/photo?u=${p.x}&v=${p.y}`, undefined, { quiet: true });
  S.hoverPhoto = r; mapView.redraw();
  $("readout").textContent = r.hit
    ? `photo (${fmt(r.u)}, ${fmt(r.v)}) → x ${fmt(r.x, 1)}  y ${fmt(r.y, 1)}  z ${fmt(r.z, 1)} m · distance ${fmt(r.distance / 1000, 3)} km` +
      (r.sigma_h != null ? ` · error ±${fmt(r.sigma_h, 1)} m horizontal, ±${fmt(r.sigma_z, 1)} m vertical (1σ)` : "")
    : `photo (${fmt(r.u)}, ${fmt(r.v)}) → sky / no terrain`;
});

const mapReadout = throttled(async (p) => {
  if (!p) { S.hoverMap = null; photoView.redraw(); return; }
  if (!S.project.camera) {
    const h = await api("GET", `/api/height?x=${p.x}&y=${p.y}`, undefined, { quiet: true });
    $("readout").textContent = `map x ${fmt(p.x)}  y ${fmt(p.y)}  z ${fmt(h.z)} m`;
    return;
  }
  const r = await api("GET", `/api/readout/map?x=${p.x}&y=${p.y}`, undefined, { quiet: true });
  S.hoverMap = r; photoView.redraw();
  $("readout").textContent = `map x ${fmt(r.x)}  y ${fmt(r.y)}  z ${fmt(r.z)} m → ` +
    (r.state === "visible" ? `photo (${fmt(r.u)}, ${fmt(r.v)})` : r.state === "hidden" ? `hidden in the photo (behind terrain) at (${fmt(r.u)}, ${fmt(r.v)})` : r.state);
});

photoView.onHover = (p) => { if (S.project && S.project.photo) photoReadout(p); };
mapView.onHover = (p) => { if (S.project && S.project.dem) mapReadout(p); };

// ------------------------------------------------------------------ uploads + exports
async function upload(input, url, after) {
  const file = input.files[0];
  if (!file) return;
  const fd = new FormData(); fd.append("file", file);
  try { const res = await api("POST", url, fd); if (after) await after(res); }
  finally { input.value = ""; $("project-menu").open = false; }
}
$("upload-photo").onchange = (e) => upload(e.target, "/api/photo", load);
$("upload-dem").onchange = (e) => {
  const crs = $("dem-crs").value.trim(), nodata = $("dem-nodata").value.trim();
  const q = new URLSearchParams();
  if (crs) q.set("dem_crs", crs);
  if (nodata) q.set("dem_nodata", nodata);
  upload(e.target, "/api/dem" + (q.toString() ? "?" + q : ""), load);
};
$("import-map-layer").onchange = (e) => {
  const name = e.target.files[0] && e.target.files[0].name;
  upload(e.target, "/api/features/map/import", async (res) => {
    await loadFeatures(); redrawAll();
    const skipped = Object.entries(res.skipped || {}).map(([why, n]) => `${n} ${why}`).join(", ");
    let msg = `${res.imported} feature${res.imported === 1 ? "" : "s"} imported from ${name}`;
    if (skipped) msg += ` (left out: ${skipped})`;
    if (res.hidden === null) msg += ". Calibrate the camera to see them in the photo.";
    else if (res.hidden) msg += `; ${res.hidden} hidden from the camera or outside the photo.`;
    else msg += ".";
    banner(msg, "info");
  });
};
$("import-labels").onchange = (e) => {
  const name = e.target.files[0] && e.target.files[0].name;
  upload(e.target, "/api/features/labels/import", async (res) => {
    await loadFeatures(); redrawAll();
    banner(`${res.imported} class${res.imported === 1 ? "" : "es"} of ${name} mapped: ` +
      "one polygon per class on the map, the ground the camera saw.", "info");
  });
};
$("upload-layer").onchange = (e) => upload(e.target, "/api/map/layers", (res) => { setMapLayers(res.map_layers); banner(`Base layer ${res.added.name} added.`, "info"); });
$("import-gcps").onchange = (e) => upload(e.target, "/api/gcps/import", async (res) => { await refreshGcps(); banner(`${res.imported} GCPs imported.`, "info"); });

// exports: fetch first so a library error shows in the banner instead of a broken download
for (const a of document.querySelectorAll("a.dl")) {
  a.addEventListener("click", async (e) => {
    if (a.dataset.ok === "1") { a.dataset.ok = ""; return; }
    e.preventDefault();
    $("export-menu").open = false;
    hint("Preparing " + a.textContent + "…");
    busy(1);
    let res;
    try { res = await fetch(a.href); } finally { busy(-1); }
    if (!res.ok) {
      let msg = `${res.status}`;
      try { msg = (await res.json()).error; } catch (err) { /* not JSON */ }
      banner(msg); hint(""); return;
    }
    const blob = await res.blob();
    const name = (res.headers.get("content-disposition") || "").match(/filename="?([^";]+)"?/);
    const link = document.createElement("a");
    link.href = URL.createObjectURL(blob);
    link.download = name ? name[1] : a.href.split("/").pop();
    document.body.append(link); link.click(); link.remove();
    hint("Saved " + link.download + " (a download: not kept in the project folder).");
  });
}

setMode("navigate");
load().catch(() => {});
