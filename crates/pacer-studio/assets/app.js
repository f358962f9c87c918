// pacer studio page: holds the context (patches + pairs) and asks the server for the costmap
// and path after every change. Plain JS + canvas, no build step: the server embeds this file
// (and map.js, map mode, which uses the helpers defined here).
"use strict";

const S = {
  session: null,
  info: null,
  images: {},          // id -> {id, width, height, name, img: HTMLImageElement}
  bev: null,           // session image id of the BEV
  source: null,        // session image id shown in the source canvas
  patches: [],         // {id, image, crop: [x, y, w, h], terrain}
  pairs: [],           // [preferredId, otherId]
  pending: null,       // patch id clicked first when forming a pair
  selectedPair: null,  // index into pairs, for the keyboard
  badPairs: new Set(), // indices the last error named
  start: null,
  goal: null,
  nextClick: "start",
  result: null,        // last costmap response
  inFlight: false,
  dirty: false,
  gen: 0,              // bumped on every change; see update()
  changedAt: 0,
  patchCounter: 0,
};
// Latencies (ms, change -> drawn) for people and for the browser test to read.
window.studioStats = { updates: [], lastError: null, drawn: 0, discarded: 0 };
window.studioIdle = () => !S.inFlight && !S.dirty;

const $ = (id) => document.getElementById(id);

// ---- errors: in the banner, and beside the control that caused them ------------------------
// A user scrolled to an export or map mode button does not see the banner, so each group of
// controls has its own line (`${slot}-error`). A success clears its own line, and the banner
// if the banner was showing that group's error.
let bannerFrom = null;

function fail(slot, msg) {
  window.studioStats.lastError = msg;
  const e = $("error");
  e.textContent = msg; e.hidden = false; e.title = "click to dismiss";
  bannerFrom = slot;
  const f = $(`${slot}-error`);
  f.textContent = msg; f.hidden = false;
}

function ok(slot) {
  const f = $(`${slot}-error`);
  f.hidden = true; f.textContent = "";
  if (bannerFrom === slot) {
    $("error").hidden = true; $("error").textContent = "";
    bannerFrom = null;
    window.studioStats.lastError = null;
  }
}
$("error").addEventListener("click", () => { $("error").hidden = true; bannerFrom = null; });

// `as`: "blob" for the downloads, whatever their content type (path.json is JSON, but the page
// hands it to the browser as a file, not as an object).
async function api(path, opts = {}, as = "auto") {
  const r = await fetch(path.startsWith("/") ? path : `/api/sessions/${S.session}/${path}`, opts);
  const type = r.headers.get("content-type") || "";
  if (!r.ok) {
    let msg = `${r.status} ${r.statusText}`;
    if (type.includes("json")) msg = (await r.json()).error || msg;
    throw new Error(msg);
  }
  if (as === "blob") return r.blob();
  if (as === "buffer") return r.arrayBuffer();
  return type.includes("json") ? r.json() : r.blob();
}

// The compact costmap reply (docs/STUDIO.md, "The costmap reply"): "PCF1", a little-endian u32
// n, n bytes of JSON (the reply without its costs), then width * height little-endian f32
// costs, NaN where masked. A 2048 x 1024 costmap is 8 MiB this way, not 20 MB of JSON text.
function parseCostmap(buf) {
  const magic = String.fromCharCode(...new Uint8Array(buf, 0, 4));
  if (magic !== "PCF1") throw new Error(`the costmap reply starts with ${JSON.stringify(magic)}, not PCF1`);
  const n = new DataView(buf).getUint32(4, true);
  const res = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 8, n)));
  const cells = res.width * res.height;
  if (buf.byteLength !== 8 + n + 4 * cells) throw new Error("the costmap reply is truncated");
  // The server pads the header so the floats start at a multiple of 4, as Float32Array needs.
  // Float32Array reads the machine's byte order, little-endian on every browser's platform.
  res.costs = new Float32Array(buf, 8 + n, cells);
  res.replyBytes = buf.byteLength;
  return res;
}

const postJson = (path, body, as) => api(path, {
  method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(body),
}, as);
// An uploaded file goes as bytes, whatever the browser takes its type for: the server refuses
// state-changing requests without a JSON or upload content type (docs/STUDIO.md, "Security").
const postFile = (path, file) => api(path, {
  method: "POST", headers: { "content-type": "application/octet-stream" }, body: file,
});

function loadImageElement(url) {
  return new Promise((resolve, reject) => {
    const img = new Image();
    img.onload = () => resolve(img);
    img.onerror = () => reject(new Error(`cannot load ${url}`));
    img.src = url;
  });
}

async function addImage(meta, asBev) {
  meta.img = await loadImageElement(`/api/sessions/${S.session}/${meta.url}`);
  S.images[meta.id] = meta;
  if (asBev) { S.bev = meta.id; S.start = null; S.goal = null; S.nextClick = "start"; clickHint(); }
  S.source = meta.id;
  drawSource();
  changed();
}

// Canvas pixels per CSS pixel: the canvases are drawn at 768 px and shown smaller on a laptop,
// so text and marks are scaled by this to keep their size on screen.
function cssScale(c) {
  const w = c.getBoundingClientRect().width;
  return w > 0 ? c.width / w : 1;
}

// ---- patches: labels, pairs in the page's words ---------------------------------------------
// The server's messages use the same words: "pair 1: p1 (grass) > p2".
const label = (p) => (p.terrain && p.terrain.trim() ? `${p.id} (${p.terrain.trim()})` : p.id);
const patchById = (id) => S.patches.find((p) => p.id === id);

function badge(text) {
  const b = document.createElement("span");
  b.className = "badge"; b.textContent = text;
  return b;
}

function pairHint() {
  $("pair-hint").textContent = S.pending === null
    ? "click the preferred patch, then the other"
    : `${S.pending} is preferred: now click the other patch (Esc cancels)`;
}

// ---- source canvas: show an image, cut patches by dragging -------------------------------
function sourceScale(meta) { return Math.min(768 / meta.width, 384 / meta.height); }

function drawSource(box) {
  const c = $("source"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  const meta = S.images[S.source];
  if (!meta) return;
  const k = sourceScale(meta), css = cssScale(c);
  g.imageSmoothingEnabled = false;
  g.drawImage(meta.img, 0, 0, meta.width * k, meta.height * k);
  $("source-name").textContent = `Showing: ${meta.name} (${meta.width} x ${meta.height}).`;
  g.font = `bold ${Math.round(12 * css)}px system-ui, sans-serif`;
  g.textBaseline = "top";
  for (const p of S.patches.filter((q) => q.image === S.source)) {
    const [x, y, w, h] = p.crop.map((v) => v * k);
    const chosen = S.pending === p.id;
    // A dark rim under a light line: visible on grass, asphalt and snow alike.
    g.lineWidth = 4 * css; g.strokeStyle = "rgba(0, 0, 0, 0.7)"; g.strokeRect(x, y, w, h);
    g.lineWidth = 2 * css; g.strokeStyle = chosen ? "#ff9100" : "#ffffff"; g.strokeRect(x, y, w, h);
    const tw = g.measureText(p.id).width + 8 * css, th = 16 * css;
    g.fillStyle = chosen ? "#e65100" : "#1d1d2b";
    g.fillRect(x, y, tw, th);
    g.fillStyle = "#ffffff";
    g.fillText(p.id, x + 4 * css, y + 2 * css);
  }
  if (box) {
    g.lineWidth = 2 * css; g.strokeStyle = "#ff9100";
    g.strokeRect(box[0] * k, box[1] * k, box[2] * k, box[3] * k);
  }
}

function eventPixel(canvas, ev, meta) {
  const r = canvas.getBoundingClientRect();
  const k = sourceScale(meta) * r.width / canvas.width;
  return [(ev.clientX - r.left) / k, (ev.clientY - r.top) / k];
}

// The box from the press point towards the pointer, its side a multiple of the patch size.
function snapBox(p0, p1, meta) {
  const ps = S.info.patch_size;
  const side = Math.max(ps, Math.round(Math.max(Math.abs(p1[0] - p0[0]), Math.abs(p1[1] - p0[1])) / ps) * ps);
  const s = Math.min(side, meta.width, meta.height);
  let x = p1[0] < p0[0] ? p0[0] - s : p0[0];
  let y = p1[1] < p0[1] ? p0[1] - s : p0[1];
  x = Math.max(0, Math.min(Math.round(x), meta.width - s));
  y = Math.max(0, Math.min(Math.round(y), meta.height - s));
  return [x, y, s, s];
}

let drag = null;
$("source").addEventListener("mousedown", (ev) => {
  const meta = S.images[S.source];
  if (!meta) return;
  drag = { p0: eventPixel($("source"), ev, meta), meta };
});
$("source").addEventListener("mousemove", (ev) => {
  if (!drag) return;
  drawSource(snapBox(drag.p0, eventPixel($("source"), ev, drag.meta), drag.meta));
});
window.addEventListener("mouseup", (ev) => {
  if (!drag) return;
  const box = snapBox(drag.p0, eventPixel($("source"), ev, drag.meta), drag.meta);
  const image = drag.meta.id;
  drag = null;
  S.patchCounter += 1;
  S.patches.push({ id: `p${S.patchCounter}`, image, crop: box, terrain: "" });
  renderPatches();
  drawSource();
});

function patchCanvas(p) {
  const c = document.createElement("canvas");
  c.width = p.crop[2]; c.height = p.crop[3];
  const meta = S.images[p.image];
  if (meta) c.getContext("2d").drawImage(meta.img, p.crop[0], p.crop[1], p.crop[2], p.crop[3], 0, 0, p.crop[2], p.crop[3]);
  return c;
}

function renderPatches() {
  const box = $("patches");
  box.replaceChildren();
  for (const p of S.patches) {
    const d = document.createElement("div");
    d.className = "patch" + (S.pending === p.id ? " selected" : "");
    d.dataset.patch = p.id;
    const c = patchCanvas(p);
    c.title = `${p.id}: click to pair`;
    c.addEventListener("click", () => pickForPair(p.id));
    const name = document.createElement("input");
    name.placeholder = "terrain";
    name.value = p.terrain || "";
    name.title = "patches with one terrain name are one terrain for the contradiction check";
    name.addEventListener("change", () => { p.terrain = name.value; renderPairs(); changed(); });
    const del = document.createElement("button");
    del.textContent = "✕";
    del.title = "delete the patch and its pairs";
    del.addEventListener("click", () => {
      S.patches = S.patches.filter((q) => q.id !== p.id);
      S.pairs = S.pairs.filter(([a, b]) => a !== p.id && b !== p.id);
      if (S.pending === p.id) S.pending = null;
      S.selectedPair = null;
      renderPatches(); renderPairs(); drawSource(); changed();
    });
    const side = document.createElement("div");
    side.className = "side";
    const top = document.createElement("div");
    top.append(badge(p.id), " ", del);
    side.append(top, name);
    d.append(c, side);
    box.append(d);
  }
  pairHint();
}

function pickForPair(id) {
  if (S.pending === null) { S.pending = id; renderPatches(); drawSource(); return; }
  if (S.pending === id) {
    // Kept pending: the user meant a pair and clicked the same patch again.
    fail("pairs", `pair not made: ${id} was clicked twice, and a patch cannot be preferred to itself; click a different patch (Esc cancels)`);
    return;
  }
  if (S.pairs.length >= S.info.max_pairs) {
    fail("pairs", `pair not made: contexts hold at most ${S.info.max_pairs} pairs`);
  } else {
    S.pairs.push([S.pending, id]);
    S.selectedPair = S.pairs.length - 1;
  }
  S.pending = null;
  renderPatches(); renderPairs(); drawSource(); changed();
}

function cancelPending() {
  if (S.pending === null) return false;
  S.pending = null;
  renderPatches(); drawSource();
  return true;
}

function deletePair(k) {
  S.pairs.splice(k, 1);
  S.selectedPair = null;
  renderPairs(); changed();
}

function renderPairs() {
  const ol = $("pairs");
  ol.replaceChildren();
  S.pairs.forEach(([a, b], k) => {
    const li = document.createElement("li");
    li.dataset.pair = String(k + 1);
    li.tabIndex = 0;
    li.classList.toggle("selected", S.selectedPair === k);
    li.classList.toggle("bad", S.badPairs.has(k));
    li.title = "click to select; Delete removes the selected pair";
    const pa = patchById(a), pb = patchById(b);
    const text = (cls, t) => { const x = document.createElement("span"); x.className = cls; x.textContent = t; return x; };
    const btn = (glyph, action, f) => {
      const x = document.createElement("button");
      x.textContent = glyph; x.title = action; x.dataset.action = action;
      x.addEventListener("click", () => { f(); renderPairs(); changed(); });
      return x;
    };
    li.append(
      text("num", `pair ${k + 1}:`),
      patchCanvas(pa), text("name", label(pa)), text("gt", ">"), patchCanvas(pb), text("name", label(pb)),
      btn("⇄", "swap", () => { S.pairs[k] = [b, a]; }),
      btn("↑", "up", () => { if (k > 0) { [S.pairs[k - 1], S.pairs[k]] = [S.pairs[k], S.pairs[k - 1]]; S.selectedPair = k - 1; } }),
      btn("↓", "down", () => { if (k + 1 < S.pairs.length) { [S.pairs[k + 1], S.pairs[k]] = [S.pairs[k], S.pairs[k + 1]]; S.selectedPair = k + 1; } }),
      btn("✕", "delete", () => { S.pairs.splice(k, 1); S.selectedPair = null; }),
    );
    li.addEventListener("click", (ev) => {
      if (ev.target.closest("button")) return;
      S.selectedPair = k;
      renderPairs();
    });
    ol.append(li);
  });
}

document.addEventListener("keydown", (ev) => {
  if (ev.key === "Escape") {
    if (cancelPending()) ev.preventDefault();
    return;
  }
  // Delete in a text field edits the text; only elsewhere does it remove a pair.
  const t = ev.target;
  if (t && (t.isContentEditable || ["INPUT", "SELECT", "TEXTAREA"].includes(t.tagName))) return;
  if ((ev.key === "Delete" || ev.key === "Backspace") && S.selectedPair !== null && S.selectedPair < S.pairs.length) {
    ev.preventDefault();
    deletePair(S.selectedPair);
  }
});

// ---- the costmap: one request in flight, the newest state wins ---------------------------
function request() {
  const used = new Set(S.pairs.flat());
  return {
    bev: S.bev,
    context: {
      patches: S.patches.filter((p) => used.has(p.id)).map((p) => {
        const q = { id: p.id, image: p.image, crop: p.crop };
        if (p.terrain && p.terrain.trim()) q.terrain = p.terrain.trim();
        return q;
      }),
      pairs: S.pairs,
    },
    start: S.start && S.goal ? S.start : null,
    goal: S.start && S.goal ? S.goal : null,
    lambda: Number($("lambda").value),
  };
}

function changed() {
  S.changedAt = performance.now();
  S.gen += 1;
  if (S.bev === null || S.pairs.length === 0) {
    // Nothing to ask for: drop any queued follow-up. The answer still in flight belongs to an
    // older generation with no follow-up, so update() will not paint it over the empty map.
    S.dirty = false;
    S.result = null;
    S.badPairs = new Set();
    drawMap();
    ok("pairs");
    $("status").textContent = S.bev === null ? "load a BEV" : "form a pair";
    return;
  }
  if (S.inFlight) { S.dirty = true; return; }
  update();
}

async function update() {
  S.inFlight = true;
  S.dirty = false;
  const t0 = S.changedAt, gen = S.gen;
  // An answer for an older state is still shown while a follow-up for the newest is queued
  // (the map keeps up with a dragged slider), but not once the context has been cleared.
  const stale = () => gen !== S.gen && !S.dirty;
  try {
    // Always the compact reply: the page costs BEVs of up to 2048 x 1024.
    const res = parseCostmap(await postJson("costmap", { ...request(), format: "f32" }, "buffer"));
    if (stale()) { window.studioStats.discarded += 1; return; }
    S.result = res;
    ok("pairs");
    if (S.badPairs.size) { S.badPairs = new Set(); renderPairs(); }
    drawMap();
    const ms = performance.now() - t0;
    window.studioStats.updates.push({ ms, server: res.timing_ms, cached: res.cached, bytes: res.replyBytes });
    window.studioStats.drawn += 1;
    $("status").textContent = `updated in ${ms.toFixed(0)} ms (server ${res.timing_ms.server.toFixed(0)} ms)`;
    if (res.warnings.length) $("status").textContent += " — " + res.warnings.join("; ");
  } catch (e) {
    if (stale()) { window.studioStats.discarded += 1; return; }
    // Messages count pairs from 1, as the list does.
    S.badPairs = new Set([...e.message.matchAll(/pair (\d+)/g)].map((m) => Number(m[1]) - 1));
    renderPairs();
    fail("pairs", e.message);
    $("status").textContent = "not updated";
  } finally {
    S.inFlight = false;
    if (S.dirty) update();
  }
}

function heatImage(res) {
  const lut = S.info.colormap;
  const img = new ImageData(res.width, res.height);
  const d = img.data, masked = [128, 128, 128];
  res.costs.forEach((c, i) => {
    const rgb = Number.isNaN(c) ? masked : lut[Math.max(0, Math.min(255, Math.round(c * 255)))];
    d[4 * i] = rgb[0]; d[4 * i + 1] = rgb[1]; d[4 * i + 2] = rgb[2]; d[4 * i + 3] = 255;
  });
  const off = document.createElement("canvas");
  off.width = res.width; off.height = res.height;
  off.getContext("2d").putImageData(img, 0, 0);
  return off;
}

function drawColorbar() {
  const c = $("colorbar"), g = c.getContext("2d");
  const img = new ImageData(1, 256);
  // Row 0 is the top of the bar: cost 1, least preferred.
  S.info.colormap.forEach((rgb, i) => img.data.set([rgb[0], rgb[1], rgb[2], 255], 4 * (255 - i)));
  g.putImageData(img, 0, 0);
}

function drawMap() {
  const meta = S.images[S.bev];
  const heat = meta && S.result ? heatImage(S.result) : null;
  for (const id of ["overlay", "heat"]) {
    const c = $(id), g = c.getContext("2d");
    g.clearRect(0, 0, c.width, c.height);
    if (!meta) continue;
    const k = sourceScale(meta), css = cssScale(c);
    g.imageSmoothingEnabled = false;
    const res = S.result;
    if (id === "overlay") {
      g.drawImage(meta.img, 0, 0, meta.width * k, meta.height * k);
      if (res) {
        g.globalAlpha = Number($("opacity").value) / 100;
        g.drawImage(heat, 0, 0, res.width * k, res.height * k);
        g.globalAlpha = 1;
      }
    } else if (res) {
      g.drawImage(heat, 0, 0, res.width * k, res.height * k);
    }
    if (res && res.path) {
      g.strokeStyle = "#00e5ff"; g.lineWidth = Math.max(3, 3 * css);
      g.beginPath();
      res.path.forEach(([r, col], i) => (i ? g.lineTo : g.moveTo).call(g, (col + 0.5) * k, (r + 0.5) * k));
      g.stroke();
    }
    for (const [cell, colour] of [[S.start, "#2f2"], [S.goal, "#f22"]]) {
      if (!cell) continue;
      g.fillStyle = colour; g.strokeStyle = "#000"; g.lineWidth = css;
      g.beginPath(); g.arc((cell[1] + 0.5) * k, (cell[0] + 0.5) * k, 6 * css, 0, 2 * Math.PI); g.fill(); g.stroke();
    }
  }
  const res = S.result;
  $("path-info").textContent = !res ? "" : res.path
    ? `path: ${res.path.length} cells, length ${res.path_length_cells.toFixed(1)} cells, cost ${res.path_cost.toFixed(1)}`
    : res.plan_error ? `no path: ${res.plan_error}` : "click the map to set a start and a goal";
}

function clickHint() { $("click-next").textContent = `click the map to set the ${S.nextClick}`; }

$("overlay").addEventListener("click", (ev) => {
  const meta = S.images[S.bev];
  if (!meta) return;
  const [x, y] = eventPixel($("overlay"), ev, meta);
  const cell = [Math.min(meta.height - 1, Math.floor(y)), Math.min(meta.width - 1, Math.floor(x))];
  if (S.nextClick === "start") { S.start = cell; S.nextClick = "goal"; } else { S.goal = cell; S.nextClick = "start"; }
  clickHint();
  drawMap();
  changed();
});
$("clear-path").addEventListener("click", () => {
  S.start = null; S.goal = null; S.nextClick = "start";
  clickHint();
  changed();
});
$("opacity").addEventListener("input", drawMap);
$("lambda").addEventListener("input", () => { $("lambda-value").textContent = $("lambda").value; changed(); });
// The marks are sized in CSS pixels, so a new canvas size redraws them.
window.addEventListener("resize", () => { drawSource(); drawMap(); });

// ---- loading images ------------------------------------------------------------------------
$("upload").addEventListener("change", async (ev) => {
  const f = ev.target.files[0];
  if (!f) return;
  try {
    await addImage(await postFile("images", f), true);
    ok("load");
  } catch (e) { fail("load", `${f.name}: ${e.message}`); }
  ev.target.value = "";
});
$("load-world").addEventListener("click", async () => {
  $("status").textContent = "generating the world…";
  try {
    await addImage(await postJson("images/world", { seed: Number($("seed").value) }), true);
    ok("load");
  } catch (e) { fail("load", e.message); }
});
$("load-example").addEventListener("click", async () => {
  try {
    await addImage(await postJson("images/example", { name: $("example").value }), true);
    ok("load");
  } catch (e) { fail("load", e.message); }
});
$("show-gallery").addEventListener("click", async () => {
  const g = $("gallery");
  g.hidden = !g.hidden;
  if (g.children.length) return;
  try {
    const list = (await api("/api/terrains")).terrains;
    for (const t of list) {
      const img = document.createElement("img");
      img.src = t.url; img.title = `${t.class}/${t.file}`; img.loading = "lazy";
      img.addEventListener("click", async () => {
        try { await addImage(await postJson("images/terrain", { index: t.index }), false); ok("load"); } catch (e) { fail("load", e.message); }
      });
      g.append(img);
    }
  } catch (e) { fail("load", `terrain gallery: ${e.message}`); }
});

// ---- export and import ---------------------------------------------------------------------
document.querySelectorAll("[data-export]").forEach((b) => b.addEventListener("click", async () => {
  const kind = b.dataset.export;
  const slot = kind === "context.zip" ? "context" : "export";
  try {
    const blob = await postJson(`export/${kind}`, request(), "blob");
    const a = document.createElement("a");
    a.href = URL.createObjectURL(blob); a.download = kind; a.click();
    setTimeout(() => URL.revokeObjectURL(a.href), 10000);
    ok(slot);
  } catch (e) { fail(slot, `${kind}: ${e.message}`); }
}));
$("import").addEventListener("change", async (ev) => {
  const f = ev.target.files[0];
  if (!f) return;
  try {
    const res = await postFile("import", f);
    for (const m of res.images) { m.img = await loadImageElement(`/api/sessions/${S.session}/${m.url}`); S.images[m.id] = m; }
    // A bundle is a whole context: it replaces the patches as well as the pairs, and its
    // patches are labelled afresh, so no import can repeat an id the page holds.
    S.patchCounter = 0;
    const rename = new Map();
    S.patches = res.context.patches.map((p) => {
      S.patchCounter += 1;
      rename.set(p.id, `p${S.patchCounter}`);
      return { ...p, id: `p${S.patchCounter}`, terrain: p.terrain || "" };
    });
    S.pairs = res.context.pairs.map(([a, b]) => [rename.get(a), rename.get(b)]);
    S.pending = null; S.selectedPair = null; S.badPairs = new Set();
    renderPatches(); renderPairs(); drawSource(); changed();
    ok("context");
  } catch (e) { fail("context", `${f.name}: ${e.message}`); }
  ev.target.value = "";
});

// Started once map.js has run too: both scripts are parsed before DOMContentLoaded.
window.addEventListener("DOMContentLoaded", async function main() {
  try {
    S.info = await api("/api/info");
    S.session = (await postJson("/api/sessions", {})).session;
    $("model").textContent = `model: ${S.info.model}`;
    $("patch-size").textContent = S.info.patch_size;
    $("load-world").disabled = !S.info.worlds;
    $("show-gallery").disabled = !S.info.worlds;
    $("status").textContent = "load a BEV";
    drawColorbar();
    for (const n of (await api("/api/examples")).examples) {
      const o = document.createElement("option"); o.textContent = n; $("example").append(o);
    }
    await window.studioMapInit();
    document.body.dataset.ready = "1";
  } catch (e) { fail("load", `cannot reach the studio server: ${e.message}`); }
});
