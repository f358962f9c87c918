// pacer studio, map mode: a whole world, and the simulated robot driven through it with the
// page's current context (S, api, postJson, fail, ok and request come from app.js).
"use strict";

const M = { map: null, meta: null, start: null, goal: null, next: "start", result: null, running: false };
window.studioMap = () => ({ running: M.running, result: M.result, map: M.map });

function worldScale(c) { return Math.min(c.width / M.meta.width, c.height / M.meta.height); }

function drawWorld() {
  const c = $("world"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  if (!M.meta) return;
  const k = worldScale(c), css = cssScale(c);
  g.imageSmoothingEnabled = true;
  g.drawImage(M.meta.img, 0, 0, M.meta.width * k, M.meta.height * k);
  const line = (path, colour, dash) => {
    g.strokeStyle = colour; g.lineWidth = 3 * css; g.setLineDash(dash.map((d) => d * css));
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
    g.fillStyle = colour; g.strokeStyle = "#000"; g.lineWidth = css;
    g.beginPath(); g.arc((cell[1] + 0.5) * k, (cell[0] + 0.5) * k, 7 * css, 0, 2 * Math.PI); g.fill(); g.stroke();
  }
}

function worldHint() {
  $("world-click").textContent = !M.meta ? "load a world first" : `click the world to set the ${M.next}`;
}

async function setWorld(res) {
  // The world becomes current only once its picture is in: until then `M.map` (which the
  // browser test waits on) still names the previous one, and the info line says "loading".
  const img = await loadImageElement(`/api/sessions/${S.session}/${res.image.url}`);
  M.map = res.map; M.start = null; M.goal = null; M.next = "start"; M.result = null;
  M.meta = res.image;
  M.meta.img = img;
  // The canvas takes its room only once there is a world to show.
  $("world").hidden = false; $("world-legend").hidden = false;
  $("world-info").textContent = `${res.name}: ${res.width} x ${res.height} px at ${res.resolution} m/px; terrains: ${res.terrains.join(", ")}`;
  $("world-run").disabled = true;
  $("world-progress").value = 0;
  worldHint();
  drawWorld();
}

$("world").addEventListener("click", (ev) => {
  if (!M.meta) return;
  const c = $("world"), r = c.getBoundingClientRect();
  const k = worldScale(c) * r.width / c.width;
  const cell = [Math.min(M.meta.height - 1, Math.floor((ev.clientY - r.top) / k)), Math.min(M.meta.width - 1, Math.floor((ev.clientX - r.left) / k))];
  if (M.next === "start") { M.start = cell; M.next = "goal"; } else { M.goal = cell; M.next = "start"; }
  worldHint();
  $("world-run").disabled = M.running || !(M.start && M.goal);
  M.result = null;
  drawWorld();
});

// Marks are sized by the canvas's size on screen, which is 0 while the section is closed.
$("world-panel").addEventListener("toggle", drawWorld);

async function loadWorld(what) {
  $("world-info").textContent = "loading the world…";
  try { await setWorld(await what()); ok("world"); } catch (e) { fail("world", `map mode: ${e.message}`); }
}
$("world-generate").addEventListener("click", () => loadWorld(() => postJson("maps/world", {
  seed: Number($("world-seed").value), style: $("world-style").value, size: Number($("world-size").value),
})));
$("world-folder-load").addEventListener("click", () => loadWorld(() => postJson("maps/folder", { name: $("world-folder").value })));
$("world-upload").addEventListener("change", async (ev) => {
  const f = ev.target.files[0];
  if (!f) return;
  await loadWorld(() => postFile("maps/upload", f));
  ev.target.value = "";
});

const pct = (x) => `${(100 * x).toFixed(1)} %`;
$("world-run").addEventListener("click", async () => {
  const ctx = request().context;
  M.running = true; M.result = null; drawWorld();
  $("world-run").disabled = true;
  $("world-progress").value = 0;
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
    // A run that reaches the goal early is finished all the same: the bar says so.
    $("world-progress").value = $("world-progress").max;
    const r = M.result, e = r.executed, gt = r.ground_truth;
    $("world-info").textContent =
      `${e.reached ? "reached the goal" : "stopped short"} in ${e.steps} steps. ` +
      `Executed (cyan): low ${pct(e.shares[0])}, medium ${pct(e.shares[1])}, high ${pct(e.shares[2])}, regret ${e.regret.toFixed(3)}. ` +
      `Ground Truth (white, ${r.preference}): low ${pct(gt.shares[0])}, medium ${pct(gt.shares[1])}, high ${pct(gt.shares[2])}. ` +
      `Tiers: low = ${r.tiers.low.join(", ")}; medium = ${r.tiers.medium.join(", ")}; high = ${r.tiers.high.join(", ")}.`;
    ok("world");
  } catch (e) {
    $("world-info").textContent = "the run did not complete";
    fail("world", `map mode: ${e.message}`);
  } finally {
    M.running = false;
    $("world-run").disabled = !(M.start && M.goal);
    drawWorld();
  }
});

window.studioMapInit = async () => {
  const folders = (await api("/api/worlds")).worlds;
  if (folders.length) {
    $("world-folder-box").hidden = false;
    for (const n of folders) { const o = document.createElement("option"); o.textContent = n; $("world-folder").append(o); }
  }
  $("world-generate").disabled = !S.info.worlds;
};
