# ruff: noqa: E501  (the page is markup and script, whose lines are not wrapped like Python)
"""The HTML, style and script of the episode viewer page; ``viewer.write_viewer`` fills in
``__TITLE__`` and ``__DATA__`` (the JSON of ``viewer.episode_view_data``). No network: everything
is inline. ``#tick=N`` in the address opens the page at tick N (the browser test uses it)."""

PAGE = r"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>doremi-bt: __TITLE__</title>
<style>
body{font:13px Helvetica,Arial,sans-serif;margin:12px;color:#222}
h1{font-size:16px;margin:0 0 6px}
#controls{display:flex;gap:10px;align-items:center;margin-bottom:8px}
#slider{flex:1}
#tick-label{font-weight:bold;min-width:190px}
#main{display:grid;grid-template-columns:minmax(420px,1fr) 340px;gap:12px}
.node{white-space:pre;padding:1px 4px;margin:1px 0;border-radius:3px;border:1px solid transparent}
.st-R{background:#9ecae1}.st-S{background:#a1d99b}.st-F{background:#fc9272}
.st-H{background:#fdd0a2;border:1px dashed #333}.st--{background:#eeeeee;color:#777}
#frame{width:320px;height:320px;object-fit:contain;background:#ddd;display:block}
#noframe{color:#777}
pre{background:#f6f6f6;padding:6px;white-space:pre-wrap;margin:4px 0}
.lane{display:flex;align-items:center}.lane .name{width:300px;font-size:11px;overflow:hidden;text-overflow:ellipsis;white-space:nowrap}
.lane svg{flex:1;height:16px;background:#fafafa}
.legend span{display:inline-block;padding:1px 6px;margin-right:4px;border-radius:3px}
#events li.past{color:#999}
</style></head><body>
<h1>Episode: __TITLE__</h1>
<div class="legend"><span class="st-R">running</span><span class="st-S">success</span><span class="st-F">failure</span><span class="st-H">halted (ran, then stopped)</span><span class="st--">never ran</span>
 markers: <b style="color:#d62728">| violation</b> <b style="color:#ff7f0e">| disturbance</b> <b style="color:#9467bd">| abort/failure</b> <b style="color:#1f77b4">| replan</b></div>
<div id="controls"><button id="prev">&lt;</button><input id="slider" type="range" min="0" value="0"><button id="next">&gt;</button><span id="tick-label"></span></div>
<div id="lanes"></div>
<div id="main"><div><h2>Tree</h2><div id="tree"></div></div>
<div><h2>Detector camera</h2><img id="frame" alt="detector camera frame"><div id="noframe">no frame recorded (run with --frames)</div>
<h2>Plan in force</h2><pre id="plan"></pre><h2>Events so far</h2><ol id="events"></ol></div></div>
<script type="application/json" id="data">__DATA__</script>
<script>
"use strict";
const D = JSON.parse(document.getElementById("data").textContent);
const NAMES = {R: "RUNNING", S: "SUCCESS", F: "FAILURE", H: "INVALID: halted", "-": "INVALID"};
const COLOURS = {violation: "#d62728", disturbance: "#ff7f0e", abort: "#9467bd", failure: "#9467bd", replan: "#1f77b4", episode_end: "#000"};
const slider = document.getElementById("slider");
slider.max = D.ticks.length - 1;
const SVG = "http://www.w3.org/2000/svg";
function x(t) { return (100 * t / D.end_s).toFixed(3); }
function svgEl(tag, attrs, title) {
  const el = document.createElementNS(SVG, tag);
  for (const k in attrs) el.setAttribute(k, attrs[k]);
  if (title) { const t = document.createElementNS(SVG, "title"); t.textContent = title; el.appendChild(t); }
  return el;
}
function lane(name, draw) {
  const row = document.createElement("div"); row.className = "lane";
  const label = document.createElement("div"); label.className = "name"; label.textContent = name; label.title = name;
  const svg = svgEl("svg", {viewBox: "0 0 100 10", preserveAspectRatio: "none"});
  draw(svg); svg.appendChild(svgEl("line", {class: "cursor", x1: 0, x2: 0, y1: 0, y2: 10, stroke: "#000", "stroke-width": 0.3}));
  row.append(label, svg); document.getElementById("lanes").appendChild(row);
}
lane("events (hover for what)", svg => D.markers.forEach(m => svg.appendChild(svgEl("rect",
  {x: x(m.t_s), y: 0, width: 0.4, height: 10, fill: COLOURS[m.kind] || "#555"}, m.t_s.toFixed(2) + " s  " + m.text))));
for (const [constraint, answers] of Object.entries(D.lanes)) lane(constraint, svg => answers.forEach(a => svg.appendChild(svgEl("rect",
  {x: x(a.t_s), y: 1, width: Math.max(0.15, x(a.until_s) - x(a.t_s)), height: 8, fill: a.ok ? "#31a354" : "#de2d26"},
  a.t_s.toFixed(2) + " s: " + a.answer + " (" + a.step + ")"))));
function latest(items, t) { let found = null; for (const it of items) { if (it.t_s <= t + 1e-9) found = it; else break; } return found; }
function show(index) {
  const tick = D.ticks[index], tree = D.trees[tick.tree];
  slider.value = index;
  document.getElementById("tick-label").textContent = "tick " + tick.tick + " at " + tick.t_s.toFixed(2) + " s" + (tick.note ? " (" + tick.note + ")" : "");
  const rows = tree.nodes.map((n, i) => {
    const row = document.createElement("div"), letter = tick.status[i];
    row.className = "node st-" + letter; row.dataset.name = n.name; row.dataset.status = NAMES[letter];
    row.textContent = "    ".repeat(n.depth) + n.name + "  [" + NAMES[letter] + "]";
    return row;
  });
  document.getElementById("tree").replaceChildren(...rows);
  const frame = latest(D.frames, tick.t_s), img = document.getElementById("frame");
  img.style.display = frame ? "block" : "none"; document.getElementById("noframe").style.display = frame ? "none" : "block";
  if (frame) { img.src = frame.src; img.title = "frame at " + frame.t_s.toFixed(2) + " s"; }
  const plans = D.plans.filter(p => p.tick <= index);  // p.tick: the slider moments before it
  document.getElementById("plan").textContent = plans.length ? plans[plans.length - 1].text : "";
  const items = D.markers.filter(m => m.t_s <= tick.t_s + 1e-9).slice(-10).map(m => {
    const li = document.createElement("li"); li.textContent = m.t_s.toFixed(2) + " s  " + m.text;
    li.className = m.t_s < tick.t_s - 1.0 ? "past" : "recent"; li.dataset.kind = m.kind; return li;
  });
  document.getElementById("events").replaceChildren(...items);
  document.querySelectorAll(".cursor").forEach(c => { c.setAttribute("x1", x(tick.t_s)); c.setAttribute("x2", x(tick.t_s)); });
}
function fromHash() {
  const wanted = Number((/tick=(\d+)/.exec(location.hash) || [])[1]);
  if (Number.isNaN(wanted)) return 0;
  // The first moment of tick N: where a replan came, the tree as the replan found it.
  const first = D.ticks.findIndex(t => t.tick >= wanted);
  return first < 0 ? D.ticks.length - 1 : first;
}
slider.addEventListener("input", () => show(Number(slider.value)));
document.getElementById("prev").onclick = () => show(Math.max(0, Number(slider.value) - 1));
document.getElementById("next").onclick = () => show(Math.min(D.ticks.length - 1, Number(slider.value) + 1));
window.addEventListener("hashchange", () => show(fromHash()));
show(fromHash());
</script></body></html>
"""
