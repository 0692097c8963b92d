// kagura DanceDJ performer screen (seed section 5.5, figs. 5.2 and 5.6).
// Frames arrive over a WebSocket from kagura.nodes.view.server: "skeleton" (joint names and
// parents, when they change), "timelines" (a deck's E_trans costs per beat, when they change),
// "log" (actions and errors of frames this browser skipped), "face_meta" (the face's channels
// and rig, when they change) and "frame" (numbers only; positions in integer millimetres). Drawing runs on requestAnimationFrame with the newest
// frame, so a slow display never backs up the stream.
"use strict";
(() => {
  const AUDIENCE = new URLSearchParams(location.search).get("audience") === "1";
  if (AUDIENCE) document.body.classList.add("audience");
  const DECKS = ["A", "B"];
  const COLOURS = { A: "#2ec4b6", B: "#ffb020", mix: "#f2f4f8" };
  const VISIBLE_BEFORE = 0.25; // the playhead sits a quarter into the timeline: more look-ahead

  // E_trans cost -> colour: blue (smooth cut) -> violet -> red (large jump), linear in RGB.
  // docs/live_view.md gives the same stops; tests recompute them.
  const STOPS = [[0.0, [40, 100, 255]], [0.5, [150, 70, 200]], [1.0, [255, 50, 40]]];
  function costColor(v) {
    if (v === null || v === undefined || !isFinite(v)) return null;
    v = Math.min(1, Math.max(0, v));
    const i = v <= 0.5 ? 0 : 1;
    const [a, ca] = STOPS[i], [b, cb] = STOPS[i + 1];
    const u = (v - a) / (b - a);
    return ca.map((c, k) => Math.round(c + (cb[k] - c) * u));
  }

  const S = {
    skel: null, frame: null, dirty: false, timelines: {}, cams: {},
    stats: { received: 0, drawn: 0, gaps: 0, fps: 0, lastSeq: 0, connected: false, connects: 0, skeletons: 0,
             timelines: 0, faceMetas: 0 },
    errorsShown: [], actionsShown: [], onHello: [], hello: null, faceMeta: null,
  };
  // mic.js sends through kaguraView.send; face.js draws from the frames' "face"
  const send = (data) => { if (S.ws && S.ws.readyState === 1) { S.ws.send(data); return true; } return false; };
  window.kaguraView = { state: S, stats: S.stats, costColor, audience: AUDIENCE, send,
                        socket: () => S.ws, onHello: (cb) => { S.onHello.push(cb); if (S.hello) cb(S.hello); } };

  const $ = (sel, root = document) => root.querySelector(sel);

  // ------------------------------------------------------------------ skeleton
  function nameWords(name) {
    return name.replace(/([a-z0-9])([A-Z])/g, "$1 $2").replace(/([A-Z])([A-Z][a-z])/g, "$1 $2")
      .toLowerCase().split(/[^a-z]+/).filter(Boolean);
  }

  function sideOf(name) {
    const w = nameWords(name);
    if (w.some((x) => x === "l" || x === "left" || x === "lft")) return "L";
    if (w.some((x) => x === "r" || x === "right" || x === "rgt")) return "R";
    return "C";
  }

  function prepareSkeleton(s) {
    const names = s.joints, parents = s.parents, lower = names.map((n) => n.toLowerCase());
    let head = lower.findIndex((n) => n === "head" || n.endsWith("head"));
    if (head < 0) head = -1;
    // the side from the name's words ("CC_Base_L_Thigh", "Hand_R", "LeftArm", "l_hip"): the 2D
    // figures and the 3D stage (stage3d.js reads skel.side) colour a captured skeleton's sides
    const side = names.map(sideOf);
    const bones = [];
    parents.forEach((p, j) => { if (p >= 0) bones.push([p, j]); });
    // limbs are thinner than the spine chain; hands and feet thinner still
    const width = bones.map(([p, j]) => {
      const n = lower[j];
      if (side[j] === "C") return 0.075;
      if (/hand|wrist|toe|finger|thumb/.test(n)) return 0.035;
      if (/shoulder|clavicle|collar/.test(n)) return 0.05;
      return 0.05;
    });
    // profile and character (the skinned character's url and roles): for stage3d.js
    return { names, parents, head, side, bones, width, n: names.length, profile: s.profile || null, roleBones: s.role_bones || [], character: s.character || null };
  }

  // ------------------------------------------------------------------ characters
  function sizeCanvas(cv) {
    const r = cv.getBoundingClientRect(), dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(r.width * dpr)), h = Math.max(1, Math.round(r.height * dpr));
    if (cv.width !== w || cv.height !== h) { cv.width = w; cv.height = h; }
    return [w, h];
  }

  function drawFigure(cv, key, pos, colour, label) {
    if (window.kaguraStage3d && window.kaguraStage3d.active) return; // stage3d (issue 16): the 3D stage draws
    const ctx = cv.getContext("2d");
    const [W, H] = sizeCanvas(cv);
    ctx.clearRect(0, 0, W, H);
    const sk = S.skel;
    if (!sk || !pos || pos.length !== 3 * sk.n) {
      ctx.fillStyle = "#3a4254"; ctx.font = `bold ${Math.round(H / 14)}px sans-serif`;
      ctx.textAlign = "center"; ctx.fillText(label, W / 2, H / 2);
      return;
    }
    const n = sk.n, X = new Float32Array(n), Y = new Float32Array(n), Z = new Float32Array(n);
    let ymax = -Infinity;
    for (let i = 0; i < n; i++) { X[i] = pos[3 * i] / 1000; Y[i] = pos[3 * i + 1] / 1000; Z[i] = pos[3 * i + 2] / 1000; ymax = Math.max(ymax, Y[i]); }
    // camera: fixed scale per skeleton (from the first frame's height, so cm or m both fit),
    // floor fixed, horizontally following the root smoothly so travel stays visible
    // one scale for all columns (one skeleton): the tallest pose seen so far, so a crouched
    // first frame does not fix a wrong size and the three characters stay comparable
    if (S.heightSkel !== sk) { S.heightSkel = sk; S.height = 0; }
    S.height = Math.max(S.height, ymax * 1.04, 1e-3);
    let cam = S.cams[key];
    if (!cam || cam.skel !== sk) { cam = S.cams[key] = { skel: sk, cx: X[0] }; }
    cam.height = S.height;
    const dx = X[0] - cam.cx;
    cam.cx += Math.abs(dx) > cam.height ? dx : 0.08 * dx;
    const s = (H * 0.84) / cam.height, floorY = H * 0.91, cxs = W / 2;
    const sx = (x) => cxs + (x - cam.cx) * s, sy = (y) => floorY - y * s;

    // floor: a line with ticks every tenth of the figure's height, fixed in the world
    ctx.strokeStyle = "#2b3346"; ctx.lineWidth = Math.max(1, H / 300);
    ctx.beginPath(); ctx.moveTo(0, floorY); ctx.lineTo(W, floorY); ctx.stroke();
    const step = cam.height / 4, x0 = Math.floor((cam.cx - W / 2 / s) / step) * step;
    ctx.beginPath();
    for (let x = x0; sx(x) < W; x += step) { ctx.moveTo(sx(x), floorY); ctx.lineTo(sx(x) - H * 0.03, floorY + H * 0.04); }
    ctx.stroke();
    // shadow under the root
    ctx.fillStyle = "rgba(0,0,0,0.45)";
    ctx.beginPath(); ctx.ellipse(sx(X[0]), floorY, cam.height * 0.16 * s, cam.height * 0.025 * s, 0, 0, 2 * Math.PI); ctx.fill();

    // bones far to near (the character faces +Z, towards the viewer); opaque, darker when far
    const order = sk.bones.map((b, k) => k).sort((a, b) => (Z[sk.bones[a][0]] + Z[sk.bones[a][1]]) - (Z[sk.bones[b][0]] + Z[sk.bones[b][1]]));
    ctx.lineCap = "round"; ctx.lineJoin = "round";
    const zmid = Z[0], rgb = parseHex(colour);
    for (const k of order) {
      const [p, j] = sk.bones[k];
      const depth = ((Z[p] + Z[j]) / 2 - zmid) / cam.height; // about -0.3 .. 0.3
      const f = Math.max(0.5, Math.min(1, 0.85 + depth * 1.2)) * (sk.side[j] === "R" ? 0.78 : 1);
      ctx.strokeStyle = `rgb(${Math.round(rgb[0] * f)},${Math.round(rgb[1] * f)},${Math.round(rgb[2] * f)})`;
      ctx.lineWidth = Math.max(2, sk.width[k] * cam.height / 1.7 * s);
      ctx.beginPath(); ctx.moveTo(sx(X[p]), sy(Y[p])); ctx.lineTo(sx(X[j]), sy(Y[j])); ctx.stroke();
    }
    if (sk.head >= 0) {
      const h = sk.head;
      ctx.fillStyle = colour;
      ctx.beginPath(); ctx.arc(sx(X[h]), sy(Y[h]) - cam.height * 0.045 * s, cam.height * 0.065 * s, 0, 2 * Math.PI); ctx.fill();
    }
  }

  const _hex = {};
  function parseHex(hex) {
    if (!_hex[hex]) { const v = parseInt(hex.slice(1), 16); _hex[hex] = [(v >> 16) & 255, (v >> 8) & 255, v & 255]; }
    return _hex[hex];
  }

  // ------------------------------------------------------------------ timelines
  function buildTimeline(deck) {
    const box = $(`#tl-${deck} .cells`);
    const tl = S.timelines[deck];
    box.textContent = "";
    if (!tl || !tl.costs) { box.dataset.clip = tl ? (tl.clip || "") : ""; return; }
    const frag = document.createDocumentFragment();
    tl.costs.forEach((c, i) => {
      const d = document.createElement("div");
      d.className = "cell" + (i % 4 === 0 ? " down" : "");
      d.dataset.beat = i;
      d.dataset.cost = c === null ? "" : c;
      d.style.left = `calc(var(--cell) * ${i})`;
      const rgb = costColor(c);
      if (rgb) d.style.backgroundColor = `rgb(${rgb[0]}, ${rgb[1]}, ${rgb[2]})`;
      if (i % 4 === 0) d.textContent = String(i);
      frag.appendChild(d);
    });
    box.appendChild(frag);
    box.dataset.clip = tl.clip || "";
    box.dataset.best = "";
  }

  function updateTimeline(deck, d, best) {
    const el = $(`#tl-${deck}`), box = $(".cells", el);
    if (!S.cellPx) S.cellPx = parseFloat(getComputedStyle(document.documentElement).getPropertyValue("--cell")) || 18;
    const cell = S.cellPx, width = el.clientWidth;
    const beat = d && d.beat !== null ? d.beat : 0;
    box.style.transform = `translateX(${(width * VISIBLE_BEFORE - beat * cell).toFixed(1)}px)`;
    const b = best === null || best === undefined ? "" : String(best);
    // a best cue outside the visible beats gets an arrow at that edge
    const off = $(".cueoff", el);
    const bx = b === "" ? null : width * VISIBLE_BEFORE + (best - beat) * cell;
    const side = bx === null || !S.timelines[deck] || !S.timelines[deck].costs ? "" : bx < 0 ? "left" : bx > width - cell ? "right" : "";
    if (off.dataset.side !== side || off.dataset.best !== b) {
      off.dataset.side = side; off.dataset.best = b;
      off.className = "cueoff " + side;
      off.textContent = side === "left" ? `\u25C0 CUE ${b}` : side === "right" ? `CUE ${b} \u25B6` : "";
    }
    if (box.dataset.best !== b) {
      const old = $(".cell.best", box); if (old) old.classList.remove("best");
      const nu = b === "" ? null : $(`.cell[data-beat="${b}"]`, box); if (nu) nu.classList.add("best");
      box.dataset.best = b;
    }
  }

  // ------------------------------------------------------------------ text
  const fmt = (x, nd) => (x === null || x === undefined ? "--" : Number(x).toFixed(nd));
  const mmss = (s) => (s === null || s === undefined ? "" : `${Math.floor(s / 60)}:${String(Math.floor(s % 60)).padStart(2, "0")}`);
  function setText(el, v) { if (el.textContent !== v) el.textContent = v; }

  function updateDeckInfo(deck, d, best) {
    const box = $(`#info-${deck}`);
    setText($(".clip", box), d && d.clip ? d.clip : "no clip");
    setText($(".title", box), d && d.title ? d.title : "");
    setText($(".bpm", box), fmt(d && d.bpm, 1));
    setText($(".beat", box), d && d.beat !== null && d.clip ? `beat ${fmt(d.beat, 1)} / ${d.n_beats}` : "");
    setText($(".dur", box), d && d.clip ? mmss(d.duration_s) : "");
    const play = $(".badge.play", box), sync = $(".badge.sync", box);
    play.classList.toggle("on", !!(d && d.playing)); setText(play, d && d.playing ? "PLAY" : "PAUSE");
    sync.classList.toggle("on", !!(d && d.synced));
    setText($(".speed", box), `x${fmt(d ? d.speed : 1, 2)}`);
    setText($(".cue", box), best === null || best === undefined ? "" : `CUE ${best}`);
    $(`#col-${deck} .weight .fill`).style.width = `${Math.round(100 * (d && d.weight ? d.weight : 0))}%`;
  }

  function updateMaster(f) {
    const m = f.master || {};
    setText($("#master-bpm"), fmt(m.bpm, 1));
    const beat = m.beat === null || m.beat === undefined ? null : m.beat;
    const count = beat === null ? -1 : ((Math.floor(beat) % 4) + 4) % 4;
    setText($("#master-bar"), beat === null ? "bar -- · beat --" : `bar ${Math.floor(beat / 4) + 1} · beat ${count + 1}`);
    const glow = beat === null ? 0 : 1 - 0.65 * (beat - Math.floor(beat));
    document.querySelectorAll("#beatbars .bar").forEach((el, i) => {
      el.classList.toggle("lit", i === count);
      el.style.setProperty("--glow", i === count ? glow.toFixed(2) : "1");
    });
    $("#xfader .knob").style.left = `${100 * (f.x || 0)}%`;
  }

  // actions and rejected actions: handled per received frame, never missed by a skipped draw
  function takeLog(actions, errors) {
    const now = performance.now();
    for (const a of actions || []) S.actionsShown.push({ text: describe(a), at: now });
    for (const e of errors || []) S.errorsShown.push({ text: e, at: now });
    S.actionsShown = S.actionsShown.slice(-2);
    if ((errors || []).length) {
      const fl = $("#flash");
      fl.textContent = "REJECTED: " + errors[errors.length - 1];
      fl.classList.add("on");
      clearTimeout(S.flashTimer);
      S.flashTimer = setTimeout(() => fl.classList.remove("on"), 2500);
    }
  }
  function describe(a) {
    if (typeof a !== "object" || a === null) return String(a);
    const parts = [a.do];
    if (a.deck) parts.push(a.deck);
    for (const k of ["clip", "value", "target"]) {
      const v = a[k];
      if (v !== undefined && v !== null) parts.push(typeof v === "number" && !Number.isInteger(v) ? v.toFixed(2) : String(v));
    }
    return parts.join(" ");
  }

  // ------------------------------------------------------------------ drawing
  function draw() {
    requestAnimationFrame(draw);
    const now = performance.now();
    if (S.lastRaf) S.stats.rafMs = 0.9 * (S.stats.rafMs || 16) + 0.1 * (now - S.lastRaf);
    S.lastRaf = now;
    if (!S.dirty || !S.frame) return;
    S.dirty = false;
    const f = S.frame;
    drawFigure($("#cv-mix"), "mix", f.mix, COLOURS.mix, "");
    if (window.kaguraFace) window.kaguraFace.draw();
    if (!AUDIENCE) {
      for (const k of DECKS) {
        const d = f.decks ? f.decks[k] : null;
        const best = f.best ? f.best[k] : null;
        drawFigure($(`#cv-${k}`), k, d ? d.pos : null, COLOURS[k], "NO CLIP");
        updateDeckInfo(k, d, best);
        updateTimeline(k, d, best);
      }
      updateMaster(f);
      setText($("#actions"), S.actionsShown.map((a) => a.text).join("\n"));
    }
    S.stats.drawn++;
    S.stats.drawMs = 0.9 * (S.stats.drawMs || 0) + 0.1 * (performance.now() - now);
    S.stats.lastDrawnSeq = f.seq;
  }

  function setStatus() {
    const st = $("#status"), s = S.stats;
    st.classList.toggle("offline", !s.connected);
    setText(st, s.connected ? `live · ${s.fps.toFixed(0)} fps · t ${S.frame ? S.frame.t.toFixed(1) : "--"} s · skipped ${s.gaps}`
      : "OFFLINE · reconnecting");
  }

  // ------------------------------------------------------------------ stream
  // One WebSocket (/ws): each message is a JSON object whose keys say what it carries, in
  // this order: skeleton, face_meta, timelines, log, frame, face. It reconnects by itself (the
  // loop restarting, a network blip). The microphone (mic.js) sends up the same socket.
  function onMessage(e) {
    if (typeof e.data !== "string") return;
    const m = JSON.parse(e.data), s = S.stats;
    if (m.hello) { S.hello = m.hello; for (const cb of S.onHello) cb(m.hello); }
    if (m.skeleton) { S.skel = prepareSkeleton(m.skeleton); s.skeletons++; }
    if (m.face_meta) { S.faceMeta = m.face_meta; s.faceMetas++; if (window.kaguraFace) window.kaguraFace.setMeta(m.face_meta); }
    for (const d of m.timelines || []) {
      S.timelines[d.deck] = d; s.timelines++;
      if (!AUDIENCE) buildTimeline(d.deck);
    }
    for (const d of m.log || []) takeLog(d.actions, d.errors);
    const f = m.frame;
    if (f) {
      if (s.lastSeq && f.seq > s.lastSeq + 1) s.gaps += f.seq - s.lastSeq - 1;
      s.lastSeq = f.seq; s.received++;
      S.frame = f; S.dirty = true;
      if (f.actions.length || f.errors.length) takeLog(f.actions, f.errors);
    }
    // the face in its own key: a predictor that runs as the microphone's audio arrives sends it between frames
    if (m.face && window.kaguraFace) window.kaguraFace.onFace(m.face);
  }

  function connect() {
    const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
    ws.onmessage = onMessage;
    ws.onopen = () => { S.stats.connected = true; S.stats.connects++; setStatus(); };
    ws.onclose = () => {
      S.stats.connected = false; setStatus();
      if (S.ws === ws) setTimeout(connect, 1000);
    };
    S.ws = ws;
  }

  let lastCount = 0, lastTime = performance.now();
  setInterval(() => {
    const now = performance.now();
    S.stats.fps = (S.stats.received - lastCount) * 1000 / (now - lastTime);
    lastCount = S.stats.received; lastTime = now;
    setStatus();
  }, 1000);
  connect();
  requestAnimationFrame(draw);
})();
