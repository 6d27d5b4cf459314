"""The clip player shared by the run's report (``_report_assets``) and the catalog browser
(``_browse_assets``): a clip's data block (``viz.report.encode_clip``) decoded to positions, and
one view of it drawn on a 2-D canvas (floor grid, shadow, stick figure). The pages keep their
own controls and timelines; only what must draw the same in both lives here.
"""

PLAYER_JS = r"""
const ManaPlayer = (function () {
  "use strict";
  // Text from a catalog or a run (names, tags, reasons) made safe inside markup and attributes.
  const esc = (s) => String(s).replace(/[&<>"']/g, (c) => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;",
                                                         "'": "&#39;"}[c]));
  // Base64 text of a deflated block to its bytes, by the browser's own DecompressionStream.
  async function inflate(text) {
    const bin = atob(text), bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
    return await new Response(stream).arrayBuffer();
  }
  // A clip's block and metadata (``encode_clip``) to its positions, (frames, points, 3) in one
  // Float32Array, with its stick figure's topology ``skel`` ({parents, sides}).
  async function decodeClip(text, cm, skel) {
    const q = new Int16Array(await inflate(text));
    const stride = cm.points * 3;
    // Frame-to-frame differences (int16, wrapping) back to values; Int16Array stores wrap too.
    for (let i = stride; i < q.length; i++) q[i] = q[i] + q[i - stride];
    const pos = new Float32Array(q.length);
    for (let i = 0; i < q.length; i++) pos[i] = q[i] * cm.quantum + cm.origin[i % 3];
    return Object.assign({pos: pos}, cm, {skel: skel});
  }
  // The camera orbits the clip's root at ``view`` = {yaw, pitch, zoom}.
  function camera(target, h, view) {
    const dist = 2.7 * h / view.zoom, cp = Math.cos(view.pitch);
    const w = [cp * Math.sin(view.yaw), Math.sin(view.pitch), cp * Math.cos(view.yaw)];
    const eye = [target[0] + dist * w[0], target[1] + dist * w[1], target[2] + dist * w[2]];
    let r = [w[2], 0, -w[0]];  // up × w
    const rl = Math.hypot(r[0], r[2]) || 1;
    r = [r[0] / rl, 0, r[2] / rl];
    const up = [w[1] * r[2] - w[2] * r[1], w[2] * r[0] - w[0] * r[2], w[0] * r[1] - w[1] * r[0]];
    return {eye, w, r, up};
  }
  // Frame ``f`` of clip ``c`` in the strip [x0, x0 + vw) of the canvas, ``vh`` high.
  function drawView(ctx, c, f, x0, vw, vh, view, colours) {
    const P = c.points, base = f * P * 3, pos = c.pos, h = c.height;
    const ri = base + c.root * 3;
    const target = [pos[ri], c.floor + 0.45 * h, pos[ri + 2]];
    const cam = camera(target, h, view);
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
      ctx.strokeStyle = colours[side[i]];
      ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
    }
    for (let i = 0; i < P; i++) {
      if (sp[i][2] <= near) continue;
      ctx.fillStyle = colours[side[i]];
      ctx.beginPath(); ctx.arc(sp[i][0], sp[i][1], Math.max(2, vh / 160), 0, 2 * Math.PI); ctx.fill();
    }
    ctx.restore();
  }
  return {esc, inflate, decodeClip, drawView};
})();
"""
