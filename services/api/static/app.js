// humanav web page: floor map, behavioural map, live walker, click-to-go. Plain JS, no CDN.
"use strict";
(() => {
  const $ = (id) => document.getElementById(id);
  const canvas = $("canvas"), g = canvas.getContext("2d");
  const COLOURS = { left: "31,119,180", right: "214,39,40", straight: "44,160,44" };
  const state = { robot: null, mapId: null, geo: null, cells: null, info: null, status: null,
                  missionId: null, route: null, goal: null, es: null, view: null,
                  posing: false, drag: null, swallowClick: false };

  $("token").value = localStorage.getItem("humanav-token") || "";
  $("token").addEventListener("change", () => localStorage.setItem("humanav-token", $("token").value));

  function message(text, ok) { const m = $("message"); m.textContent = text; m.className = ok ? "ok" : "error"; }
  function detail(body) {
    if (!body) return "request failed";
    if (typeof body.detail === "string") return body.detail;
    if (body.message) return body.message;
    return JSON.stringify(body.detail || body);
  }
  async function api(method, path, body) {
    const headers = {};
    if (body !== undefined) headers["Content-Type"] = "application/json";
    const tok = $("token").value.trim();
    if (method !== "GET" && tok) headers["Authorization"] = "Bearer " + tok;
    const r = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
    let data = null;
    try { data = await r.json(); } catch (e) { data = null; }
    if (!r.ok) throw Object.assign(new Error(detail(data)), { status: r.status, body: data });
    return data;
  }

  // ---------------------------------------------------------------- geometry / view
  function bounds() { return state.info ? state.info.bounds : [0, 0, 10, 10]; }
  function fit() {
    const [x0, y0, x1, y1] = bounds(), pad = 0.03 * Math.max(x1 - x0, y1 - y0);
    const w = x1 - x0 + 2 * pad, h = y1 - y0 + 2 * pad;
    const cssW = canvas.clientWidth || 800, ratio = window.devicePixelRatio || 1;
    const cssH = cssW * h / w;
    canvas.width = Math.round(cssW * ratio); canvas.height = Math.round(cssH * ratio);
    state.view = { s: canvas.width / w, x0: x0 - pad, y1: y1 + pad, ratio };
  }
  const X = (x) => (x - state.view.x0) * state.view.s;
  const Y = (y) => (state.view.y1 - y) * state.view.s;
  function toWorld(ev) {
    const r = canvas.getBoundingClientRect();
    const px = (ev.clientX - r.left) * canvas.width / r.width, py = (ev.clientY - r.top) * canvas.height / r.height;
    return { x: px / state.view.s + state.view.x0, y: state.view.y1 - py / state.view.s };
  }
  function ring(coords) { coords.forEach(([x, y], i) => (i ? g.lineTo(X(x), Y(y)) : g.moveTo(X(x), Y(y)))); g.closePath(); }

  // ---------------------------------------------------------------- drawing
  function draw() {
    if (!state.view) return;
    const s = state.view.s, px = state.view.ratio;
    g.setTransform(1, 0, 0, 1, 0, 0);
    g.fillStyle = "#9a9a9a"; g.fillRect(0, 0, canvas.width, canvas.height);
    if (!state.geo) return;
    const feats = state.geo.features || [];
    // free space: the wall (boundary) white, obstacles grey, with the even-odd rule
    g.beginPath();
    feats.filter((f) => f.properties.kind === "wall").forEach((f) => ring(f.geometry.coordinates[0]));
    g.fillStyle = "#fff"; g.fill();
    // behavioural map cells (dominant class, shade = its share)
    const c = state.cells;
    if (c) {
      for (let iy = 0; iy < c.ny; iy++) for (let ix = 0; ix < c.nx; ix++) {
        const k = iy * c.nx + ix, d = c.dominant[k];
        if (d < 0) continue;
        g.fillStyle = `rgba(${COLOURS[c.classes[d]]},${(0.12 + 0.35 * c.share[k]).toFixed(3)})`;
        const x = c.origin[0] + ix * c.cell_m, y = c.origin[1] + iy * c.cell_m;
        g.fillRect(X(x), Y(y + c.cell_m), c.cell_m * s, c.cell_m * s);
      }
    }
    g.fillStyle = "#9a9a9a"; g.strokeStyle = "#555"; g.lineWidth = 1 * px;
    feats.filter((f) => f.properties.kind === "obstacle").forEach((f) => {
      const polys = f.geometry.type === "MultiPolygon" ? f.geometry.coordinates : [f.geometry.coordinates];
      polys.forEach((p) => { g.beginPath(); ring(p[0]); g.fill(); g.stroke(); });
    });
    feats.filter((f) => f.properties.kind === "wall").forEach((f) => { g.beginPath(); ring(f.geometry.coordinates[0]); g.stroke(); });
    // danger zones
    feats.filter((f) => f.properties.kind === "danger").forEach((f) => {
      g.beginPath(); ring(f.geometry.coordinates[0]);
      g.fillStyle = "rgba(255,0,0,0.18)"; g.fill(); g.strokeStyle = "red"; g.lineWidth = 1.5 * px; g.stroke();
      const p = f.geometry.coordinates[0][0];
      g.fillStyle = "#b00"; g.font = `${11 * px}px sans-serif`; g.fillText(f.properties.name, X(p[0]) + 3 * px, Y(p[1]) - 3 * px);
    });
    // places
    feats.filter((f) => f.properties.kind === "place").forEach((f) => {
      const [x, y] = f.geometry.coordinates;
      g.beginPath(); g.arc(X(x), Y(y), 4 * px, 0, 2 * Math.PI); g.fillStyle = "#1f4e9c"; g.fill();
      g.font = `${12 * px}px sans-serif`; g.fillText(f.properties.name, X(x) + 6 * px, Y(y) - 6 * px);
    });
    // route
    if (state.route) {
      (state.route.features || [state.route]).forEach((f) => {
        const geom = f.geometry || f;
        if (!geom || geom.type !== "LineString") return;
        g.beginPath(); geom.coordinates.forEach(([x, y], i) => (i ? g.lineTo(X(x), Y(y)) : g.moveTo(X(x), Y(y))));
        g.strokeStyle = "#000"; g.lineWidth = 2.5 * px; g.setLineDash([]); g.stroke();
      });
    }
    if (state.goal) {
      const { x, y } = state.goal, r = 7 * px;
      g.strokeStyle = "#000"; g.lineWidth = 2 * px; g.beginPath();
      g.moveTo(X(x) - r, Y(y) - r); g.lineTo(X(x) + r, Y(y) + r); g.moveTo(X(x) + r, Y(y) - r); g.lineTo(X(x) - r, Y(y) + r); g.stroke();
    }
    // the pose being set: where the walker stands and the heading dragged out from it
    if (state.drag) {
      const { x, y, x2, y2 } = state.drag, r = 6 * px;
      g.strokeStyle = "#ff8c00"; g.fillStyle = "#ff8c00"; g.lineWidth = 3 * px;
      g.beginPath(); g.arc(X(x), Y(y), r, 0, 2 * Math.PI); g.fill();
      if (Math.hypot(x2 - x, y2 - y) > 0.05) { g.beginPath(); g.moveTo(X(x), Y(y)); g.lineTo(X(x2), Y(y2)); g.stroke(); }
    }
    // walker
    const p = state.status && state.status.pose;
    if (p) {
      const r = Math.max(0.35 * s, 7 * px), th = p.theta;
      g.save(); g.translate(X(p.x), Y(p.y)); g.rotate(-th);
      g.beginPath(); g.moveTo(r, 0); g.lineTo(-0.7 * r, 0.6 * r); g.lineTo(-0.4 * r, 0); g.lineTo(-0.7 * r, -0.6 * r); g.closePath();
      g.fillStyle = "#ff8c00"; g.fill(); g.strokeStyle = "#000"; g.lineWidth = 1.2 * px; g.stroke(); g.restore();
    }
  }

  // ---------------------------------------------------------------- status panel
  const fmt = (v, d = 2) => (v === null || v === undefined ? "—" : Number(v).toFixed(d));
  function showStatus(st) {
    state.status = st;
    const mode = st.mode || (st.pose ? "idle" : "—");
    $("s-mode").innerHTML = `<span class="mode-${mode}">${mode}</span>` + (st.reason ? ` <small>${st.reason}</small>` : "");
    $("s-mission").textContent = st.mission ? `${st.mission.mission_id}${st.mission.place ? " → " + st.mission.place : ""}` : "none";
    $("s-pose").textContent = st.pose ? `x ${fmt(st.pose.x)}  y ${fmt(st.pose.y)}  θ ${fmt(st.pose.theta)} (${fmt(st.pose.age_s, 1)} s)` : "no pose yet: press Set pose";
    $("s-cell").textContent = st.cell ? `(${st.cell.ix}, ${st.cell.iy}) ${st.ref_class || ""}` : "—";
    $("s-lambda").textContent = st.lambda === null ? "—" : `λ ${fmt(st.lambda)}  ε ${fmt(st.epsilon)}`;
    $("s-torque").textContent = st.torques ? `L ${fmt(st.torques.applied_left_nm)}  R ${fmt(st.torques.applied_right_nm)} N·m` : "—";
    for (const k of ["left", "right", "straight"]) {
      const v = st.confidence ? st.confidence[k] : 0;
      $("c-" + k).style.width = (100 * v).toFixed(1) + "%";
      $("v-" + k).textContent = st.confidence ? fmt(v) : "—";
    }
    $("services").innerHTML = Object.entries(st.services).map(([n, up]) => `<li class="${up ? "up" : ""}">${n}</li>`).join("");
    const mid = st.mission ? st.mission.mission_id : null;
    if (mid !== state.missionId) { state.missionId = mid; loadMission(); }
    draw();
  }
  async function loadMission() {
    if (!state.missionId) { state.route = null; state.goal = null; draw(); return; }
    try {
      const m = await api("GET", `/robots/${state.robot}/destination`);
      state.route = m.route; state.goal = m.goal;
      if (m.map_id !== state.mapId) { $("map").value = m.map_id; await loadMap(m.map_id); }
      draw();
    } catch (e) { /* mission ended meanwhile */ }
  }

  // ---------------------------------------------------------------- loading
  async function loadMap(id) {
    state.mapId = id;
    state.info = await api("GET", `/maps/${id}`);
    state.geo = await api("GET", `/maps/${id}/geojson`);
    state.cells = null;
    if (state.info.active_bmap_id) {
      try { state.cells = await api("GET", `/maps/${id}/behavioural-maps/active/cells`); } catch (e) { state.cells = null; }
    }
    $("places").innerHTML = "";
    for (const p of state.info.places) {
      const b = document.createElement("button");
      b.type = "button"; b.textContent = p.name; b.dataset.place = p.name;
      b.addEventListener("click", () => go({ place: p.name }));
      $("places").appendChild(b);
    }
    fit(); draw();
  }
  function connect() {
    if (state.es) state.es.close();
    const es = new EventSource(`/robots/${state.robot}/events`);
    state.es = es;
    es.addEventListener("status", (ev) => { $("conn").textContent = "live"; $("conn").className = "pill on"; showStatus(JSON.parse(ev.data)); });
    es.onerror = () => { $("conn").textContent = "offline"; $("conn").className = "pill off"; };
  }
  async function go(dest) {
    try {
      const m = await api("POST", `/robots/${state.robot}/destination`, { ...dest, map_id: state.mapId });
      state.missionId = m.mission_id; state.route = m.route; state.goal = m.goal;
      message(`mission ${m.mission_id} sent${m.place ? " to " + m.place : ""}`, true);
      draw();
    } catch (e) { message(`${e.status || ""} ${e.message}`, false); }
  }
  canvas.addEventListener("click", (ev) => {
    if (!state.view) return;
    if (state.posing || state.swallowClick) { state.swallowClick = false; return; }
    const w = toWorld(ev);
    go({ x: Math.round(w.x * 100) / 100, y: Math.round(w.y * 100) / 100 });
  });
  // ---------------------------------------------------------------- set pose: press, drag for the heading, release
  function posing(on) {
    state.posing = on; state.drag = null;
    $("set-pose").setAttribute("aria-pressed", on ? "true" : "false");
    $("set-pose").classList.toggle("active", on);
    canvas.style.cursor = on ? "crosshair" : "";
    if (on) message("click where the walker stands; drag towards its heading", true);
    draw();
  }
  $("set-pose").addEventListener("click", () => posing(!state.posing));
  canvas.addEventListener("pointerdown", (ev) => {
    if (!state.posing || !state.view) return;
    const w = toWorld(ev);
    state.drag = { x: w.x, y: w.y, x2: w.x, y2: w.y };
    canvas.setPointerCapture(ev.pointerId); draw();
  });
  canvas.addEventListener("pointermove", (ev) => {
    if (!state.drag) return;
    const w = toWorld(ev); state.drag.x2 = w.x; state.drag.y2 = w.y; draw();
  });
  canvas.addEventListener("pointerup", async (ev) => {
    if (!state.drag) return;
    const d = state.drag, len = Math.hypot(d.x2 - d.x, d.y2 - d.y);
    const cur = state.status && state.status.pose;
    const theta = len > 0.1 ? Math.atan2(d.y2 - d.y, d.x2 - d.x) : (cur ? cur.theta : 0);
    state.swallowClick = true; posing(false);
    const body = { x: Math.round(d.x * 100) / 100, y: Math.round(d.y * 100) / 100,
                   theta: Math.round(theta * 1000) / 1000, map_id: state.mapId };
    try {
      const r = await api("POST", `/robots/${state.robot}/pose`, body);
      message(r.taken ? `pose set: x ${fmt(r.x)} y ${fmt(r.y)} θ ${fmt(r.theta)}` : `pose sent, not yet taken: ${r.detail}`, true);
    } catch (e) { message(`${e.status || ""} ${e.message}`, false); }
  });
  window.addEventListener("keydown", (ev) => { if (ev.key === "Escape" && state.posing) posing(false); });
  $("cancel").addEventListener("click", async () => {
    try { const r = await api("DELETE", `/robots/${state.robot}/destination`); message(`mission ${r.mission_id} cancelled`, true); }
    catch (e) { message(`${e.status || ""} ${e.message}`, false); }
  });
  $("map").addEventListener("change", () => loadMap($("map").value));
  $("robot").addEventListener("change", () => { state.robot = $("robot").value; state.missionId = undefined; connect(); });
  window.addEventListener("resize", () => { if (state.info) { fit(); draw(); } });

  async function init() {
    try {
      const [robots, maps] = await Promise.all([api("GET", "/robots"), api("GET", "/maps")]);
      $("robot").innerHTML = robots.map((r) => `<option>${r.robot_id}</option>`).join("");
      $("map").innerHTML = maps.map((m) => `<option value="${m.id}">${m.name}</option>`).join("");
      state.robot = robots.length ? robots[0].robot_id : null;
      if (maps.length) {
        const st = state.robot ? await api("GET", `/robots/${state.robot}/status`) : null;
        const ids = maps.map((m) => m.id);
        let first = st && st.mission ? st.mission.map_id : st && st.map_id;
        if (!ids.includes(first)) first = ids[0];
        $("map").value = first; await loadMap(first);
        if (st) showStatus(st);  // the panel is right from the start, before the first event arrives
      }
      if (state.robot) connect();
      document.body.dataset.ready = "1";
    } catch (e) { message("cannot load: " + e.message, false); }
  }
  init();
})();
