// pacer studio page: holds the context (patches + pairs) and asks the server for the costmap
// and path after every change. Plain JS + canvas, no build step: the server embeds this file.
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
  start: null,
  goal: null,
  nextClick: "start",
  result: null,        // last costmap response
  inFlight: false,
  dirty: false,
  changedAt: 0,
  patchCounter: 0,
};
// Latencies (ms, change -> drawn) for people and for the browser test to read.
window.studioStats = { updates: [], lastError: null, drawn: 0 };
window.studioIdle = () => !S.inFlight && !S.dirty;

const $ = (id) => document.getElementById(id);

function showError(msg) {
  window.studioStats.lastError = msg;
  const e = $("error");
  if (msg) { e.textContent = msg; e.hidden = false; } else { e.hidden = true; e.textContent = ""; }
  // Mark the pairs a cycle message names ("pair 0 (...)").
  const bad = new Set();
  for (const m of (msg || "").matchAll(/pair (\d+)/g)) bad.add(Number(m[1]));
  [...$("pairs").children].forEach((li, k) => li.classList.toggle("bad", bad.has(k)));
}

async function api(path, opts = {}) {
  const r = await fetch(path.startsWith("/") ? path : `/api/sessions/${S.session}/${path}`, opts);
  const type = r.headers.get("content-type") || "";
  if (!r.ok) {
    let msg = `${r.status} ${r.statusText}`;
    if (type.includes("json")) msg = (await r.json()).error || msg;
    throw new Error(msg);
  }
  return type.includes("json") ? r.json() : r.blob();
}

const postJson = (path, body) => api(path, {
  method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(body),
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
  if (asBev) { S.bev = meta.id; S.start = null; S.goal = null; S.nextClick = "start"; }
  S.source = meta.id;
  drawSource();
  changed();
}

// ---- source canvas: show an image, cut patches by dragging -------------------------------
function sourceScale(meta) { return Math.min(768 / meta.width, 384 / meta.height); }

function drawSource(box) {
  const c = $("source"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  const meta = S.images[S.source];
  if (!meta) return;
  const k = sourceScale(meta);
  g.imageSmoothingEnabled = false;
  g.drawImage(meta.img, 0, 0, meta.width * k, meta.height * k);
  $("source-name").textContent = `Showing: ${meta.name} (${meta.width} x ${meta.height}).`;
  g.lineWidth = 2;
  for (const p of S.patches.filter((p) => p.image === S.source)) {
    g.strokeStyle = "#0af";
    g.strokeRect(p.crop[0] * k, p.crop[1] * k, p.crop[2] * k, p.crop[3] * k);
    g.fillStyle = "#0af";
    g.fillText(p.id, p.crop[0] * k + 3, p.crop[1] * k + 12);
  }
  if (box) { g.strokeStyle = "#f90"; g.strokeRect(box[0] * k, box[1] * k, box[2] * k, box[3] * k); }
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
    name.addEventListener("change", () => { p.terrain = name.value; changed(); });
    const del = document.createElement("button");
    del.textContent = "✕";
    del.title = "delete the patch and its pairs";
    del.addEventListener("click", () => {
      S.patches = S.patches.filter((q) => q.id !== p.id);
      S.pairs = S.pairs.filter(([a, b]) => a !== p.id && b !== p.id);
      if (S.pending === p.id) S.pending = null;
      renderPatches(); renderPairs(); drawSource(); changed();
    });
    const label = document.createElement("span");
    label.textContent = p.id;
    d.append(c, label, name, del);
    box.append(d);
  }
}

function pickForPair(id) {
  if (S.pending === null) { S.pending = id; renderPatches(); return; }
  if (S.pairs.length >= S.info.max_pairs) {
    showError(`contexts hold at most ${S.info.max_pairs} pairs`);
  } else {
    S.pairs.push([S.pending, id]);
  }
  S.pending = null;
  renderPatches(); renderPairs(); changed();
}

function renderPairs() {
  const ol = $("pairs");
  ol.replaceChildren();
  S.pairs.forEach(([a, b], k) => {
    const li = document.createElement("li");
    const pa = S.patches.find((p) => p.id === a), pb = S.patches.find((p) => p.id === b);
    const gt = document.createElement("span");
    gt.className = "gt"; gt.textContent = ">";
    const btn = (label, title, f) => {
      const x = document.createElement("button");
      x.textContent = label; x.title = title; x.dataset.action = title;
      x.addEventListener("click", () => { f(); renderPairs(); changed(); });
      return x;
    };
    li.append(
      patchCanvas(pa), document.createTextNode(a), gt, patchCanvas(pb), document.createTextNode(b),
      btn("⇄", "swap", () => { S.pairs[k] = [b, a]; }),
      btn("↑", "up", () => { if (k > 0) [S.pairs[k - 1], S.pairs[k]] = [S.pairs[k], S.pairs[k - 1]]; }),
      btn("↓", "down", () => { if (k + 1 < S.pairs.length) [S.pairs[k + 1], S.pairs[k]] = [S.pairs[k], S.pairs[k + 1]]; }),
      btn("✕", "delete", () => { S.pairs.splice(k, 1); }),
    );
    ol.append(li);
  });
}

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
  if (S.bev === null || S.pairs.length === 0) {
    S.result = null;
    drawMap();
    $("status").textContent = S.bev === null ? "load a BEV" : "form a pair";
    return;
  }
  if (S.inFlight) { S.dirty = true; return; }
  update();
}

async function update() {
  S.inFlight = true;
  S.dirty = false;
  const t0 = S.changedAt;
  try {
    const res = await postJson("costmap", request());
    S.result = res;
    showError(null);
    drawMap();
    const ms = performance.now() - t0;
    window.studioStats.updates.push({ ms, server: res.timing_ms, cached: res.cached });
    window.studioStats.drawn += 1;
    $("status").textContent = `updated in ${ms.toFixed(0)} ms (server ${res.timing_ms.server.toFixed(0)} ms)`;
    if (res.warnings.length) $("status").textContent += " — " + res.warnings.join("; ");
  } catch (e) {
    showError(e.message);
    $("status").textContent = "not updated";
  } finally {
    S.inFlight = false;
    if (S.dirty) update();
  }
}

function heatImage(res) {
  const lut = S.info.colormap;
  const img = new ImageData(res.width, res.height);
  res.costs.forEach((c, i) => {
    const rgb = c === null ? [128, 128, 128] : lut[Math.max(0, Math.min(255, Math.round(c * 255)))];
    img.data.set([rgb[0], rgb[1], rgb[2], 255], 4 * i);
  });
  const off = document.createElement("canvas");
  off.width = res.width; off.height = res.height;
  off.getContext("2d").putImageData(img, 0, 0);
  return off;
}

function drawMap() {
  const meta = S.images[S.bev];
  for (const id of ["overlay", "heat"]) {
    const c = $(id), g = c.getContext("2d");
    g.clearRect(0, 0, c.width, c.height);
    if (!meta) continue;
    const k = sourceScale(meta);
    g.imageSmoothingEnabled = false;
    const res = S.result;
    if (id === "overlay") {
      g.drawImage(meta.img, 0, 0, meta.width * k, meta.height * k);
      if (res) {
        g.globalAlpha = Number($("opacity").value) / 100;
        g.drawImage(heatImage(res), 0, 0, res.width * k, res.height * k);
        g.globalAlpha = 1;
      }
    } else if (res) {
      g.drawImage(heatImage(res), 0, 0, res.width * k, res.height * k);
    }
    if (res && res.path) {
      g.strokeStyle = "#00e5ff"; g.lineWidth = 3;
      g.beginPath();
      res.path.forEach(([r, col], i) => (i ? g.lineTo : g.moveTo).call(g, (col + 0.5) * k, (r + 0.5) * k));
      g.stroke();
    }
    for (const [cell, colour] of [[S.start, "#2f2"], [S.goal, "#f22"]]) {
      if (!cell) continue;
      g.fillStyle = colour;
      g.beginPath(); g.arc((cell[1] + 0.5) * k, (cell[0] + 0.5) * k, 6, 0, 2 * Math.PI); g.fill();
    }
  }
  const res = S.result;
  $("path-info").textContent = !res ? "" : res.path
    ? `path: ${res.path.length} cells, length ${res.path_length_cells.toFixed(1)} cells, cost ${res.path_cost.toFixed(1)}`
    : res.plan_error ? `no path: ${res.plan_error}` : "click the map to set a start and a goal";
}

$("overlay").addEventListener("click", (ev) => {
  const meta = S.images[S.bev];
  if (!meta) return;
  const [x, y] = eventPixel($("overlay"), ev, meta);
  const cell = [Math.min(meta.height - 1, Math.floor(y)), Math.min(meta.width - 1, Math.floor(x))];
  if (S.nextClick === "start") { S.start = cell; S.nextClick = "goal"; } else { S.goal = cell; S.nextClick = "start"; }
  $("click-next").textContent = `click to set the ${S.nextClick}`;
  drawMap();
  changed();
});
$("clear-path").addEventListener("click", () => {
  S.start = null; S.goal = null; S.nextClick = "start";
  $("click-next").textContent = "click to set the start";
  changed();
});
$("opacity").addEventListener("input", drawMap);
$("lambda").addEventListener("input", () => { $("lambda-value").textContent = $("lambda").value; changed(); });

// ---- loading images ------------------------------------------------------------------------
$("upload").addEventListener("change", async (ev) => {
  const f = ev.target.files[0];
  if (!f) return;
  try {
    await addImage(await api("images", { method: "POST", body: f }), true);
    showError(null);
  } catch (e) { showError(`${f.name}: ${e.message}`); }
  ev.target.value = "";
});
$("load-world").addEventListener("click", async () => {
  $("status").textContent = "generating the world…";
  try {
    await addImage(await postJson("images/world", { seed: Number($("seed").value) }), true);
    showError(null);
  } catch (e) { showError(e.message); }
});
$("load-example").addEventListener("click", async () => {
  try {
    await addImage(await postJson("images/example", { name: $("example").value }), true);
    showError(null);
  } catch (e) { showError(e.message); }
});
$("show-gallery").addEventListener("click", async () => {
  const g = $("gallery");
  g.hidden = !g.hidden;
  if (g.children.length) return;
  const list = (await api("/api/terrains")).terrains;
  for (const t of list) {
    const img = document.createElement("img");
    img.src = t.url; img.title = `${t.class}/${t.file}`; img.loading = "lazy";
    img.addEventListener("click", async () => {
      try { await addImage(await postJson("images/terrain", { index: t.index }), false); } catch (e) { showError(e.message); }
    });
    g.append(img);
  }
});

// ---- export and import ---------------------------------------------------------------------
document.querySelectorAll("[data-export]").forEach((b) => b.addEventListener("click", async () => {
  const kind = b.dataset.export;
  try {
    const blob = await postJson(`export/${kind}`, request());
    const a = document.createElement("a");
    a.href = URL.createObjectURL(blob); a.download = kind; a.click();
    setTimeout(() => URL.revokeObjectURL(a.href), 10000);
  } catch (e) { showError(`${kind}: ${e.message}`); }
}));
$("import").addEventListener("change", async (ev) => {
  const f = ev.target.files[0];
  if (!f) return;
  try {
    const res = await api("import", { method: "POST", body: f });
    for (const m of res.images) { m.img = await loadImageElement(`/api/sessions/${S.session}/${m.url}`); S.images[m.id] = m; }
    S.patches = S.patches.concat(res.context.patches.map((p) => ({ ...p, terrain: p.terrain || "" })));
    S.pairs = res.context.pairs;
    renderPatches(); renderPairs(); drawSource(); changed();
    showError(null);
  } catch (e) { showError(`${f.name}: ${e.message}`); }
  ev.target.value = "";
});

// ---- map mode: a world, the robot driven through it with the current context ---------------
const M = { map: null, meta: null, start: null, goal: null, next: "start", result: null, running: false };
window.studioMap = () => ({ running: M.running, result: M.result, map: M.map });

function drawWorld() {
  const c = $("world"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  if (!M.meta) return;
  const k = Math.min(c.width / M.meta.width, c.height / M.meta.height);
  g.imageSmoothingEnabled = true;
  g.drawImage(M.meta.img, 0, 0, M.meta.width * k, M.meta.height * k);
  const line = (path, colour, dash) => {
    g.strokeStyle = colour; g.lineWidth = 3; g.setLineDash(dash);
    g.beginPath();
    path.forEach(([r, col], i) => (i ? g.lineTo : g.moveTo).call(g, (col + 0.5) * k, (r + 0.5) * k));
    g.stroke(); g.setLineDash([]);
  };
  if (M.result) {
    line(M.result.ground_truth.path, "#ffffff", [6, 4]);
    line(M.result.executed.path, "#00e5ff", []);
  }
  for (const [cell, colour] of [[M.start, "#2f2"], [M.goal, "#f22"]]) {
    if (!cell) continue;
    g.fillStyle = colour;
    g.beginPath(); g.arc((cell[1] + 0.5) * k, (cell[0] + 0.5) * k, 7, 0, 2 * Math.PI); g.fill();
  }
}

async function setWorld(res) {
  M.map = res.map; M.start = null; M.goal = null; M.next = "start"; M.result = null;
  M.meta = res.image;
  M.meta.img = await loadImageElement(`/api/sessions/${S.session}/${res.image.url}`);
  $("world-info").textContent = `${res.name}: ${res.width} x ${res.height} px at ${res.resolution} m/px; terrains: ${res.terrains.join(", ")}`;
  $("world-click").textContent = "click to set the start";
  $("world-run").disabled = true;
  drawWorld();
}

$("world").addEventListener("click", (ev) => {
  if (!M.meta) return;
  const c = $("world"), r = c.getBoundingClientRect();
  const k = Math.min(c.width / M.meta.width, c.height / M.meta.height) * r.width / c.width;
  const cell = [Math.min(M.meta.height - 1, Math.floor((ev.clientY - r.top) / k)), Math.min(M.meta.width - 1, Math.floor((ev.clientX - r.left) / k))];
  if (M.next === "start") { M.start = cell; M.next = "goal"; } else { M.goal = cell; M.next = "start"; }
  $("world-click").textContent = `click to set the ${M.next}`;
  $("world-run").disabled = !(M.start && M.goal);
  M.result = null;
  drawWorld();
});
$("world-generate").addEventListener("click", async () => {
  $("world-info").textContent = "generating the world…";
  try {
    await setWorld(await postJson("maps/world", { seed: Number($("world-seed").value), style: $("world-style").value, size: Number($("world-size").value) }));
    showError(null);
  } catch (e) { showError(e.message); }
});
$("world-folder-load").addEventListener("click", async () => {
  try { await setWorld(await postJson("maps/folder", { name: $("world-folder").value })); showError(null); } catch (e) { showError(e.message); }
});
$("world-upload").addEventListener("change", async (ev) => {
  const f = ev.target.files[0];
  if (!f) return;
  try { await setWorld(await api("maps/upload", { method: "POST", body: f })); showError(null); } catch (e) { showError(`${f.name}: ${e.message}`); }
  ev.target.value = "";
});
const pct = (x) => `${(100 * x).toFixed(1)} %`;
$("world-run").addEventListener("click", async () => {
  const ctx = request().context;
  M.running = true; M.result = null; drawWorld();
  $("world-run").disabled = true;
  try {
    const { job } = await postJson(`maps/${M.map}/run`, {
      context: ctx, start: M.start, goal: M.goal, lambda: Number($("lambda").value), preference: $("world-pref").value,
    });
    for (;;) {
      const st = await api(`jobs/${job}`);
      $("world-progress").max = st.max_steps; $("world-progress").value = st.steps;
      $("world-info").textContent = `driving: step ${st.steps} of at most ${st.max_steps}`;
      if (st.state === "failed") throw new Error(st.error);
      if (st.state === "done") { M.result = st.result; break; }
      await new Promise((r) => setTimeout(r, 200));
    }
    const r = M.result, e = r.executed, gt = r.ground_truth;
    $("world-info").textContent =
      `${e.reached ? "reached the goal" : "stopped short"} in ${e.steps} steps. ` +
      `Executed (cyan): low ${pct(e.shares[0])}, medium ${pct(e.shares[1])}, high ${pct(e.shares[2])}, regret ${e.regret.toFixed(3)}. ` +
      `Ground Truth (white, ${r.preference}): low ${pct(gt.shares[0])}, medium ${pct(gt.shares[1])}, high ${pct(gt.shares[2])}. ` +
      `Tiers: low = ${r.tiers.low.join(", ")}; medium = ${r.tiers.medium.join(", ")}; high = ${r.tiers.high.join(", ")}.`;
    showError(null);
  } catch (e) {
    showError(`map mode: ${e.message}`);
  } finally {
    M.running = false;
    $("world-run").disabled = !(M.start && M.goal);
    drawWorld();
  }
});

(async function main() {
  try {
    S.info = await api("/api/info");
    S.session = (await postJson("/api/sessions", {})).session;
    $("model").textContent = `model: ${S.info.model}`;
    $("patch-size").textContent = S.info.patch_size;
    $("load-world").disabled = !S.info.worlds;
    $("show-gallery").disabled = !S.info.worlds;
    $("status").textContent = "load a BEV";
    for (const n of (await api("/api/examples")).examples) {
      const o = document.createElement("option"); o.textContent = n; $("example").append(o);
    }
    const folders = (await api("/api/worlds")).worlds;
    if (folders.length) {
      $("world-folder-box").hidden = false;
      for (const n of folders) { const o = document.createElement("option"); o.textContent = n; $("world-folder").append(o); }
    }
    $("world-generate").disabled = !S.info.worlds;
    document.body.dataset.ready = "1";
  } catch (e) { showError(`cannot reach the studio server: ${e.message}`); }
})();
