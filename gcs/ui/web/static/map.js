// The map page of formation-gcs (docs/web-map.md): draws the scene from /api/scene and
// the frames from /api/frames and /ws (live) or a time slider over every frame (replay).
// Positions are [north, east] metres; on the SVG, x is east and y is north, up.
"use strict";

const SVGNS = "http://www.w3.org/2000/svg";
const TRAIL_POINTS = 3000;      // per vehicle, the oldest dropped beyond this
const VEL_ARROW_S = 2.0;        // a velocity arrow is where the vehicle will be in this long
const state = { scene: null, frames: [], last: null, plansSeen: -1, trails: [], mode: "live", index: -1 };
window.mapState = state;        // for tests and the browser's console

const svg = document.getElementById("map");
const layer = (name) => document.getElementById("layer-" + name);

function el(tag, attrs, parent) {
  const e = document.createElementNS(SVGNS, tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}

// [north, east] -> [x, y] on the SVG
function xy(p) { return [p[1], state.scene.area_m[0] - p[0]]; }
function pts(line) { return line.map((p) => xy(p).map((v) => v.toFixed(2)).join(",")).join(" "); }

async function getJSON(url) {
  const r = await fetch(url, { cache: "no-store" });
  if (!r.ok) throw new Error(url + ": HTTP " + r.status);
  return r.json();
}

function clear(name) { const g = layer(name); while (g.firstChild) g.removeChild(g.firstChild); return g; }

function drawScene() {
  const s = state.scene, [N, E] = s.area_m, pad = 0.03 * Math.max(N, E);
  const unit = Math.max(N, E) / 200;         // marker size, m
  svg.setAttribute("viewBox", `${-pad} ${-pad} ${E + 2 * pad} ${N + 2 * pad}`);
  document.getElementById("title").textContent = s.name;
  const area = clear("area");
  el("rect", { x: 0, y: 0, width: E, height: N, fill: "#fcfcfc", stroke: "#999" }, area);
  for (let v = 100; v < Math.max(N, E); v += 100) {
    if (v < E) el("line", { class: "grid", x1: v, y1: 0, x2: v, y2: N }, area);
    if (v < N) el("line", { class: "grid", x1: 0, y1: N - v, x2: E, y2: N - v }, area);
  }
  for (const [p, label] of [[s.start_m, "start"], [s.goal_m, "goal"]]) {
    const [x, y] = xy(p);
    el("rect", { x: x - unit, y: y - unit, width: 2 * unit, height: 2 * unit, fill: "none", stroke: "#333" }, area);
    el("text", { x: x + 1.5 * unit, y: y, "font-size": 3 * unit }, area).textContent = label;
  }
  const obs = clear("obstacles");
  const circles = (o, cls) => {
    const g = el("g", { class: cls, "data-id": o.id }, obs), [x, y] = xy(o.center_m);
    if (o.polygon_m) {            // a polygon obstacle: its body and its safe margin's outline
      el("polygon", { class: "obstacle", points: pts(o.polygon_m) }, g);
      el("polygon", { class: "safe", points: pts(o.safe_outline_m) }, g);
      return g;
    }
    el("circle", { class: "obstacle", cx: x, cy: y, r: o.radius_m }, g);
    el("circle", { class: "safe", cx: x, cy: y, r: o.safe_radius_m }, g);
    return g;
  };
  (s.fence_m || []).forEach((f) => el("polygon", { class: "fence", points: pts(f) }, obs));
  s.obstacles.forEach((o) => circles(o, "static"));
  s.popups.forEach((o) => circles(o, "popup unknown"));
  const mov = clear("moving");
  s.moving.forEach((o) => {
    const g = el("g", { class: "moving", "data-id": o.id }, mov);
    el("circle", { class: "influence", r: o.influence_m }, g);
    el("circle", { class: "body", r: o.safe_radius_m }, g);
  });
  const paths = clear("paths");
  s.plans.forEach((plan, k) => plan.paths_m.forEach((line, i) => {
    el("polyline", { class: "path" + (k === s.plans.length - 1 ? " current" : ""), points: pts(line),
                     stroke: s.vehicles[i].colour, "data-plan": k, "data-vehicle": s.vehicles[i].id }, paths);
  }));
  const trails = clear("trails"), veh = clear("vehicles");
  s.vehicles.forEach((v, i) => {
    el("polyline", { class: "trail", stroke: v.colour, points: "", "data-id": v.id }, trails);
    const g = el("g", { class: "vehicle", id: "v-" + v.id, "data-id": v.id, visibility: "hidden" }, veh);
    el("line", { class: "vel" }, g);
    el("circle", { class: "marker", r: (v.leader ? 1.6 : 1.2) * unit, fill: v.colour }, g);
    el("text", { "font-size": 3.5 * unit }, g).textContent = v.id;
    if (!state.trails[i]) state.trails[i] = [];
  });
  redrawTrails();
  if (state.last) drawFrame(state.last);
}

// one point onto vehicle i's trail, and onto its polyline as an SVG point (not the whole
// points string again: a trail of thousands of points redrawn at 10 Hz is the page's main cost)
function pushTrail(f) {
  const lines = layer("trails").children;
  f.vehicles.forEach((v, i) => {
    if (!v.pos_m) return;
    const t = state.trails[i] || (state.trails[i] = []);
    t.push([v.pos_m[0], v.pos_m[1]]);
    if (t.length > TRAIL_POINTS) t.shift();
    const line = lines[i];
    if (!line || !state.scene) return;
    const q = svg.createSVGPoint();
    [q.x, q.y] = xy(v.pos_m);
    line.points.appendItem(q);
    if (line.points.numberOfItems > TRAIL_POINTS) line.points.removeItem(0);
  });
}

function redrawTrails() {
  const lines = layer("trails").children;
  state.trails.forEach((t, i) => { if (lines[i]) lines[i].setAttribute("points", pts(t)); });
}

function fmt(x, d) { return x === null || x === undefined ? "-" : x.toFixed(d); }

function drawFrame(f) {
  state.last = f;
  const s = state.scene;
  if (!s) return;
  const veh = layer("vehicles").children;
  f.vehicles.forEach((v, i) => {
    const g = veh[i];
    if (!g) return;
    if (v.pos_m) {
      const [x, y] = xy(v.pos_m), vel = v.vel_m_s || [0, 0];
      g.setAttribute("visibility", "visible");
      g.dataset.n = v.pos_m[0]; g.dataset.e = v.pos_m[1]; g.dataset.t = f.t_s;
      const c = g.querySelector("circle");
      c.setAttribute("cx", x); c.setAttribute("cy", y);
      const line = g.querySelector("line");
      line.setAttribute("x1", x); line.setAttribute("y1", y);
      line.setAttribute("x2", x + vel[1] * VEL_ARROW_S); line.setAttribute("y2", y - vel[0] * VEL_ARROW_S);
      const label = g.querySelector("text");
      label.setAttribute("x", x + 2 * c.r.baseVal.value); label.setAttribute("y", y);
      label.textContent = v.err_m === null ? s.vehicles[i].id : `${s.vehicles[i].id} ${v.err_m.toFixed(1)} m`;
    }
  });
  const mov = layer("moving").children;
  f.moving_m.forEach((p, k) => {
    if (!mov[k]) return;
    const [x, y] = xy(p);
    for (const c of mov[k].children) { c.setAttribute("cx", x); c.setAttribute("cy", y); }
  });
  for (const g of layer("obstacles").querySelectorAll(".popup")) {
    g.classList.toggle("unknown", !f.known.includes(g.dataset.id));
  }
  const phase = document.getElementById("phase");
  phase.textContent = f.phase + (f.done && f.phase !== "done" ? " (ended)" : "");
  phase.className = "pill " + f.phase;
  document.getElementById("time").textContent =
    `t = ${f.t_s.toFixed(1)} s` + (f.tf_s === null ? "" : `, formation ${f.tf_s.toFixed(1)} s`);
  drawTable(f);
}

function drawTable(f) {
  const body = document.querySelector("#vehicles tbody");
  while (body.rows.length < f.vehicles.length) body.insertRow().innerHTML = "<td></td>".repeat(9);
  f.vehicles.forEach((v, i) => {
    const p = v.pos_m, vel = v.vel_m_s, cells = body.rows[i].cells;
    const values = [state.scene.vehicles[i].id + (state.scene.vehicles[i].leader ? " *" : ""), v.mode,
      v.armed === null ? "-" : v.armed ? "yes" : "no", p ? fmt(p[0], 1) : "-", p ? fmt(p[1], 1) : "-", p ? fmt(-p[2], 1) : "-",
      vel ? fmt(Math.hypot(vel[0], vel[1]), 1) : "-", fmt(v.err_m, 1), v.link];
    values.forEach((x, k) => { cells[k].textContent = x; });
    cells[8].className = v.link;
    cells[0].style.color = state.scene.vehicles[i].colour;
  });
}

async function loadScene() {
  state.scene = await getJSON("/api/scene");
  state.mode = state.scene.mode;
  drawScene();
}

async function live() {
  const conn = document.getElementById("conn");
  const ws = new WebSocket(`ws://${location.host}/ws`);
  ws.onmessage = async (ev) => {
    const f = JSON.parse(ev.data);
    if (f.plans !== undefined && f.plans !== state.plansSeen) {
      state.plansSeen = f.plans;
      await loadScene();
    }
    state.frames.push(f);
    pushTrail(f);
    drawFrame(f);
  };
  ws.onopen = () => { conn.textContent = "live"; };
  ws.onclose = () => { conn.textContent = "flight server closed: the last picture stays"; };
}

function replay() {
  const box = document.getElementById("replay"), slider = document.getElementById("slider");
  const play = document.getElementById("play"), label = document.getElementById("slider-t");
  box.hidden = false;
  document.getElementById("conn").textContent = "replay";
  slider.max = Math.max(0, state.frames.length - 1);
  const show = (k) => {
    state.index = k;
    state.trails = state.scene.vehicles.map(() => []);
    for (let j = 0; j <= k; j++) {
      state.frames[j].vehicles.forEach((v, i) => { if (v.pos_m) state.trails[i].push([v.pos_m[0], v.pos_m[1]]); });
    }
    redrawTrails();
    drawFrame(state.frames[k]);
    label.textContent = `${state.frames[k].t_s.toFixed(1)} s`;
  };
  slider.oninput = () => show(Number(slider.value));
  let timer = null;
  play.onclick = () => {
    if (timer) { clearInterval(timer); timer = null; play.textContent = "play"; return; }
    play.textContent = "pause";
    timer = setInterval(() => {
      const k = Math.min(state.frames.length - 1, state.index + 1);
      slider.value = k; show(k);
      if (k === state.frames.length - 1) { clearInterval(timer); timer = null; play.textContent = "play"; }
    }, 100);
  };
  if (state.frames.length) { slider.value = slider.max; show(state.frames.length - 1); }
}

async function main() {
  try {
    await loadScene();
    state.frames = await getJSON("/api/frames");
    if (state.mode === "replay") return replay();
    state.frames.forEach(pushTrail);
    if (state.frames.length) {
      const last = state.frames[state.frames.length - 1];
      if (last.plans !== undefined) state.plansSeen = last.plans;
      drawFrame(last);
    }
    await live();
  } catch (err) {
    document.getElementById("conn").textContent = "error: " + err.message;
  }
}

main();
