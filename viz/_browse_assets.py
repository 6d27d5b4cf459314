"""The catalog browser's script and the few styles it adds to the report's (``_report_css``).

Why it stays fast at 100,000 clips: the index is columnar (``viz.browse.browse_index``), a
filter is one pass over typed codes and numbers into an array of matching rows, and only one
page of those rows is ever in the DOM. Every text that came from the catalog (names, tags,
ids) goes through the report's ``esc`` or ``textContent``, never into markup as it is.
"""

BROWSE_CSS = r"""
#results .tablewrap { max-height: 52vh; }
#targets td { max-width: 36ch; }
#targets td.name { white-space: nowrap; overflow: hidden; text-overflow: ellipsis; max-width: 24ch; }
#targets td.list { overflow-wrap: anywhere; min-width: 24ch; }  /* tags wrap at spaces, not per letter */
#filters input[type=search] { min-width: 10ch; }
#clip { align-items: start; }
#detail { min-width: 0; overflow-wrap: anywhere; font-size: 13px; }
#detail h2 { font-size: 16px; margin: 8px 0 4px; }
#detail dl { display: grid; grid-template-columns: max-content minmax(0, 1fr); gap: 1px 12px; margin: 0; }
#detail dt { color: var(--muted); }
#detail dd { margin: 0; }
#detail ul { margin: 2px 0 6px; padding-left: 18px; }
.chip { display: inline-block; border: 1px solid #c8c8ce; border-radius: 9px; padding: 0 7px; margin: 1px 2px;
        font-size: 12px; background: #fff; }
.chip.sugg { border-style: dashed; color: var(--muted); }
#player { min-width: 0; }
"""

BROWSE_JS = r"""
"use strict";
(function () {
  const ix = JSON.parse(document.getElementById("mana-index").textContent);
  const N = ix.n, PAGE = ix.page_rows, esc = ManaPlayer.esc;
  const cols = ix.columns, col = Object.fromEntries(cols.map((c) => [c.name, c]));
  const ids = col.clip_id.values;
  const tcols = cols.filter((c) => c.table !== false);  // the rest: in the clip's panel only
  const $ = (id) => document.getElementById(id);
  const thead = document.querySelector("#targets thead"), tbody = document.querySelector("#targets tbody");
  const tagBox = $("tagfilter"), nameBox = $("namefilter"), rangeCol = $("rangecol");
  const minBox = $("rangemin"), maxBox = $("rangemax"), nshown = $("nshown"), pageNo = $("pageno");
  const LONG = 120;  // characters of a value the table shows; the clip's panel shows more
  const short = (s, n) => s.length > n ? s.slice(0, n) + "\u2026" : s;

  function value(c, i) {
    if (c.type === "cat") return c.codes[i] < 0 ? null : c.levels[c.codes[i]];
    if (c.type === "list") {
      if (!c.offsets) return [];  // a column the index does not have (yet): empty everywhere
      const out = [];
      for (let k = c.offsets[i]; k < c.offsets[i + 1]; k++) out.push(c.vocab[c.codes[k]]);
      return out;
    }
    return c.values[i];
  }
  function fmt(c, v) {
    if (v === null || v === undefined) return "";
    if (c.type === "list") return v.join(c.name === "warnings" ? "; " : " ");
    if (typeof v === "number") return Number.isInteger(v) ? String(v) : String(Number(v.toPrecision(4)));
    return String(v);
  }
  const nameOf = (i) => (col.name && col.name.values[i]) || ids[i];

  // ---- filters: every tag given, a name substring, one column's [min, max] -----------------
  const tagCode = new Map(col.tags.vocab.map((t, k) => [t, k]));
  $("tagvocab").replaceChildren(...col.tags.vocab.slice(0, 2000).map((t) => new Option(short(t, LONG))));
  rangeCol.add(new Option("column\u2026", ""));
  for (const c of cols) if (c.type === "num") rangeCol.add(new Option(c.name, c.name));
  let lowNames = null;  // lower-cased names, made on the first name filter
  function matching() {
    const want = tagBox.value.split(/\s+/).filter(Boolean).map((t) => tagCode.has(t) ? tagCode.get(t) : -1);
    const text = nameBox.value.trim().toLowerCase();
    const rc = rangeCol.value ? col[rangeCol.value] : null;
    const lo = parseFloat(minBox.value), hi = parseFloat(maxBox.value);
    const useLo = rc && Number.isFinite(lo), useHi = rc && Number.isFinite(hi);
    if (text && !lowNames) lowNames = Array.from({length: N}, (_, i) => (nameOf(i) + " " + ids[i]).toLowerCase());
    const T = col.tags, out = new Int32Array(N);
    let m = 0;
    for (let n = 0; n < N; n++) {
      const i = order ? order[n] : n;
      if (want.length) {
        let all = true;
        for (const w of want) {
          let hit = false;
          for (let k = T.offsets[i]; k < T.offsets[i + 1]; k++) if (T.codes[k] === w) { hit = true; break; }
          if (!hit) { all = false; break; }
        }
        if (!all) continue;
      }
      if (useLo || useHi) {
        const v = rc.values[i];
        if (v === null || (useLo && v < lo) || (useHi && v > hi)) continue;
      }
      if (text && !lowNames[i].includes(text)) continue;
      out[m++] = i;
    }
    return out.subarray(0, m);
  }

  // ---- the table: one page of the matching rows ------------------------------------------
  let order = null, sortCol = "", sortDir = 1, rows = new Int32Array(0), page = 0, opened = -1;
  function renderHead() {
    thead.innerHTML = "<tr>" + tcols.map((c) => `<th data-col="${esc(c.name)}" scope="col"` +
      (c.name === sortCol ? ` aria-sort="${sortDir > 0 ? "ascending" : "descending"}"` : "") +
      `>${esc(c.name).replace(/_/g, "_<wbr>")}</th>`).join("") + "</tr>";
  }
  function renderRows() {
    const pages = Math.max(1, Math.ceil(rows.length / PAGE));
    page = Math.min(Math.max(page, 0), pages - 1);
    const html = [], end = Math.min(rows.length, (page + 1) * PAGE);
    for (let n = page * PAGE; n < end; n++) {
      const i = rows[n];
      let tds = "";
      for (const c of tcols) {
        const s = fmt(c, value(c, i)), cls = c.type === "num" ? "num" : c.name === "clip_id" ? "id" : c.type;
        const tip = s.length > LONG || c.name === "name" ? ` title="${esc(short(s, 2000))}"` : "";
        tds += `<td class="${c.name === "name" ? "name" : cls}"${tip}>${esc(short(s, LONG))}</td>`;
      }
      html.push(`<tr data-i="${i}"${i === opened ? ' class="selected"' : ""}>${tds}</tr>`);
    }
    tbody.innerHTML = html.join("");
    nshown.textContent = `${rows.length.toLocaleString("en")} of ${N.toLocaleString("en")} clips`;
    nshown.dataset.count = String(rows.length);
    pageNo.textContent = `page ${page + 1} of ${pages}`;
  }
  function refilter() { rows = matching(); page = 0; renderRows(); }
  for (const el of [tagBox, nameBox, rangeCol, minBox, maxBox]) el.addEventListener("input", refilter);
  $("clear").addEventListener("click", () => {
    for (const el of [tagBox, nameBox, minBox, maxBox]) el.value = "";
    rangeCol.value = ""; refilter();
  });
  $("prev").addEventListener("click", () => { page--; renderRows(); });
  $("next").addEventListener("click", () => { page++; renderRows(); });
  thead.addEventListener("click", (e) => {
    const th = e.target.closest("th");
    if (!th) return;
    const c = col[th.dataset.col];
    sortDir = c.name === sortCol ? -sortDir : 1;
    sortCol = c.name;
    const key = Array.from({length: N}, (_, i) => { const v = value(c, i); return c.type === "list" ? fmt(c, v) : v; });
    const idx = Array.from({length: N}, (_, i) => i);
    idx.sort((a, b) => {
      const x = key[a], y = key[b], xn = x === null || x === "", yn = y === null || y === "";
      if (xn || yn) return xn === yn ? a - b : xn ? 1 : -1;  // empty cells last, either way
      const d = typeof x === "number" ? x - y : String(x).localeCompare(String(y), undefined, {numeric: true});
      return d === 0 ? a - b : d * sortDir;
    });
    order = Int32Array.from(idx);
    renderHead(); refilter();
  });
  tbody.addEventListener("click", (e) => {
    const tr = e.target.closest("tr");
    if (tr) location.hash = "clip=" + encodeURIComponent(ids[Number(tr.dataset.i)]);
  });

  // ---- the opened clip: its fields, lineage (parents, and clips made from it), neighbours ----
  let children = null;  // row -> [[row, role]], made from the parents lists on first use
  function childrenOf(i) {
    if (!children) {
      children = new Map();
      for (const [r, links] of Object.entries(ix.parents))
        for (const [t, role] of links) if (typeof t === "number") {
          if (!children.has(t)) children.set(t, []);
          children.get(t).push([Number(r), role]);
        }
    }
    return children.get(i) || [];
  }
  const ROLE = {a: "A", a_prime: "A\u2032", b: "B"};
  const roleName = (r) => { const name = typeof r === "number" ? ix.roles[r] : r; return ROLE[name] || name; };
  function link(t, what) {
    if (typeof t !== "number")
      return `<span class="id">${esc(t)}</span> <span class="hint">(not in this folder)</span>`;
    return `<a href="#clip=${encodeURIComponent(ids[t])}" data-row="${t}">${esc(short(nameOf(t), LONG))}</a>` +
      (what ? ` <span class="hint">${esc(what)}</span>` : "");
  }
  const list = (items) => items.length ? "<ul>" + items.map((x) => `<li>${x}</li>`).join("") + "</ul>" : "\u2014";
  function renderDetail(i) {
    const dd = [];
    for (const c of cols) {
      const v = value(c, i);
      let s;
      if (c.type === "list") {
        const cls = c.name === "suggested_tags" ? "chip sugg" : "chip";
        s = v.map((t) => `<span class="${cls}">${esc(short(t, 300))}</span>`).join("");
      } else s = esc(short(fmt(c, v), 2000));
      dd.push(`<dt>${esc(c.name)}</dt><dd data-col="${esc(c.name)}">${s}</dd>`);
    }
    const roleOf = (role, pair) => roleName(role) + (pair ? ` (pair ${pair + 1})` : "");
    const parents = (ix.parents[i] || []).map(([t, role, pair]) => link(t, roleOf(role, pair)));
    const made = childrenOf(i).map(([r, role]) => link(r, `as ${roleName(role)}`));
    const near = (ix.similar[i] || []).map(([t, d]) => link(t, `distance ${Number(d.toPrecision(3))}`));
    $("detail").innerHTML = `<h2 id="cliptitle"></h2><dl>${dd.join("")}</dl>` +
      `<h3>made from</h3><div id="parents">${list(parents)}</div>` +
      `<h3>derived from it</h3><div id="children">${list(made)}</div>` +
      `<h3>similar</h3><div id="similar">${list(near)}</div>`;
    $("cliptitle").textContent = short(nameOf(i), 300);
  }

  // ---- the player: a clip's file of positions loaded when its row is opened --------------------
  const canvas = $("view"), ctx = canvas.getContext("2d"), playBtn = $("play"), scrub = $("scrub");
  const files = new Map(), waiting = new Map();
  window.manaClips = (k, payload) => { const done = waiting.get(k); waiting.delete(k); if (done) done(payload); };
  function clipFile(k) {
    if (!files.has(k)) {
      files.set(k, new Promise((resolve, reject) => {
        waiting.set(k, resolve);
        const s = document.createElement("script");
        s.src = `clips/p${String(k).padStart(5, "0")}.js`;
        s.onerror = () => { files.delete(k); reject(new Error(`cannot load ${s.src}`)); };
        s.onload = () => s.remove();  // its data is in the promise now
        document.head.append(s);
      }));
      if (files.size > 8) files.delete(files.keys().next().value);  // a few files' clips, not all
    }
    return files.get(k);
  }
  let clip = null, u = 0, playing = false, last = 0, view = {yaw: 0, pitch: 0.28, zoom: 1}, ticket = 0;
  function message(text) {
    ctx.fillStyle = "#6b6b70"; ctx.font = "14px system-ui, sans-serif"; ctx.fillText(text, 20, 30);
  }
  function draw(note) {
    ctx.fillStyle = "#ffffff"; ctx.fillRect(0, 0, canvas.width, canvas.height);
    if (!clip) { message(note || "open a row to play its clip"); return; }
    const f = Math.round(u * (clip.frames - 1));
    ManaPlayer.drawView(ctx, clip, f, 0, canvas.width, canvas.height, view, ix.colours);
    canvas.dataset.frame = String(f);
    $("clock").textContent = `frame ${Math.round(f * clip.step)} of ${clip.source_frames} \u00b7 ` +
      `${(f / clip.fps).toFixed(2)} s`;
  }
  async function open(i) {
    opened = i;
    for (const tr of tbody.querySelectorAll("tr.selected")) tr.classList.remove("selected");
    const tr = tbody.querySelector(`tr[data-i="${i}"]`);
    if (tr) tr.classList.add("selected");
    renderDetail(i);
    const my = ++ticket;
    clip = null; u = 0; scrub.value = "0"; canvas.dataset.clip = "";
    $("caps").textContent = "";
    if (!ix.positions) { draw("positions were not written for this folder"); return; }
    draw("loading\u2026");
    let payload;
    try { payload = await clipFile(Math.floor(i / ix.clips_per_file)); } catch (e) { draw(String(e.message)); return; }
    if (my !== ticket) return;  // another row was opened meanwhile
    const cm = payload.clips[i];
    if (!cm) { draw("this clip could not be read from the catalog"); return; }
    const c = await ManaPlayer.decodeClip(cm.data, cm, payload.skeletons[cm.skeleton]);
    if (my !== ticket) return;
    clip = c; view = {yaw: c.yaw, pitch: 0.28, zoom: 1};
    $("caps").textContent = `${short(nameOf(i), 200)} \u00b7 ${c.source_fps.toPrecision(3)} fps`;
    canvas.dataset.clip = ids[i];
    draw();
  }
  function tick(now) {
    if (!playing) return;
    if (clip) {
      u += (now - last) / 1000 / Math.max((clip.frames - 1) / clip.fps, 1e-3);
      if (u > 1) u -= Math.floor(u);
      scrub.value = String(Math.round(u * 1000));
      draw();
    }
    last = now;
    requestAnimationFrame(tick);
  }
  playBtn.addEventListener("click", () => {
    playing = !playing;
    playBtn.textContent = playing ? "Pause" : "Play";
    if (playing) { last = performance.now(); requestAnimationFrame(tick); }
  });
  scrub.addEventListener("input", () => { u = Number(scrub.value) / 1000; draw(); });
  // A clip is opened by its address (#clip=ID): lineage links, the back button and a link
  // mailed to someone all work the same way.
  function fromHash() {
    const m = /^#clip=(.*)$/.exec(location.hash);
    if (!m) return;
    const id = decodeURIComponent(m[1]), i = ids.indexOf(id);
    if (i >= 0 && i !== opened) open(i);
  }
  window.addEventListener("hashchange", fromHash);

  renderHead();
  refilter();
  draw();
  fromHash();
  window.manaFirstRender = performance.now();  // for tests: how long the first page took
})();
"""
