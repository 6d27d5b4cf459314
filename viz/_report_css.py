"""The report's stylesheet, inlined into every page (no network, no CDN).

Why the table fits its box: cells wrap (text at spaces and after underscores, which the
script marks as break points), numbers and clip ids do not, and a column chooser hides what a
reader does not need. Colours say what a row is: red failed, amber a warning, and the text
colour for a result with nothing to look at.
"""

CSS = r"""
:root { --fg:#1d1d1f; --muted:#6b6b70; --line:#dcdce0; --bg:#fafafa; --sel:#fff3c4; --bad:#b2182b;
        --warn:#9a5b00; }
* { box-sizing: border-box; }
body { margin: 0; font: 14px/1.45 system-ui, -apple-system, "Segoe UI", "DejaVu Sans", sans-serif; color: var(--fg);
       background: var(--bg); }
/* 1,360 px: a 1,400 px window with a scroll bar shows everything without scrolling sideways.
   The results may use a wider window (their rows get shorter); the player keeps its size. */
header, section { max-width: 1360px; margin: 0 auto; padding: 6px 18px; }
header, #summary, #results { max-width: 1880px; }
.cols { display: grid; grid-template-columns: minmax(0, 1fr) minmax(0, 1fr); gap: 28px; align-items: start; }
h1 { font-size: 20px; margin: 10px 0 2px; }
.sub { color: var(--muted); margin: 0; font-size: 12px; }
#summary p { margin: 2px 0; }
#summaryline { font-size: 15px; }
.warn { color: var(--warn); }
.bad { color: var(--bad); }
details > summary { cursor: pointer; font-weight: 600; margin: 8px 0 4px; }
dl#legend { margin: 0; font-size: 13px; }
dl#legend dt { font: 600 12px/1.4 ui-monospace, "DejaVu Sans Mono", monospace; }
dl#legend dd { margin: 0 0 5px 14px; color: var(--muted); }
#pwarn { font-size: 13px; }
#curves { width: 100%; height: 230px; background: #fff; border: 1px solid var(--line); display: block; }
#filters input[type=number] { width: 9ch; }
.pager { margin-left: auto; display: flex; gap: 6px; align-items: center; }
.pager[hidden] { display: none; }
table.kv { border-collapse: collapse; font-size: 13px; }
table.kv td { border-bottom: 1px solid var(--line); padding: 3px 12px 3px 0; vertical-align: top; }
table.kv td:first-child { color: var(--muted); white-space: nowrap; }
table.kv code { overflow-wrap: anywhere; }
code, pre { font: 12px/1.4 ui-monospace, "DejaVu Sans Mono", monospace; }
pre { background: #fff; border: 1px solid var(--line); padding: 8px; overflow: auto; max-height: 260px; }
#view { width: 100%; height: auto; background: #fff; border: 1px solid var(--line); border-top: 0; cursor: grab;
        display: block; touch-action: none; }
#view.dragging { cursor: grabbing; }
/* The views' captions: one cell per view, as wide as its part of the canvas, wrapping inside it. */
#caps { display: grid; grid-auto-flow: column; grid-auto-columns: minmax(0, 1fr); background: #fff;
        border: 1px solid var(--line); border-bottom: 0; margin-top: 6px; }
#caps .cap { padding: 6px 10px 0; font-size: 12px; color: var(--muted); overflow-wrap: anywhere; min-width: 0; }
#caps .cap b { color: var(--fg); font-size: 13px; margin-right: 6px; }
#caps .cap span { display: block; }
.controls { display: flex; gap: 10px; align-items: center; margin-top: 6px; flex-wrap: wrap; }
.controls input[type=range] { flex: 1; min-width: 200px; }
button { font: inherit; padding: 3px 12px; border: 1px solid #b8b8be; border-radius: 4px; background: #fff;
         cursor: pointer; }
button:hover { background: #f0f0f3; }
#ptitle { font-weight: 600; }
#clock { font-variant-numeric: tabular-nums; color: var(--muted); min-width: 16ch; }
.hint { color: var(--muted); font-size: 12px; }
#colpick { position: relative; }
#colpick > summary { margin: 0; font-weight: normal; border: 1px solid #b8b8be; border-radius: 4px; padding: 1px 8px;
                     background: #fff; }
#colmenu { position: absolute; z-index: 2; background: #fff; border: 1px solid var(--line); padding: 6px 10px;
           box-shadow: 0 2px 8px rgba(0,0,0,.12); white-space: nowrap; }
#colmenu label { display: block; }
.tablewrap { max-height: 60vh; overflow: auto; border: 1px solid var(--line); background: #fff; margin-top: 6px; }
table#targets { border-collapse: collapse; width: 100%; font-size: 13px; }
#targets th { position: sticky; top: 0; background: #f0f0f3; text-align: left; padding: 4px 6px; cursor: pointer;
              user-select: none; vertical-align: bottom; border-bottom: 1px solid var(--line); font-weight: 600; }
#targets th[aria-sort=ascending]::after { content: " \25B2"; font-size: 10px; }
#targets th[aria-sort=descending]::after { content: " \25BC"; font-size: 10px; }
#targets td { padding: 3px 6px; border-bottom: 1px solid #eee; vertical-align: top; overflow-wrap: break-word; }
#targets td:not(.num):not(.id) { min-width: 9ch; }  /* a name broken at each underscore reads badly */
#targets td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
#targets td.id { font: 12px/1.45 ui-monospace, "DejaVu Sans Mono", monospace; white-space: nowrap; }
#targets tbody tr { cursor: pointer; }
#targets tbody tr:hover { background: #f6f6f8; }
#targets tbody tr.selected { background: var(--sel); }
#targets td.st-failed { color: var(--bad); }
#targets td.st-warning, #targets td.warncell { color: var(--warn); }
#targets tr.warned td:first-child::before { content: "\26A0  "; color: var(--warn); }
"""
