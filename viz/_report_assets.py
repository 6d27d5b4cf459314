"""The JavaScript inlined into every report's page (no network, no CDN); its CSS is ``_report_css``, and
the clip player's decoding and drawing, shared with the catalog browser, ``_player_assets``. The
table is drawn a page of rows at a time; a target's clips come from its clip file
(``clips/NNNNN.js``, which calls ``manaReportClips``), added as a ``<script>`` when the target
is shown.

Kept as Python strings rather than package data files so that the report works from an
installed package and a source tree alike, with nothing to configure.
"""

JS = r"""
"use strict";
(function () {
  const meta = JSON.parse(document.getElementById("mana-meta").textContent);
  const cols = meta.columns, rows = meta.rows, targets = meta.targets, skels = meta.skeletons;
  const examples = meta.examples || [], chsets = meta.channel_sets || [];
  const perFile = meta.per_file || 1, pageRows = meta.page_rows || 100;
  const COLOURS = meta.colours;
  const canvas = document.getElementById("view");
  const ctx = canvas.getContext("2d");
  const playBtn = document.getElementById("play"), scrub = document.getElementById("scrub");
  const clock = document.getElementById("clock"), realBox = document.getElementById("realtime");
  const title = document.getElementById("ptitle");
  const tbody = document.querySelector("#targets tbody"), thead = document.querySelector("#targets thead");
  const pairSel = document.getElementById("pair"), dofSel = document.getElementById("dof");
  const svg = document.getElementById("curves"), curveNote = document.getElementById("curvenote");
  const pwarn = document.getElementById("pwarn");
  const filterBox = document.getElementById("filter"), metricSel = document.getElementById("metric");
  const opSel = document.getElementById("op"), thrBox = document.getElementById("threshold");
  const onlyWarn = document.getElementById("onlywarn"), nshown = document.getElementById("nshown");
  const pager = document.getElementById("pager"), pageNo = document.getElementById("pageno");
  const prevBtn = document.getElementById("prev"), nextBtn = document.getElementById("next");

  // ---- table -------------------------------------------------------------------------
  // order: every row, sorted; passing: those the filters keep, of which the table shows one page.
  let order = rows.map((_, i) => i), passing = order, page = 0, sortCol = -1, sortDir = 1, selected = -1;
  const esc = ManaPlayer.esc;
  function fmt(v) {
    if (v === null || v === undefined) return "";
    if (typeof v === "number") return Number.isInteger(v) ? String(v) : String(Number(v.toPrecision(4)));
    if (typeof v === "boolean") return v ? "yes" : "no";
    return String(v);
  }
  // Clip ids (the target, B\u2032's id) are never broken over lines; other text may break at
  // spaces and after underscores (names, headings such as cleanup_max_joint_change).
  const isId = cols.map((c) => c === "target" || /(^|[ _])id$/i.test(c));
  const soft = (s) => esc(s).replace(/_/g, "_<wbr>");
  function cellClass(v, k, i) {
    if (typeof v === "number") return "num";
    if (cols[k] === "warnings") return "warncell";
    // The status says what the row is: failed (red), a result with a warning (amber), fine (plain).
    if (cols[k] === "status") return "st-" + (targets[i].state || "ok");
    return isId[k] ? "id" : "";
  }
  // ---- which columns are shown: all but the page's hidden ones at first; the chooser changes it
  const hidden = meta.hidden || [];
  const shown = cols.map((c) => !hidden.includes(c));
  const colMenu = document.getElementById("colmenu");
  cols.forEach((c, k) => {
    const label = document.createElement("label"), box = document.createElement("input");
    box.type = "checkbox"; box.checked = shown[k]; box.dataset.k = String(k);
    box.addEventListener("change", () => { shown[k] = box.checked; renderHead(); renderRows(); });
    label.append(box, " " + c);
    colMenu.append(label);
  });
  function renderHead() {
    const ths = cols.map((c, k) => shown[k] ? `<th data-k="${k}" scope="col">${soft(c)}</th>` : "").join("");
    thead.innerHTML = "<tr>" + ths + "</tr>";
    const th = thead.querySelector(`th[data-k="${sortCol}"]`);
    if (th) th.setAttribute("aria-sort", sortDir > 0 ? "ascending" : "descending");
  }
  renderHead();
  // ---- filters: words (every one in some cell: a tag, a name, a status) and one metric bound
  const numeric = cols.map((_, k) => rows.some((r) => typeof r[k] === "number"));
  metricSel.add(new Option("metric\u2026", ""));
  cols.forEach((c, k) => { if (numeric[k]) metricSel.add(new Option(c, String(k))); });
  const haystack = rows.map((r) => r.map(fmt).join("\u0001").toLowerCase());
  function passes(i) {
    if (onlyWarn.checked && !(targets[i].warn && targets[i].warn.length)) return false;
    const k = metricSel.value === "" ? -1 : Number(metricSel.value), thr = parseFloat(thrBox.value);
    if (k >= 0 && Number.isFinite(thr)) {
      const v = rows[i][k];
      if (typeof v !== "number" || (opSel.value === "ge" ? v < thr : v > thr)) return false;
    }
    for (const w of filterBox.value.toLowerCase().split(/\s+/)) if (w && !haystack[i].includes(w)) return false;
    return true;
  }
  function refilter() { passing = order.filter(passes); page = 0; renderRows(); }
  for (const el of [filterBox, metricSel, opSel, thrBox, onlyWarn]) el.addEventListener("input", refilter);
  prevBtn.addEventListener("click", () => { page--; renderRows(); });
  nextBtn.addEventListener("click", () => { page++; renderRows(); });
  function renderRows() {
    const pages = Math.max(1, Math.ceil(passing.length / pageRows));
    page = Math.min(Math.max(page, 0), pages - 1);
    const html = [], first = page * pageRows, end = Math.min(passing.length, first + pageRows);
    for (let n = first; n < end; n++) {
      const i = passing[n], r = rows[i];
      let tds = "";
      for (let k = 0; k < cols.length; k++) {
        if (!shown[k]) continue;
        const cls = cellClass(r[k], k, i);
        tds += `<td class="${cls}">${cls === "id" ? esc(fmt(r[k])) : soft(fmt(r[k]))}</td>`;
      }
      const cls = [i === selected ? "selected" : "", targets[i].warn && targets[i].warn.length ? "warned" : ""];
      html.push(`<tr data-i="${i}" class="${cls.join(" ").trim()}">${tds}</tr>`);
    }
    tbody.innerHTML = html.join("");
    nshown.textContent = `${passing.length} of ${rows.length} shown`;
    pager.hidden = pages < 2;
    pageNo.textContent = `rows ${passing.length ? first + 1 : 0}\u2013${end} \u00b7 page ${page + 1} of ${pages}`;
    prevBtn.disabled = page === 0;
    nextBtn.disabled = page >= pages - 1;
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
    renderHead();
    refilter();
  });
  tbody.addEventListener("click", (e) => {
    const tr = e.target.closest("tr");
    if (tr) show(Number(tr.dataset.i));
  });
  refilter();

  // ---- clip data: a target's clip file loaded, and its clips decoded, when it is shown -----
  const files = new Map(), waiting = new Map();
  window.manaReportClips = (k, list) => { const done = waiting.get(k); waiting.delete(k); if (done) done(list); };
  function clipFile(k) {
    if (!files.has(k)) {
      files.set(k, new Promise((resolve, reject) => {
        waiting.set(k, resolve);
        const s = document.createElement("script"), name = `clips/${String(k).padStart(5, "0")}.js`;
        s.src = name;
        s.onerror = () => {
          files.delete(k); waiting.delete(k);
          reject(new Error(`cannot load ${name} (the report is its folder: index.html and clips/)`));
        };
        s.onload = () => s.remove();  // its data is in the promise now
        document.head.append(s);
      }));
      if (files.size > 8) files.delete(files.keys().next().value);  // a few files' clips, not all
    }
    return files.get(k);
  }
  async function clipsOf(i) {
    const list = await clipFile(Math.floor(i / perFile));
    return list[i % perFile] || {};
  }
  const cache = new Map();
  async function loadCurves(cv) {
    // [lo float32 (C)][hi float32 (C)][uint8 (C, S)]: each channel's steps above lo,
    // differenced along time modulo 256.
    if (cache.has(cv.id)) return cache.get(cv.id);
    const buf = await ManaPlayer.inflate(cv.data), names = chsets[cv.channels], C = names.length, S = cv.samples;
    const lo = new Float32Array(buf, 0, C), hi = new Float32Array(buf, 4 * C, C);
    const q = new Uint8Array(buf, 8 * C, C * S);
    const index = new Map(names.map((n, k) => [n, k]));
    const out = {names, index, S, get(name) {
      const k = index.get(name);
      if (k === undefined) return null;
      const v = new Float32Array(S), span = (hi[k] - lo[k]) / cv.levels;
      let acc = 0;
      for (let s = 0; s < S; s++) { acc = (acc + q[k * S + s]) & 255; v[s] = lo[k] + acc * span; }
      return v;
    }};
    cache.set(cv.id, out);
    return out;
  }
  async function loadClip(cm) {
    if (cache.has(cm.id)) return cache.get(cm.id);
    const clip = await ManaPlayer.decodeClip(cm.data, cm, skels[cm.skeleton]);
    cache.set(cm.id, clip);
    if (cm.curves) clip.curves = await loadCurves(cm.curves);
    if (cache.size > 64) cache.delete(cache.keys().next().value);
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
  function drawView(c, x0, vw, vh) {
    ManaPlayer.drawView(ctx, c, frameOf(c), x0, vw, vh, {yaw, pitch, zoom}, COLOURS);
  }
  // Each view's caption is HTML above the canvas (not text drawn in it), so that it wraps in its
  // view's width instead of being cut at the view's edge.
  const caps = document.getElementById("caps");
  function buildCaps() {
    caps.replaceChildren(...views.map((c) => {
      const cap = document.createElement("div"), role = document.createElement("b");
      const name = document.createElement("span"), where = document.createElement("span");
      cap.className = "cap"; role.textContent = c.role; name.textContent = c.name; where.className = "where";
      cap.append(role, name, where);
      return cap;
    }));
  }
  function updateCaps() {
    views.forEach((c, k) => {
      const where = caps.children[k] && caps.children[k].querySelector(".where");
      if (where) where.textContent =
        `frame ${Math.round(frameOf(c) * c.step)} of ${c.source_frames} \u00b7 ${c.source_fps.toPrecision(3)} fps`;
    });
  }
  let note = "";  // why nothing is drawn: a clip file that cannot be loaded
  function draw() {
    const W = canvas.width, H = canvas.height;
    ctx.fillStyle = "#ffffff"; ctx.fillRect(0, 0, W, H);
    canvas.dataset.note = note;
    if (!views.length) {
      ctx.fillStyle = "#6b6b70"; ctx.font = "14px system-ui, sans-serif";
      ctx.fillText(selected < 0 ? "select a target" : note || "no motion to show for this target", 20, 30);
      return;
    }
    const vw = W / views.length;
    views.forEach((c, k) => drawView(c, k * vw, vw, H));
    updateCaps();
    ctx.strokeStyle = "#dcdce0"; ctx.lineWidth = 1;
    for (let k = 1; k < views.length; k++) {
      ctx.beginPath(); ctx.moveTo(k * vw + 0.5, 0); ctx.lineTo(k * vw + 0.5, H); ctx.stroke();
    }
    const t = views.map((c) => `${c.role} ${(frameOf(c) / c.fps).toFixed(2)} s`).join("  ");
    clock.textContent = (realBox.checked ? "" : `u = ${u.toFixed(3)}  `) + t;
    // For scripts and tests: which target is on the canvas, with how many views, at which frames.
    canvas.dataset.shown = `${selected}:${views.length}`;
    canvas.dataset.roles = views.map((c) => c.role).join(",");
    canvas.dataset.frames = views.map(frameOf).join(",");
    const cursor = document.getElementById("cursor");
    if (cursor) { const x = curveX(u); cursor.setAttribute("x1", x); cursor.setAttribute("x2", x); }
    if (window.manaFirstDraw === undefined) window.manaFirstDraw = performance.now();
  }
  function show(i) {
    // A target is shown with the example pair that counted most in its fit, if it says which,
    // and the menu of pairs gives each pair's weight for it.
    const t = targets[i] || {}, k = t.pair, w = t.weights;
    examples.forEach((e, j) => {
      const has = Array.isArray(w) && typeof w[j] === "number";
      pairSel.options[j].text = e.label + (has ? `  (weight ${w[j].toFixed(2)})` : "");
    });
    if (Number.isInteger(k) && k >= 0 && k < examples.length) pairSel.value = String(k);
    return select(i);
  }
  async function select(i) {
    selected = i;
    for (const tr of tbody.querySelectorAll("tr.selected")) tr.classList.remove("selected");
    const tr = tbody.querySelector(`tr[data-i="${i}"]`);
    if (tr) tr.classList.add("selected");
    const t = targets[i], my = ++ticket;
    title.textContent = t.title;
    pwarn.textContent = t.warn && t.warn.length ? "\u26A0 " + t.warn.join("; ") : "";
    let own;
    try {
      own = await clipsOf(i);
    } catch (e) {
      if (my !== ticket) return;
      views = []; note = e.message; caps.replaceChildren(); draw();
      return;
    }
    if (my !== ticket) return;  // another row was clicked meanwhile
    const parts = [], ex = examples[Number(pairSel.value) || 0];
    const role = (cm, r) => loadClip(cm).then((c) => Object.assign({}, c, {role: r}));
    if (ex && ex.a) parts.push(role(ex.a, "A"));
    if (ex && ex.ap) parts.push(role(ex.ap, "A\u2032"));
    if (own.b) parts.push(role(own.b, "B"));
    if (own.bp) parts.push(role(own.bp, "B\u2032"));
    const got = await Promise.all(parts);
    if (my !== ticket) return;
    note = "";
    views = got;
    buildCaps();
    const b = views.find((c) => c.role === "B") || views[0];
    if (b) yaw = b.yaw;
    fillDofs();
    draw();
  }
  examples.forEach((e, k) => pairSel.add(new Option(e.label, String(k))));
  if (examples.length < 2) document.getElementById("pairpick").hidden = true;
  pairSel.addEventListener("change", () => { if (selected >= 0) select(selected); });

  // ---- DOF curves (the paper's Fig. 4): one channel of every view over normalised time ------
  const STYLE = {"A": ["#8c8c8c", "6 4"], "A\u2032": ["#222222", ""], "B": ["#1f5fbf", "6 4"],
                 "B\u2032": ["#d0452b", ""]};
  const CW = 1320, CH = 230, ML = 64, MR = 90, MT = 12, MB = 26;
  function curveX(t) { return (ML + t * (CW - ML - MR)).toFixed(1); }
  function fillDofs() {
    const withCurves = views.filter((c) => c.curves);
    const keep = dofSel.value;
    const first = views.find((c) => c.role === "B" && c.curves) || withCurves[0];
    const names = first ? first.curves.names : [];
    const key = names.join("\u0001");
    if (dofSel.dataset.key !== key) {
      dofSel.replaceChildren(...names.map((n) => new Option(n, n)));
      dofSel.dataset.key = key;
    }
    if (names.includes(keep)) dofSel.value = keep;
    else if (names.length) dofSel.value = biggestChange(names);
    drawCurves();
  }
  function biggestChange(names) {
    // The rotation channel B' changes most from B: where the style shows.
    const b = views.find((c) => c.role === "B" && c.curves), bp = views.find((c) => c.role === "B\u2032" && c.curves);
    if (!b || !bp) return names.find((n) => n.endsWith("rotation")) || names[0];
    let best = names[0], most = -1;
    for (const n of names) {
      if (!n.endsWith("rotation")) continue;
      const x = b.curves.get(n), y = bp.curves.get(n);
      if (!x || !y) continue;
      let d = 0;
      for (let s = 0; s < x.length; s++) d += Math.abs(x[s] - y[s]);
      if (d > most) { most = d; best = n; }
    }
    return best;
  }
  function drawCurves() {
    const name = dofSel.value, lines = [];
    for (const c of views) {
      const v = c.curves && name ? c.curves.get(name) : null;
      if (v) lines.push([c.role, v]);
    }
    if (!lines.length) {
      svg.innerHTML = `<text x="20" y="30" fill="#6b6b70">no channel curves for this target</text>`;
      curveNote.textContent = "";
      return;
    }
    let lo = Infinity, hi = -Infinity;
    for (const [, v] of lines) for (const x of v) { if (x < lo) lo = x; if (x > hi) hi = x; }
    if (!(hi > lo)) { lo -= 1; hi += 1; }
    const y = (x) => (MT + (hi - x) / (hi - lo) * (CH - MT - MB)).toFixed(1);
    const unit = name.endsWith("rotation") ? "\u00b0" : " units";
    const label = (x, yy, text, end) =>
      `<text x="${x}" y="${yy}" font-size="11" fill="#6b6b70"${end ? ' text-anchor="end"' : ""}>${text}</text>`;
    let out = `<line x1="${ML}" y1="${CH - MB}" x2="${CW - MR}" y2="${CH - MB}" stroke="#bbb"/>`;
    out += `<line x1="${ML}" y1="${MT}" x2="${ML}" y2="${CH - MB}" stroke="#bbb"/>`;
    out += label(ML - 6, MT + 10, hi.toFixed(1) + unit, true) + label(ML - 6, CH - MB, lo.toFixed(1) + unit, true);
    out += label(ML, CH - 8, "0", false) + label(CW - MR, CH - 8, "normalised time 1", true);
    lines.forEach(([r, v], n) => {
      const [col, dash] = STYLE[r];
      let d = "";
      for (let s = 0; s < v.length; s++) d += (s ? "L" : "M") + curveX(s / (v.length - 1)) + " " + y(v[s]);
      out += `<path class="curve" data-role="${r}" d="${d}" fill="none" stroke="${col}" stroke-width="1.8"` +
             (dash ? ` stroke-dasharray="${dash}"` : "") + "/>";
      const ly = MT + 14 + 18 * n;
      out += `<line x1="${CW - MR + 10}" y1="${ly - 4}" x2="${CW - MR + 36}" y2="${ly - 4}" stroke="${col}"` +
             ` stroke-width="1.8"` + (dash ? ` stroke-dasharray="${dash}"` : "") + "/>" +
             `<text x="${CW - MR + 42}" y="${ly}" font-size="12">${r}</text>`;
    });
    const x = curveX(u);
    out += `<line id="cursor" x1="${x}" y1="${MT}" x2="${x}" y2="${CH - MB}" stroke="#999" stroke-width="1"/>`;
    svg.innerHTML = out;
    const missing = views.filter((c) => !c.curves || !c.curves.index.has(name)).map((c) => c.role);
    curveNote.textContent = (name.endsWith("rotation") ? "degrees, unwrapped" : "skeleton units") +
      (missing.length ? ` · no such channel in ${missing.join(", ")}` : "");
  }
  dofSel.addEventListener("change", drawCurves);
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
  const start = () => { if (order.length) show(order[0]); };
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", start); else start();
})();
"""
