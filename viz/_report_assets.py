"""The CSS and JavaScript inlined into every HTML report (no network, no CDN).

Kept as Python strings rather than package data files so that the report works from an
installed package and a source tree alike, with nothing to configure.
"""

CSS = r"""
:root { --fg:#1d1d1f; --muted:#6b6b70; --line:#dcdce0; --bg:#fafafa; --sel:#fff3c4; --ok:#1b7837; --bad:#b2182b; }
* { box-sizing: border-box; }
body { margin: 0; font: 14px/1.45 system-ui, -apple-system, "Segoe UI", "DejaVu Sans", sans-serif; color: var(--fg);
       background: var(--bg); }
header, section { max-width: 1200px; margin: 0 auto; padding: 10px 18px; }
h1 { font-size: 20px; margin: 10px 0 2px; }
h2 { font-size: 15px; margin: 14px 0 6px; }
.sub { color: var(--muted); margin: 0; }
table.kv { border-collapse: collapse; font-size: 13px; }
table.kv td { border-bottom: 1px solid var(--line); padding: 3px 12px 3px 0; vertical-align: top; }
table.kv td:first-child { color: var(--muted); white-space: nowrap; }
code, pre { font: 12px/1.4 ui-monospace, "DejaVu Sans Mono", monospace; }
pre { background: #fff; border: 1px solid var(--line); padding: 8px; overflow: auto; max-height: 260px; }
ul.examples { margin: 0; padding-left: 18px; }
#view { width: 100%; height: auto; background: #fff; border: 1px solid var(--line); cursor: grab; display: block;
        touch-action: none; }
#view.dragging { cursor: grabbing; }
.controls { display: flex; gap: 10px; align-items: center; margin-top: 6px; flex-wrap: wrap; }
.controls input[type=range] { flex: 1; min-width: 200px; }
button { font: inherit; padding: 3px 12px; border: 1px solid #b8b8be; border-radius: 4px; background: #fff;
         cursor: pointer; }
button:hover { background: #f0f0f3; }
#ptitle { font-weight: 600; }
#clock { font-variant-numeric: tabular-nums; color: var(--muted); min-width: 16ch; }
.hint { color: var(--muted); font-size: 12px; }
.tablewrap { max-height: 60vh; overflow: auto; border: 1px solid var(--line); background: #fff; }
table#targets { border-collapse: collapse; width: 100%; font-size: 13px; }
#targets th { position: sticky; top: 0; background: #f0f0f3; text-align: left; padding: 5px 8px; cursor: pointer;
              user-select: none; white-space: nowrap; border-bottom: 1px solid var(--line); }
#targets th[aria-sort=ascending]::after { content: " \25B2"; font-size: 10px; }
#targets th[aria-sort=descending]::after { content: " \25BC"; font-size: 10px; }
#targets td { padding: 3px 8px; border-bottom: 1px solid #eee; white-space: nowrap; max-width: 36ch;
              overflow: hidden; text-overflow: ellipsis; }
#targets td.num { text-align: right; font-variant-numeric: tabular-nums; }
#targets tbody tr { cursor: pointer; }
#targets tbody tr:hover { background: #f6f6f8; }
#targets tbody tr.selected { background: var(--sel); }
td.ok { color: var(--ok); } td.bad { color: var(--bad); }
"""

JS = r"""
"use strict";
(function () {
  const meta = JSON.parse(document.getElementById("mana-meta").textContent);
  const cols = meta.columns, rows = meta.rows, targets = meta.targets, skels = meta.skeletons;
  const COLOURS = meta.colours;
  const canvas = document.getElementById("view");
  const ctx = canvas.getContext("2d");
  const playBtn = document.getElementById("play"), scrub = document.getElementById("scrub");
  const clock = document.getElementById("clock"), realBox = document.getElementById("realtime");
  const title = document.getElementById("ptitle");
  const tbody = document.querySelector("#targets tbody"), thead = document.querySelector("#targets thead");

  // ---- table -------------------------------------------------------------------------
  let order = rows.map((_, i) => i), sortCol = -1, sortDir = 1, selected = -1;
  const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;"}[c]));
  function fmt(v) {
    if (v === null || v === undefined) return "";
    if (typeof v === "number") return Number.isInteger(v) ? String(v) : String(Number(v.toPrecision(4)));
    if (typeof v === "boolean") return v ? "yes" : "no";
    return String(v);
  }
  function cellClass(v, name) {
    if (typeof v === "number") return "num";
    if (name === "status" && typeof v === "string") return v === "ok" ? "ok" : "bad";
    return "";
  }
  thead.innerHTML = "<tr>" + cols.map((c, k) => `<th data-k="${k}" scope="col">${esc(c)}</th>`).join("") + "</tr>";
  function renderRows() {
    const html = new Array(order.length);
    for (let n = 0; n < order.length; n++) {
      const i = order[n], r = rows[i];
      let tds = "";
      for (let k = 0; k < cols.length; k++) {
        const text = esc(fmt(r[k]));
        // Long cells (a failure's message) are cut to the column; the tooltip has all of it.
        const tip = text.length > 36 ? ` title="${text}"` : "";
        tds += `<td class="${cellClass(r[k], cols[k])}"${tip}>${text}</td>`;
      }
      html[n] = `<tr data-i="${i}"${i === selected ? ' class="selected"' : ""}>${tds}</tr>`;
    }
    tbody.innerHTML = html.join("");
  }
  function compare(a, b) {
    const x = rows[a][sortCol], y = rows[b][sortCol];
    const xn = x === null || x === undefined || x === "", yn = y === null || y === undefined || y === "";
    if (xn || yn) return xn === yn ? a - b : xn ? 1 : -1;  // empty cells last, either way
    let c;
    if (typeof x === "number" && typeof y === "number") c = x - y;
    else c = String(x).localeCompare(String(y), undefined, {numeric: true});
    return c === 0 ? a - b : c * sortDir;
  }
  thead.addEventListener("click", (e) => {
    const th = e.target.closest("th");
    if (!th) return;
    const k = Number(th.dataset.k);
    sortDir = k === sortCol ? -sortDir : 1;
    sortCol = k;
    order.sort(compare);
    for (const h of thead.querySelectorAll("th")) h.removeAttribute("aria-sort");
    th.setAttribute("aria-sort", sortDir > 0 ? "ascending" : "descending");
    renderRows();
  });
  tbody.addEventListener("click", (e) => {
    const tr = e.target.closest("tr");
    if (tr) select(Number(tr.dataset.i));
  });
  renderRows();

  // ---- clip data: decoded only when a target is shown -----------------------------------
  const cache = new Map();
  async function loadClip(cm) {
    if (cache.has(cm.id)) return cache.get(cm.id);
    const text = document.getElementById(cm.id).textContent.trim();
    const bin = atob(text), bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
    const q = new Int16Array(await new Response(stream).arrayBuffer());
    const stride = cm.points * 3;
    // Frame-to-frame differences (int16, wrapping) back to values; Int16Array stores wrap too.
    for (let i = stride; i < q.length; i++) q[i] = q[i] + q[i - stride];
    const pos = new Float32Array(q.length);
    for (let i = 0; i < q.length; i++) pos[i] = q[i] * cm.quantum + cm.origin[i % 3];
    const clip = Object.assign({pos: pos}, cm, {skel: skels[cm.skeleton]});
    cache.set(cm.id, clip);
    if (cache.size > 32) cache.delete(cache.keys().next().value);
    return clip;
  }

  // ---- player -------------------------------------------------------------------------
  let views = [], u = 0, playing = false, last = 0, yaw = 0, pitch = 0.28, zoom = 1, ticket = 0;
  function duration(c) { return (c.frames - 1) / c.fps; }
  function frameOf(c) {
    if (realBox.checked) {
      const tmax = Math.max(...views.map(duration));
      return Math.min(c.frames - 1, Math.round(u * tmax * c.fps));
    }
    return Math.round(u * (c.frames - 1));
  }
  function camera(target, h) {
    const dist = 2.7 * h / zoom, cp = Math.cos(pitch);
    const w = [cp * Math.sin(yaw), Math.sin(pitch), cp * Math.cos(yaw)];
    const eye = [target[0] + dist * w[0], target[1] + dist * w[1], target[2] + dist * w[2]];
    let r = [w[2], 0, -w[0]];  // up × w
    const rl = Math.hypot(r[0], r[2]) || 1;
    r = [r[0] / rl, 0, r[2] / rl];
    const up = [w[1] * r[2] - w[2] * r[1], w[2] * r[0] - w[0] * r[2], w[0] * r[1] - w[1] * r[0]];
    return {eye, w, r, up};
  }
  function drawView(c, x0, vw, vh, label) {
    const f = frameOf(c), P = c.points, base = f * P * 3, pos = c.pos, h = c.height;
    const ri = base + c.root * 3;
    const target = [pos[ri], c.floor + 0.45 * h, pos[ri + 2]];
    const cam = camera(target, h);
    const focal = 0.5 * vh / Math.tan(0.3);
    const cx = x0 + vw / 2, cy = vh / 2, near = 0.05 * h;
    function proj(x, y, z) {
      const dx = x - cam.eye[0], dy = y - cam.eye[1], dz = z - cam.eye[2];
      const zc = -(dx * cam.w[0] + dy * cam.w[1] + dz * cam.w[2]);
      const xc = dx * cam.r[0] + dy * cam.r[1] + dz * cam.r[2];
      const yc = dx * cam.up[0] + dy * cam.up[1] + dz * cam.up[2];
      return [cx + focal * xc / zc, cy - focal * yc / zc, zc];
    }
    ctx.save();
    ctx.beginPath(); ctx.rect(x0, 0, vw, vh); ctx.clip();
    // Floor grid, fixed in the world: it scrolls under a travelling figure.
    const g = 0.5 * h, n = 6, gx = Math.round(target[0] / g) * g, gz = Math.round(target[2] / g) * g;
    ctx.strokeStyle = "#d9d9de"; ctx.lineWidth = 1;
    ctx.beginPath();
    for (let k = -n; k <= n; k++) {
      const lines = [[[gx + k * g, gz - n * g], [gx + k * g, gz + n * g]],
                     [[gx - n * g, gz + k * g], [gx + n * g, gz + k * g]]];
      for (const [a, b] of lines) {
        const p = proj(a[0], c.floor, a[1]), q = proj(b[0], c.floor, b[1]);
        if (p[2] > near && q[2] > near) { ctx.moveTo(p[0], p[1]); ctx.lineTo(q[0], q[1]); }
      }
    }
    ctx.stroke();
    const sp = new Array(P), fp = new Array(P);
    for (let i = 0; i < P; i++) {
      const o = base + i * 3;
      sp[i] = proj(pos[o], pos[o + 1], pos[o + 2]);
      fp[i] = proj(pos[o], c.floor, pos[o + 2]);
    }
    const par = c.skel.parents, side = c.skel.sides;
    // Shadow on the floor: where the figure is over the ground.
    ctx.strokeStyle = "rgba(0,0,0,0.13)"; ctx.lineWidth = Math.max(3, vh / 70); ctx.lineCap = "round";
    ctx.beginPath();
    for (let i = 0; i < P; i++) {
      const p = par[i];
      if (p < 0 || fp[i][2] <= near || fp[p][2] <= near) continue;
      ctx.moveTo(fp[i][0], fp[i][1]); ctx.lineTo(fp[p][0], fp[p][1]);
    }
    ctx.stroke();
    // Bones far to near, so the near limbs cover the far ones.
    const bones = [];
    for (let i = 0; i < P; i++) if (par[i] >= 0) bones.push(i);
    bones.sort((a, b) => (sp[b][2] + sp[par[b]][2]) - (sp[a][2] + sp[par[a]][2]));
    ctx.lineWidth = Math.max(2, vh / 130);
    for (const i of bones) {
      const a = sp[i], b = sp[par[i]];
      if (a[2] <= near || b[2] <= near) continue;
      ctx.strokeStyle = COLOURS[side[i]];
      ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
    }
    for (let i = 0; i < P; i++) {
      if (sp[i][2] <= near) continue;
      ctx.fillStyle = COLOURS[side[i]];
      ctx.beginPath(); ctx.arc(sp[i][0], sp[i][1], Math.max(2, vh / 160), 0, 2 * Math.PI); ctx.fill();
    }
    ctx.fillStyle = "#1d1d1f"; ctx.font = "600 13px system-ui, sans-serif";
    ctx.fillText(label, x0 + 10, 20);
    ctx.fillStyle = "#6b6b70"; ctx.font = "12px system-ui, sans-serif";
    const where = `frame ${Math.round(f * c.step)} of ${c.source_frames}  ·  ${c.source_fps.toPrecision(3)} fps`;
    ctx.fillText(`${c.name}  ·  ${where}`, x0 + 10, 37);
    ctx.restore();
  }
  function draw() {
    const W = canvas.width, H = canvas.height;
    ctx.fillStyle = "#ffffff"; ctx.fillRect(0, 0, W, H);
    if (!views.length) {
      ctx.fillStyle = "#6b6b70"; ctx.font = "14px system-ui, sans-serif";
      ctx.fillText(selected < 0 ? "select a target" : "no motion to show for this target", 20, 30);
      return;
    }
    const vw = W / views.length;
    views.forEach((c, k) => drawView(c, k * vw, vw, H, c.role));
    ctx.strokeStyle = "#dcdce0"; ctx.lineWidth = 1;
    for (let k = 1; k < views.length; k++) {
      ctx.beginPath(); ctx.moveTo(k * vw + 0.5, 0); ctx.lineTo(k * vw + 0.5, H); ctx.stroke();
    }
    const t = views.map((c) => `${c.role} ${(frameOf(c) / c.fps).toFixed(2)} s`).join("  ");
    clock.textContent = (realBox.checked ? "" : `u = ${u.toFixed(3)}  `) + t;
    // For scripts and tests: which target is on the canvas, with how many views.
    canvas.dataset.shown = `${selected}:${views.length}`;
    if (window.manaFirstDraw === undefined) window.manaFirstDraw = performance.now();
  }
  async function select(i) {
    selected = i;
    for (const tr of tbody.querySelectorAll("tr.selected")) tr.classList.remove("selected");
    const tr = tbody.querySelector(`tr[data-i="${i}"]`);
    if (tr) tr.classList.add("selected");
    const t = targets[i], my = ++ticket;
    title.textContent = t.title;
    const parts = [];
    if (t.b) parts.push(loadClip(t.b).then((c) => Object.assign({}, c, {role: "B"})));
    if (t.bp) parts.push(loadClip(t.bp).then((c) => Object.assign({}, c, {role: "B\u2032"})));
    const got = await Promise.all(parts);
    if (my !== ticket) return;  // another row was clicked meanwhile
    views = got;
    if (views.length) yaw = views[0].yaw;
    draw();
  }
  function tick(now) {
    if (!playing) return;
    const tmax = Math.max(...views.map(duration), 1e-3);
    u += (now - last) / 1000 / tmax;
    last = now;
    if (u > 1) u -= Math.floor(u);
    scrub.value = String(Math.round(u * 1000));
    draw();
    requestAnimationFrame(tick);
  }
  playBtn.addEventListener("click", () => {
    playing = !playing;
    playBtn.textContent = playing ? "Pause" : "Play";
    if (playing) { last = performance.now(); requestAnimationFrame(tick); }
  });
  scrub.addEventListener("input", () => { u = Number(scrub.value) / 1000; draw(); });
  realBox.addEventListener("change", draw);
  document.getElementById("resetview").addEventListener("click", () => {
    pitch = 0.28; zoom = 1; if (views.length) yaw = views[0].yaw; draw();
  });
  let drag = null;
  canvas.addEventListener("pointerdown", (e) => {
    drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); canvas.classList.add("dragging");
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    yaw -= (e.clientX - drag[0]) * 0.01;
    pitch = Math.min(1.45, Math.max(-0.15, pitch + (e.clientY - drag[1]) * 0.01));
    drag = [e.clientX, e.clientY];
    draw();
  });
  const stop = () => { drag = null; canvas.classList.remove("dragging"); };
  canvas.addEventListener("pointerup", stop);
  canvas.addEventListener("pointercancel", stop);
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    zoom = Math.min(4, Math.max(0.4, zoom * Math.exp(-e.deltaY * 0.001)));
    draw();
  }, {passive: false});
  draw();
  const start = () => { if (order.length) select(order[0]); };
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", start); else start();
})();
"""
