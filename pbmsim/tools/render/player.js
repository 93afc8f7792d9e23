"use strict";
// The pbmsim run player: draws the frames embedded in #data on a canvas.
(function () {
  const data = JSON.parse(document.getElementById("data").textContent);
  function unpack(text) {  // base64 of float32 rows → [[x, y(, z)], …]
    const bytes = Uint8Array.from(atob(text), c => c.charCodeAt(0));
    const values = new Float32Array(bytes.buffer), rows = [];
    for (let k = 0; k < values.length; k += data.dim) rows.push(Array.from(values.subarray(k, k + data.dim)));
    return rows;
  }
  for (const f of data.frames) { f.x = unpack(f.x); f.v = unpack(f.v); }
  const view = document.getElementById("view"), energy = document.getElementById("energy");
  const g = view.getContext("2d"), e = energy.getContext("2d");
  const slider = document.getElementById("slider"), clock = document.getElementById("clock");
  const play = document.getElementById("play"), speed = document.getElementById("speed");
  const hover = document.getElementById("hover");
  let frame = 0, playing = false, yaw = 0.6, pitch = 0.45, zoom = 1, last = null;

  function project(p) {  // view coordinates of a position [m]
    const x = p[0], y = p[1], z = data.dim === 3 ? p[2] : 0;
    if (data.dim === 2) return [x, y];
    const cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
    const u = cy * x - sy * z, w = sy * x + cy * z;
    return [u, cp * y - sp * w];
  }
  function box() {
    let lo = [Infinity, Infinity], hi = [-Infinity, -Infinity];
    for (const f of data.frames) for (const p of f.x) {
      const q = project(p);
      for (let k = 0; k < 2; k++) { lo[k] = Math.min(lo[k], q[k]); hi[k] = Math.max(hi[k], q[k]); }
    }
    const span = Math.max(hi[0] - lo[0], hi[1] - lo[1], 1e-9);
    return { cx: (lo[0] + hi[0]) / 2, cy: (lo[1] + hi[1]) / 2, s: 0.9 * Math.min(view.width, view.height) / span };
  }
  function pixels(p, b) {
    const q = project(p);
    return [view.width / 2 + (q[0] - b.cx) * b.s * zoom, view.height / 2 - (q[1] - b.cy) * b.s * zoom];
  }
  function colour(strain) {
    const s = Math.max(-1, Math.min(1, strain / 0.1)), t = Math.abs(s), to = s > 0 ? [220, 40, 40] : [40, 90, 220];
    return "rgb(" + [0, 1, 2].map(k => Math.round(120 + t * (to[k] - 120))).join(",") + ")";
  }
  function screenPositions(k) { const b = box(); return data.frames[k].x.map(p => pixels(p, b)); }
  function draw() {
    const f = data.frames[frame], top = data.topologies[f.topology], b = box();
    g.clearRect(0, 0, view.width, view.height);
    const xy = f.x.map(p => pixels(p, b));
    g.strokeStyle = "rgb(150,150,150)"; g.lineWidth = 4;
    for (const [point, normal] of top.walls) {  // a plane as the line where it crosses the view
      const m = project(normal), len = Math.hypot(m[0], m[1]);
      if (len < 0.3) continue;  // seen face-on
      const q = project(point), reach = 4 * Math.max(view.width, view.height) / (b.s * zoom);
      const along = [-m[1] / len * reach, m[0] / len * reach];
      const ends = [[q[0] - along[0], q[1] - along[1]], [q[0] + along[0], q[1] + along[1]]].map(
        e => [view.width / 2 + (e[0] - b.cx) * b.s * zoom, view.height / 2 - (e[1] - b.cy) * b.s * zoom]);
      g.beginPath(); g.moveTo(...ends[0]); g.lineTo(...ends[1]); g.stroke();
    }
    g.lineWidth = 1.5;
    for (let s = 0; s < top.a.length; s++) {
      const pa = f.x[top.a[s]], pb = f.x[top.b[s]], r = top.rest[s];
      const l = Math.hypot(...pa.map((c, k) => c - pb[k]));
      g.strokeStyle = r > 0 ? colour((l - r) / r) : "rgb(120,120,120)";
      g.beginPath(); g.moveTo(...xy[top.a[s]]); g.lineTo(...xy[top.b[s]]); g.stroke();
    }
    g.fillStyle = "#1e1e1e";
    for (const [u, w] of xy) { g.beginPath(); g.arc(u, w, 3, 0, 2 * Math.PI); g.fill(); }
    g.strokeStyle = "green";
    for (const [row, target] of f.mouse) {
      const t = pixels(target, b); g.beginPath(); g.moveTo(...xy[row]); g.lineTo(...t); g.stroke();
    }
    g.fillStyle = "#222"; g.fillText(data.scene, 8, 14); g.fillText("t = " + f.t.toFixed(3) + " s", view.width - 90, 14);
    clock.textContent = "t = " + f.t.toFixed(3) + " s";
    slider.value = frame;
    drawEnergy(f.t);
  }
  function drawEnergy(t) {
    const en = data.energy, values = en.total.concat(en.kinetic).filter(v => v !== null);
    e.clearRect(0, 0, energy.width, energy.height);
    e.fillStyle = "#222"; e.fillText("energy [J]: total (black), kinetic (blue)", 8, 14);
    if (!values.length) return;
    const lo = Math.min(...values), hi = Math.max(...values), t0 = en.t[0], t1 = en.t[en.t.length - 1] || 1;
    const px = tt => 10 + (energy.width - 20) * (tt - t0) / ((t1 - t0) || 1);
    const py = v => energy.height - 10 - (energy.height - 40) * (v - lo) / ((hi - lo) || 1);
    for (const [key, ink] of [["total", "#111"], ["kinetic", "#36c"]]) {
      e.strokeStyle = ink; e.beginPath(); let started = false;
      en[key].forEach((v, k) => { if (v === null) return; started ? e.lineTo(px(en.t[k]), py(v)) : e.moveTo(px(en.t[k]), py(v)); started = true; });
      e.stroke();
    }
    e.strokeStyle = "#c33"; e.beginPath(); e.moveTo(px(t), 20); e.lineTo(px(t), energy.height); e.stroke();
  }
  function setFrame(k) { frame = Math.max(0, Math.min(data.frames.length - 1, k | 0)); draw(); }
  function tick(now) {
    if (!playing) return;
    if (last !== null) {
      const step = (now - last) / 1000 * data.fps * parseFloat(speed.value);
      if (step >= 1) { last = now; setFrame(frame + 1 >= data.frames.length ? 0 : frame + Math.floor(step)); }
    } else last = now;
    requestAnimationFrame(tick);
  }
  play.onclick = () => { playing = !playing; play.textContent = playing ? "Pause" : "Play"; last = null; if (playing) requestAnimationFrame(tick); };
  slider.oninput = () => setFrame(parseInt(slider.value, 10));
  let dragging = null;
  view.onmousedown = ev => { dragging = [ev.clientX, ev.clientY]; };
  window.onmouseup = () => { dragging = null; };
  view.onmousemove = ev => {
    if (dragging && data.dim === 3) {
      yaw += (ev.clientX - dragging[0]) / 150; pitch += (ev.clientY - dragging[1]) / 150;
      dragging = [ev.clientX, ev.clientY]; draw(); return;
    }
    const r = view.getBoundingClientRect(), u = ev.clientX - r.left, w = ev.clientY - r.top, f = data.frames[frame];
    let best = -1, dist = 64;
    screenPositions(frame).forEach(([a, b], k) => { const d = (a - u) ** 2 + (b - w) ** 2; if (d < dist) { dist = d; best = k; } });
    hover.textContent = best < 0 ? "" : data.names[best] + ": x = [" + f.x[best].map(c => c.toPrecision(6)).join(", ") + "] m, v = [" + f.v[best].map(c => c.toPrecision(6)).join(", ") + "] m/s";
  };
  view.onwheel = ev => { ev.preventDefault(); zoom *= ev.deltaY < 0 ? 1.1 : 1 / 1.1; draw(); };
  window.pbmsim = { data, setFrame, screenPositions, get frame() { return frame; } };
  setFrame(0);
})();
