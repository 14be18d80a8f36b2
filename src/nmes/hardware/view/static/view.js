// nmes trial view: reads /events (server-sent batches, see logreader.py) and draws
// three time plots on canvases. No library, nothing fetched from elsewhere.
"use strict";
const V = window.nmesView = {
  samples: [], cmds: [], events: [], state: "-", fault: null, end: null, clock: 0,
  mode: "", batches: 0, drawn: 0, stopSent: false,
};
const WINDOW_S = 20;  // live: the last 20 s; a finished trial is shown whole
const $ = (id) => document.getElementById(id);

function niceTicks(lo, hi, n) {
  const span = hi - lo || 1, raw = span / n, mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 2.5, 5, 10].map((m) => m * mag).find((s) => s >= raw);
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9; v += step) out.push(+v.toFixed(10));
  return out;
}

function plot(id, series, x0, x1) {
  const c = $(id), dpr = window.devicePixelRatio || 1;
  const w = c.clientWidth, h = c.clientHeight;
  if (c.width !== w * dpr) { c.width = w * dpr; c.height = h * dpr; }
  const g = c.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, w, h);
  let lo = Infinity, hi = -Infinity;
  for (const s of series) for (const p of s.pts) {
    if (p[0] >= x0 && p[1] !== null) { lo = Math.min(lo, p[1]); hi = Math.max(hi, p[1]); }
  }
  if (!isFinite(lo)) { lo = 0; hi = 1; }
  const pad = (hi - lo) * 0.08 || 1; lo -= pad; hi += pad;
  const L = 52, R = 8, T = 6, B = 22, pw = w - L - R, ph = h - T - B;
  const X = (t) => L + (t - x0) / (x1 - x0) * pw, Y = (v) => T + (hi - v) / (hi - lo) * ph;
  g.font = "11px system-ui, sans-serif"; g.fillStyle = "#666"; g.strokeStyle = "#eee";
  g.lineWidth = 1;
  for (const v of niceTicks(lo, hi, 5)) {
    g.beginPath(); g.moveTo(L, Y(v)); g.lineTo(L + pw, Y(v)); g.stroke();
    g.textAlign = "right"; g.fillText(String(v), L - 4, Y(v) + 4);
  }
  for (const t of niceTicks(x0, x1, 8)) {
    g.beginPath(); g.moveTo(X(t), T); g.lineTo(X(t), T + ph); g.stroke();
    g.textAlign = X(t) > L + pw - 16 ? "right" : "center";  // the last label stays inside
    g.fillText(t + " s", Math.min(X(t), w - 2), h - 6);
  }
  g.strokeStyle = "#bbb"; g.strokeRect(L, T, pw, ph);
  g.save(); g.beginPath(); g.rect(L, T, pw, ph); g.clip();
  for (const s of series) {
    g.strokeStyle = s.color; g.lineWidth = 1.6; g.setLineDash(s.dash || []);
    g.beginPath(); let pen = false;
    for (const p of s.pts) {
      if (p[0] < x0 - 1 || p[1] === null) { pen = false; continue; }
      if (pen) g.lineTo(X(p[0]), Y(p[1])); else { g.moveTo(X(p[0]), Y(p[1])); pen = true; }
    }
    g.stroke();
  }
  g.restore(); g.setLineDash([]);
  return lo;
}

function draw() {
  const x1 = Math.max(V.clock, V.end ? 1 : WINDOW_S);
  const x0 = V.end ? 0 : Math.max(0, x1 - WINDOW_S);
  const qd = V.cmds.map((c) => [c[0], c[1]]);
  plot("angle", [{ pts: qd, color: "#555", dash: [6, 4] },
                 { pts: V.samples, color: "#1f77b4" }], x0, x1);
  plot("volts", [{ pts: V.cmds.map((c) => [c[0], c[2]]), color: "#2ca02c" }], x0, x1);
  plot("ma", [{ pts: V.cmds.map((c) => [c[0], c[3]]), color: "#d62728" }], x0, x1);
  V.drawn = V.samples.length;
}

let pending = false;
function schedule() {
  if (!pending) { pending = true; requestAnimationFrame(() => { pending = false; draw(); }); }
}

function show() {
  $("mode").textContent = V.mode || "connecting";
  const st = $("state");
  st.textContent = V.end ? V.end : V.state;
  st.className = V.end ? (V.end === "completed" ? "stopped" : "fault") : V.state;
  $("clock").textContent = V.clock.toFixed(1) + " s";
  $("fault").textContent = V.fault
    ? `${V.fault.kind}${V.fault.t !== null ? " at " + V.fault.t.toFixed(3) + " s" : ""}: ${V.fault.message}`
    : "none";
  $("fault").style.color = V.fault ? "#a40000" : "#555";
  const stop = $("stop");
  if (V.stopSent) stop.textContent = V.end ? "STOPPED" : "STOPPING";
  stop.disabled = V.mode !== "live" || !!V.end || V.stopSent || V.state === "fault";
  if (V.mode === "replay") stop.title = "replay of a finished trial: nothing to stop";
}

function onBatch(b) {
  V.batches += 1;
  V.mode = b.mode;
  for (const s of b.samples) V.samples.push(s);
  for (const c of b.cmds) V.cmds.push(c);
  for (const e of b.events) V.events.push(e);
  V.state = b.state; V.fault = b.fault; V.clock = Math.max(V.clock, b.clock_s);
  if (b.end) V.end = b.end;
  if (b.meta && b.meta.scenario) {
    $("title").textContent = `nmes trial: ${b.meta.scenario}` +
      (b.meta.device ? ` on ${b.meta.device}` : "") +
      (b.meta.duration_s ? `, ${b.meta.duration_s} s` : "");
  }
  show(); schedule();
}

const es = new EventSource("events");
es.onmessage = (m) => onBatch(JSON.parse(m.data));
es.onerror = () => {
  if (V.end) { es.close(); return; }  // the stream ends with the trial
  $("mode").textContent = V.mode ? V.mode + " (link lost)" : "no server";
};

// On press (pointerdown), not on release: a stop must not wait for the finger to lift.
// "click" still comes for the keyboard (Enter, Space); one request either way.
async function requestStop() {
  if (V.stopSent) return;
  V.stopClickedAt = Date.now();  // epoch ms: the test converts it to the trial's clock
  V.stopSent = true; show();
  try {
    const r = await fetch("stop", { method: "POST" });
    const j = await r.json();
    $("foot").textContent = r.ok ? "Stop requested: the supervisor ends stimulation."
                                 : `Stop refused: ${j.error}`;
  } catch (e) {
    $("foot").textContent = "Stop could not reach the server (" + e +
      "): use the stimulator's emergency switch.";
  }
}
$("stop").addEventListener("pointerdown", requestStop);
$("stop").addEventListener("click", requestStop);
window.addEventListener("resize", schedule);
