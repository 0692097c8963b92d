// kagura: the singing face on the performer and audience pages (kagura.nodes.view.face).
// With a rig: its front projection, v = n + sum_k w_k d_k (the blendshape model), the head
// turned by yaw, pitch and roll about the neck, triangles filled far to near and shaded by
// how much they face the viewer. Without a rig: a bar per ARKit weight.
"use strict";
(() => {
  const F = {
    meta: null, rig: null, face: null, dirty: false,
    // what tests and the latency benchmark read: faces received, their weights, latencies
    stats: { faces: 0, drawn: 0, lat: [], history: [], neutral: false, mic: null },
  };
  window.kaguraFace = F;
  const HISTORY = 4000, LATENCIES = 4000;
  const box = document.getElementById("facebox"), cv = document.getElementById("cv-face");
  const micLabel = document.getElementById("face-mic");

  F.setMeta = (m) => {
    F.meta = m; F.rig = null; F.dirty = true;
    if (m && m.rig) {
      const r = m.rig, shapes = {};
      for (const [ci, ids, d] of r.shapes) shapes[ci] = { ids: Int32Array.from(ids), d: Float32Array.from(d) };
      F.rig = { n: r.n, p: Float32Array.from(r.p), tri: Int32Array.from(r.tri), pivot: r.pivot, shapes,
                v: new Float32Array(3 * r.n) };
    }
    if (box) box.hidden = !m;
  };

  F.onFace = (f) => {
    const s = F.stats, now = performance.now();
    s.faces++; s.mic = f.mic; s.neutral = f.w.every((x) => x === 0);
    if (f.cap !== null && f.cap !== undefined && f.i !== F.lastIndex) {
      s.lat.push(now - f.cap);
      if (s.lat.length > LATENCIES) s.lat.splice(0, s.lat.length - LATENCIES);
    }
    if (f.i !== F.lastIndex) {
      s.history.push([f.i, f.t, f.w, f.head, f.mic]);
      if (s.history.length > HISTORY) s.history.splice(0, s.history.length - HISTORY);
    }
    F.lastIndex = f.i;
    F.face = f; F.dirty = true;
  };

  function sizeCanvas() {
    const r = cv.getBoundingClientRect(), dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(r.width * dpr)), h = Math.max(1, Math.round(r.height * dpr));
    if (cv.width !== w || cv.height !== h) { cv.width = w; cv.height = h; }
    return [w, h];
  }

  function drawRig(ctx, W, H, f) {
    const R = F.rig, n = R.n, p = R.p, v = R.v;
    v.set(p);
    if (!R.moved || R.moved.length !== n) R.moved = new Float32Array(n);
    const moved = R.moved;
    moved.fill(0);
    for (let c = 0; c < f.w.length; c++) {
      const w = f.w[c] / 1000, sh = R.shapes[c];
      if (!w || !sh) continue;
      const ids = sh.ids, d = sh.d;
      for (let k = 0; k < ids.length; k++) {
        const j = 3 * ids[k];
        v[j] += w * d[3 * k]; v[j + 1] += w * d[3 * k + 1]; v[j + 2] += w * d[3 * k + 2];
        moved[ids[k]] += w * (Math.abs(d[3 * k]) + Math.abs(d[3 * k + 1]) + Math.abs(d[3 * k + 2]));
      }
    }
    // R = Ry(yaw) Rx(pitch) Rz(roll), as kagura.nodes.face.headpose, about the neck pivot
    const rad = Math.PI / 180, [yw, pt, rl] = (f.head || [0, 0, 0]).map((a) => a * rad);
    const cy = Math.cos(yw), sy = Math.sin(yw), cx = Math.cos(pt), sx = Math.sin(pt), cz = Math.cos(rl), sz = Math.sin(rl);
    const m = [cy * cz + sy * sx * sz, -cy * sz + sy * sx * cz, sy * cx,
               cx * sz, cx * cz, -sx,
               -sy * cz + cy * sx * sz, sy * sz + cy * sx * cz, cy * cx];
    const [px, py, pz] = R.pivot;
    for (let i = 0; i < n; i++) {
      const x = v[3 * i] - px, y = v[3 * i + 1] - py, z = v[3 * i + 2] - pz;
      v[3 * i] = m[0] * x + m[1] * y + m[2] * z + px;
      v[3 * i + 1] = m[3] * x + m[4] * y + m[5] * z + py;
      v[3 * i + 2] = m[6] * x + m[7] * y + m[8] * z + pz;
    }
    const s = Math.min(W, H) / 2 / 1150, ox = W / 2, oy = H / 2;
    const tri = R.tri, T = tri.length / 3;
    if (!R.order || R.order.length !== T) { R.order = new Int32Array(T); R.depth = new Float32Array(T); }
    for (let t = 0; t < T; t++) {
      R.order[t] = t;
      R.depth[t] = v[3 * tri[3 * t] + 2] + v[3 * tri[3 * t + 1] + 2] + v[3 * tri[3 * t + 2] + 2];
    }
    const order = Array.from(R.order).sort((a, b) => R.depth[a] - R.depth[b]);
    for (const t of order) {
      const a = 3 * tri[3 * t], b = 3 * tri[3 * t + 1], c = 3 * tri[3 * t + 2];
      const ux = v[b] - v[a], uy = v[b + 1] - v[a + 1], uz = v[b + 2] - v[a + 2];
      const wx = v[c] - v[a], wy = v[c + 1] - v[a + 1], wz = v[c + 2] - v[a + 2];
      const nx = uy * wz - uz * wy, ny = uz * wx - ux * wz, nz = ux * wy - uy * wx;
      // a key light from the upper left front; what the weights move is tinted, so the
      // mouth, eyes and brows read on a smooth head
      const len = Math.hypot(nx, ny, nz) || 1;
      const lit = 0.25 + 0.75 * Math.abs(-0.35 * nx + 0.45 * ny + 0.82 * nz) / len;
      const u = Math.min(1, (moved[a / 3] + moved[b / 3] + moved[c / 3]) / 3 / 40);
      const r = 232 + (214 - 232) * u, g = 184 + (70 - 184) * u, bl = 154 + (96 - 154) * u;
      ctx.fillStyle = `rgb(${Math.round(r * lit)},${Math.round(g * lit)},${Math.round(bl * lit)})`;
      ctx.beginPath();
      ctx.moveTo(ox + v[a] * s, oy - v[a + 1] * s);
      ctx.lineTo(ox + v[b] * s, oy - v[b + 1] * s);
      ctx.lineTo(ox + v[c] * s, oy - v[c + 1] * s);
      ctx.closePath(); ctx.fill();
    }
  }

  function drawBars(ctx, W, H, f) {
    const k = f.w.length, bw = W / Math.max(1, k);
    ctx.fillStyle = "#263044"; ctx.fillRect(0, H - 2, W, 2);
    ctx.fillStyle = "#ff7eb6";
    for (let i = 0; i < k; i++) {
      const h = (f.w[i] / 1000) * (H - 4);
      if (h > 0) ctx.fillRect(i * bw + 1, H - 2 - h, Math.max(1, bw - 2), h);
    }
  }

  F.draw = () => {
    if (!F.dirty || !F.meta || !F.face || !cv) return;
    F.dirty = false;
    const ctx = cv.getContext("2d"), [W, H] = sizeCanvas(), f = F.face;
    ctx.clearRect(0, 0, W, H);
    if (F.rig) drawRig(ctx, W, H, f); else drawBars(ctx, W, H, f);
    if (micLabel) {
      const t = f.mic === null || f.mic === undefined ? "" : f.mic ? "MIC" : "MIC OFF";
      if (micLabel.textContent !== t) micLabel.textContent = t;
      micLabel.classList.toggle("off", f.mic === false);
    }
    F.stats.drawn++;
  };
})();
