// The chair's screen: draws the map, the chair at its estimate (footprint and 2-sigma ellipse), the echoes,
// the route and goal; STOP always; goto by tapping the map (confirmed); the pose by dragging (confirmed).
// It talks only to wheelchair-view (same origin): /api/stream (Server-Sent Events) and /api/* requests.
"use strict";

(function () {
  const params = new URLSearchParams(location.search);
  if (params.get("token")) sessionStorage.setItem("wheelchair-token", params.get("token"));
  const token = sessionStorage.getItem("wheelchair-token");

  const canvas = document.getElementById("map");
  const ctx = canvas.getContext("2d");
  const $ = (id) => document.getElementById(id);
  const state = { map: null, status: null, link: null, viewUp: false, pending: null, drag: null, posing: false,
                  chairScreen: null, draws: 0 };
  window.wheelchairView = state; // read by the browser test and handy in a console

  // ---- world <-> screen ---------------------------------------------------------------------------
  let view = { scale: 50, ox: 0, oy: 0 };
  function fit() {
    const dpr = window.devicePixelRatio || 1;
    const w = canvas.clientWidth, h = canvas.clientHeight;
    canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr);
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    const b = state.map ? state.map.bounds : [-5, -5, 5, 5];
    const margin = 0.7;
    const bw = b[2] - b[0] + 2 * margin, bh = b[3] - b[1] + 2 * margin;
    const scale = Math.max(1, Math.min(w / bw, h / bh));
    view = { scale, ox: (w - bw * scale) / 2 - (b[0] - margin) * scale, oy: (h + bh * scale) / 2 + (b[1] - margin) * scale };
  }
  const toScreen = (x, y) => [view.ox + x * view.scale, view.oy - y * view.scale];
  const toWorld = (sx, sy) => [(sx - view.ox) / view.scale, (view.oy - sy) / view.scale];
  state.toScreen = toScreen;

  // ---- drawing ------------------------------------------------------------------------------------
  function line(points, close) {
    ctx.beginPath();
    points.forEach((p, i) => { const [sx, sy] = toScreen(p[0], p[1]); i ? ctx.lineTo(sx, sy) : ctx.moveTo(sx, sy); });
    if (close) ctx.closePath();
  }
  function ellipse(pose, cov) {
    // 2-sigma ellipse of the position: eigenvalues and axis of the 2x2 block
    const a = cov[0][0], b = cov[0][1], c = cov[1][1];
    if (![a, b, c].every(Number.isFinite)) return;
    const mid = (a + c) / 2, d = Math.sqrt(((a - c) / 2) ** 2 + b * b);
    const r1 = 2 * Math.sqrt(Math.max(mid + d, 0)), r2 = 2 * Math.sqrt(Math.max(mid - d, 0));
    const angle = 0.5 * Math.atan2(2 * b, a - c);
    const [sx, sy] = toScreen(pose[0], pose[1]);
    ctx.beginPath();
    ctx.ellipse(sx, sy, Math.max(r1 * view.scale, 1), Math.max(r2 * view.scale, 1), -angle, 0, 2 * Math.PI);
    ctx.fillStyle = "rgba(11,79,138,0.18)"; ctx.fill();
    ctx.strokeStyle = "#0b4f8a"; ctx.lineWidth = 2; ctx.stroke();
  }
  function footprint(pose, colour) {
    const fp = state.map.footprint;
    const back = -fp.axle_to_back, front = fp.length - fp.axle_to_back, half = fp.width / 2;
    const c = Math.cos(pose[2]), s = Math.sin(pose[2]);
    const body = [[back, -half], [front, -half], [front, half], [back, half]];
    const world = body.map(([bx, by]) => [pose[0] + c * bx - s * by, pose[1] + s * bx + c * by]);
    line(world, true);
    ctx.fillStyle = colour; ctx.fill();
    ctx.strokeStyle = "#111"; ctx.lineWidth = 2; ctx.stroke();
    // heading: a line from the axle to the front
    line([[pose[0], pose[1]], [pose[0] + c * front, pose[1] + s * front]]);
    ctx.strokeStyle = "#fff"; ctx.lineWidth = 3; ctx.stroke();
  }
  function goalMark(goal, colour) {
    const [sx, sy] = toScreen(goal[0], goal[1]);
    ctx.beginPath(); ctx.arc(sx, sy, 12, 0, 2 * Math.PI);
    ctx.strokeStyle = colour; ctx.lineWidth = 4; ctx.stroke();
    ctx.beginPath(); ctx.moveTo(sx - 16, sy); ctx.lineTo(sx + 16, sy); ctx.moveTo(sx, sy - 16); ctx.lineTo(sx, sy + 16);
    ctx.lineWidth = 2; ctx.stroke();
  }

  function draw() {
    const w = canvas.clientWidth, h = canvas.clientHeight;
    ctx.clearRect(0, 0, w, h);
    const m = state.map;
    if (!m) {
      ctx.fillStyle = "#555"; ctx.font = "24px system-ui"; ctx.fillText("Waiting for the chair's map…", 20, 40);
      return;
    }
    // 1 m grid
    ctx.strokeStyle = "#eee"; ctx.lineWidth = 1;
    for (let x = Math.floor(m.bounds[0]); x <= m.bounds[2]; x++) { line([[x, m.bounds[1]], [x, m.bounds[3]]]); ctx.stroke(); }
    for (let y = Math.floor(m.bounds[1]); y <= m.bounds[3]; y++) { line([[m.bounds[0], y], [m.bounds[2], y]]); ctx.stroke(); }
    for (const p of m.polygons) { line(p.points, true); ctx.fillStyle = "#c9c3b5"; ctx.fill(); ctx.strokeStyle = "#6b6354"; ctx.lineWidth = 2; ctx.stroke(); }
    ctx.strokeStyle = "#222"; ctx.lineWidth = 4; ctx.lineCap = "round";
    for (const wall of m.walls) { line(wall); ctx.stroke(); }
    ctx.lineCap = "butt";
    const st = state.status;
    if (st) {
      if (st.route && st.route.length > 1) {
        line(st.route); ctx.setLineDash([8, 6]); ctx.strokeStyle = "#0a5d1e"; ctx.lineWidth = 3; ctx.stroke(); ctx.setLineDash([]);
      }
      if (st.goal) goalMark(st.goal, "#0a5d1e");
      if (st.pose && st.pose.every(Number.isFinite)) {
        const sure = st.localisation === "sure";
        footprint(st.pose, st.localisation === "suspect" ? "#e8a0a0" : sure ? "#7fb2e0" : "#c0cfe0");
        if (st.cov) ellipse(st.pose, st.cov); // on top: where the chair may be (2 sigma)
        state.chairScreen = toScreen(st.pose[0], st.pose[1]);
      } else {
        state.chairScreen = null;
      }
      for (const e of st.echoes || []) {
        const [sx, sy] = toScreen(e[0], e[1]);
        ctx.beginPath(); ctx.arc(sx, sy, 6, 0, 2 * Math.PI); ctx.fillStyle = "#d35400"; ctx.fill();
      }
    }
    if (state.pending && state.pending.kind === "goto") goalMark(state.pending.at, "#0b4f8a");
    if (state.pending && state.pending.kind === "pose") footprint(state.pending.pose, "rgba(11,79,138,0.4)");
    if (state.drag) {
      line([state.drag.start, state.drag.now]); ctx.strokeStyle = "#0b4f8a"; ctx.lineWidth = 4; ctx.stroke();
    }
    state.draws += 1;
  }

  // ---- the words around the map -------------------------------------------------------------------
  const WORDS = { idle: "Waiting", seek: "Going to the goal", avoid: "Going round an obstacle", arrived: "Arrived",
                  manual: "Manual: joystick", stopped: "Stopped", fault: "Stopped" };
  function showStatus() {
    const st = state.status;
    const live = state.viewUp && state.link && state.link.connected;
    const link = $("link");
    if (!state.viewUp) { link.textContent = "The screen's server is not answering: reconnecting…"; link.className = "link-wait"; }
    else if (!live) { link.textContent = "The chair's daemon is not answering: reconnecting…"; link.className = "link-wait"; }
    else { link.textContent = state.link.connections > 1 ? "Connected (the daemon restarted)" : "Connected"; link.className = "link-ok"; }
    const mode = $("mode");
    if (!st) { mode.textContent = live ? "Waiting for the chair…" : "Not connected to the chair"; mode.className = "mode-idle"; }
    else {
      mode.textContent = (live ? "" : "Last known: ") + (st.words || WORDS[st.mode] || st.mode);
      mode.className = "mode-" + st.mode;
    }
    if (st) {
      $("where").textContent = st.pose && st.pose.every(Number.isFinite)
        ? `at (${st.pose[0].toFixed(2)}, ${st.pose[1].toFixed(2)}) m, heading ${(st.pose[2] * 180 / Math.PI).toFixed(0)}°`
        : "position unknown";
      const words = { sure: "sure", unsure: "unsure", suspect: "LOST: set the position" };
      let sure = "localisation" + (st.method ? ` (${st.method})` : "") + ": " + (words[st.localisation] || "–");
      const c = st.calibration;
      if (c && [c.left, c.right, c.track].every(Number.isFinite)) {
        sure += ` · wheels ×${c.left.toFixed(3)}/${c.right.toFixed(3)}, track ×${c.track.toFixed(3)}` + (c.state ? ` (${c.state})` : "");
      }
      $("sure").textContent = sure;
      $("battery").textContent = st.battery_v ? `battery ${st.battery_v.toFixed(1)} V` + (st.battery_low ? " LOW" : "") : "battery: –";
      const boards = st.boards || {};
      $("boards").textContent = "boards: " + Object.keys(boards).map((n) => {
        const b = boards[n]; return `${n} ${b.state || (b.ok === false ? "lost" : "ok")}`;
      }).join(", ");
      const stoppedish = ["stopped", "fault", "manual"].includes(st.mode);
      $("resume").hidden = !(stoppedish && token);
      $("setpose").classList.toggle("go", st.localisation === "suspect" && !!token);
    }
    $("readonly").hidden = !!token;
    $("setpose").hidden = !token;
    $("hint").textContent = !token ? "View only." : state.posing
      ? "Press where the chair stands and drag the way it faces."
      : "Tap the map to choose where to go.";
  }

  // ---- requests -----------------------------------------------------------------------------------
  async function send(cmd, body) {
    const headers = { "Content-Type": "application/json" };
    if (token) headers["X-Wheelchair-Token"] = token;
    try {
      const r = await fetch("/api/" + cmd, { method: "POST", headers, body: JSON.stringify(body || {}) });
      const reply = await r.json();
      state.lastReply = { cmd, status: r.status, reply };
      $("message").textContent = reply.ok ? "" : (reply.error || `${cmd} refused`);
      return reply;
    } catch (err) {
      $("message").textContent = `${cmd}: the screen's server is not answering`;
      return { ok: false };
    }
  }
  $("stop").addEventListener("click", () => { state.pending = null; $("confirm").hidden = true; send("stop"); });
  $("resume").addEventListener("click", () => send("resume"));
  $("setpose").addEventListener("click", () => {
    state.posing = !state.posing; $("setpose").classList.toggle("active", state.posing); showStatus();
  });

  function ask(text, pending) {
    state.pending = pending;
    $("confirm-text").textContent = text;
    $("confirm-yes").textContent = pending.kind === "goto" ? "Go there" : "Set position";
    $("confirm").hidden = false;
    draw();
  }
  $("confirm-no").addEventListener("click", () => { state.pending = null; $("confirm").hidden = true; draw(); });
  $("confirm-yes").addEventListener("click", async () => {
    const p = state.pending; state.pending = null; $("confirm").hidden = true;
    if (!p) return;
    if (p.kind === "goto") await send("goto", { x: p.at[0], y: p.at[1] });
    else {
      const reply = await send("pose", { x: p.pose[0], y: p.pose[1], theta: p.pose[2] });
      if (reply.ok) { state.posing = false; $("setpose").classList.remove("active"); }
    }
    draw(); showStatus();
  });

  // tap: a goal; in "Set position": press, drag, release = position and heading
  function point(ev) { const r = canvas.getBoundingClientRect(); return toWorld(ev.clientX - r.left, ev.clientY - r.top); }
  canvas.addEventListener("pointerdown", (ev) => {
    if (!token || !state.map) return;
    const at = point(ev);
    if (state.posing) { state.drag = { start: at, now: at }; canvas.setPointerCapture(ev.pointerId); }
  });
  canvas.addEventListener("pointermove", (ev) => { if (state.drag) { state.drag.now = point(ev); draw(); } });
  canvas.addEventListener("pointerup", (ev) => {
    if (!token || !state.map) return;
    const at = point(ev);
    if (state.drag) {
      const s = state.drag.start; state.drag = null;
      const dx = at[0] - s[0], dy = at[1] - s[1];
      if (Math.hypot(dx, dy) < 0.15) { $("message").textContent = "Drag from where the chair stands towards where it faces."; draw(); return; }
      const theta = Math.atan2(dy, dx);
      ask(`Set the chair at (${s[0].toFixed(2)}, ${s[1].toFixed(2)}) facing ${(theta * 180 / Math.PI).toFixed(0)}°?`,
          { kind: "pose", pose: [s[0], s[1], theta] });
      return;
    }
    if (!state.posing) ask(`Go to (${at[0].toFixed(2)}, ${at[1].toFixed(2)})?`, { kind: "goto", at });
  });

  // ---- the stream ---------------------------------------------------------------------------------
  async function loadMap() {
    try {
      const r = await fetch("/api/map");
      if (r.ok) { state.map = await r.json(); fit(); draw(); }
    } catch (err) { /* the stream's link event retries */ }
  }
  function connect() {
    const es = new EventSource("/api/stream");
    es.onopen = () => { state.viewUp = true; showStatus(); };
    es.onerror = () => { state.viewUp = false; showStatus(); }; // EventSource reconnects by itself
    es.addEventListener("link", (ev) => {
      const was = state.link; state.link = JSON.parse(ev.data); state.viewUp = true;
      if (state.link.connected && (!was || !was.connected || !state.map)) loadMap();
      showStatus();
    });
    es.addEventListener("map", (ev) => { state.map = JSON.parse(ev.data); fit(); draw(); });
    es.addEventListener("status", (ev) => { state.status = JSON.parse(ev.data); state.viewUp = true; draw(); showStatus(); });
  }
  window.addEventListener("resize", () => { fit(); draw(); });
  fit(); draw(); showStatus(); connect();
})();
