"""The HTML of the report's page (``index.html``) around its data: the summary and the results
table first (what a curator opens the page for, a page of rows at a time), then the player and
the curves of the selected target, and last the recipe's parameters, collapsed, with the
legend of the table's numbers.
"""

from __future__ import annotations

import html
import json
from collections.abc import Sequence
from datetime import UTC, datetime

from engine.params import BY_NAME

from ._player_assets import PLAYER_JS
from ._report_assets import JS
from ._report_css import CSS

# A row's state, which its status cell's colour says: failed (red), computed or taken from
# the cache but with a warning on its numbers (amber), fine (the text colour: nothing to see).
FAILED, WARNING, OK = "failed", "warning", "ok"


def state_of(status: object, warnings: Sequence[str]) -> str:
    """``FAILED`` for a status that starts with "failed" ("failed: reason", "failed before"),
    else ``WARNING`` if the row has a warning, else ``OK``."""
    if str(status or "").startswith("failed"):
        return FAILED
    return WARNING if warnings else OK


def status_counts(statuses: Sequence[object]) -> dict[str, int]:
    """How many rows have each status word (the text before a ':', so every "failed: reason"
    counts as "failed"), in the order the words first appear."""
    out: dict[str, int] = {}
    for s in statuses:
        word = str(s or "").partition(":")[0].strip() or "no status"
        out[word] = out.get(word, 0) + 1
    return out


def legend_of(fit_residual: float, length_ratio: tuple[float, float], joint_change: float) -> str:
    """What each metric of the table means, in which units, and where its warning starts."""
    lo, hi = length_ratio
    items = [
        ("fit_residual", "RMS misfit of the example pairs by the fitted model a(t)&middot;x + b(t), "
         f"normalised units (per-DOF standard deviations). Warning above {fit_residual:g}."),
        ("length_ratio", f"frames of B&prime; / frames of B (retiming). Warning outside {lo:g}&ndash;{hi:g}."),
        ("foot_slide_after", "ground distance a planted foot joint slides in B&prime; after cleanup, skeleton "
         "units (cm for the sample skeletons) per contact frame."),
        ("cleanup_max_joint_change", "largest change of a joint's rotation made by the foot cleanup, degrees. "
         f"Warning at {joint_change:g}&deg; or more."),
        ("style_score", "how much more B&prime; looks like the recipe's style than like B's, by the catalog's "
         "style classifier: 0 like B's style, 1 like the target's (above 0.5: nearer the target); empty when "
         "B or the recipe has no style tag, or the catalog no captures of one of them."),
        ("verdict", "why an example pair was left out of the fit (too short, too far from its partner); "
         "empty when every pair was used. Always a warning."),
        ("pair_weights", "with several example pairs: how much each pair counted in this target's fit, "
         "heaviest first, each pair named by what tells its A from the others' (its kind of motion, in an "
         "example set); the weights of the pairs used sum to 1, the pairs left out are counted. The player "
         "shows the heaviest pair first; its example-pair menu gives every pair's weight."),
        ("frames", "frames of B (and B&prime;) as captured/derived; the player shows at most 15 fps."),
        ("status", "computed (or ok), cached (taken from an earlier run) or failed, with the reason; "
         "captured counterpart: the target is an example A itself, named with its A&prime; (not enriched). "
         "Red: failed; amber: a result with a warning; plain: nothing to look at."),
    ]  # fmt: skip
    return "\n".join(f"<dt>{html.escape(k)}</dt><dd>{v}</dd>" for k, v in items)


def _kv_rows(d: dict) -> str:
    """Table rows of a recipe: each engine setting (``engine.params``) with its help on hover."""
    out = []
    for k, v in d.items():
        text = v if isinstance(v, str) else json.dumps(v, default=str)
        p = BY_NAME.get(k)
        hint = f' title="{html.escape(p.help)}"' if p is not None else ""
        out.append(f"<tr><td{hint}>{html.escape(str(k))}</td><td><code>{html.escape(text)}</code></td></tr>")
    return "\n".join(out)


def _summary(n_targets: int, statuses: dict[str, int], n_warned: int, verdicts: dict[str, int]) -> str:
    """The line a reader sees first: how many targets, how each ended, how many to look at;
    then the inputs' verdicts (an example pair left out), which concern the whole run."""
    parts = [f"<b>{n_targets} target{'' if n_targets == 1 else 's'}</b>"]
    for word, n in statuses.items():
        cls = ' class="bad"' if word.startswith("failed") else ""
        parts.append(f"<span{cls}>{n} {html.escape(word)}</span>")
    if n_warned:
        parts.append(
            f'<span class="warn" id="warnsummary">&#9888; {n_warned} with a warning (column <b>warnings</b>; '
            "tick &ldquo;only with warnings&rdquo; to list them)</span>"
        )
    lines = [f'<p id="summaryline">{" &middot; ".join(parts)}</p>']
    shown = list(verdicts.items())
    lines += [f'<p class="warn">&#9888; {n} target(s): {html.escape(v)}</p>' for v, n in shown[:5]]
    if len(shown) > 5:
        lines.append(f'<p class="warn">&#9888; and {len(shown) - 5} more verdicts: see the table</p>')
    return "\n".join(lines)


def page(
    title: str,
    recipe: dict,
    examples: Sequence[tuple[str, str]],
    n_targets: int,
    canvas_px: tuple[int, int],
    legend: str,
    statuses: dict[str, int] | None = None,
    verdicts: dict[str, int] | None = None,
    n_warned: int = 0,
) -> tuple[str, str]:
    """The page before its data (the ``mana-meta`` JSON), and after it. ``statuses``: how many targets
    ended with each status word (``status_counts``); ``verdicts``: each distinct verdict of the
    targets (an unfit input) and how many targets it concerns; ``n_warned``: how many targets
    have a warning; ``legend``: the ``<dt>``/``<dd>`` items of the numbers' legend."""
    examples_html = " &nbsp;&middot;&nbsp; ".join(
        f"<b>A</b> {html.escape(str(a))} : <b>A&prime;</b> {html.escape(str(ap))}" for a, ap in examples
    )
    pairs = "Example pair" + ("s" if len(examples) != 1 else "")
    when = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    w, h = canvas_px
    head = f"""<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{html.escape(title)}</title>
<style>{CSS}</style>
</head>
<body>
<header>
<h1>{html.escape(title)}</h1>
<p class="sub">written {when} · one folder: opens offline; a target&rsquo;s clips load when it is shown</p>
</header>
<section id="summary">
{_summary(n_targets, statuses or {}, n_warned, verdicts or {})}
<p class="examples">{pairs}: {examples_html}</p>
</section>
<section id="results">
<div class="controls" id="filters">
<label>filter <input id="filter" type="search" placeholder="text or tag, e.g. style:elderly" size="28"></label>
<label><select id="metric"></select></label>
<select id="op"><option value="ge">&ge;</option><option value="le">&le;</option></select>
<input id="threshold" type="number" step="any" placeholder="value" aria-label="threshold">
<label><input id="onlywarn" type="checkbox"> only with warnings</label>
<details id="colpick"><summary>columns</summary><div id="colmenu"></div></details>
<span id="nshown" class="hint"></span>
<span class="pager" id="pager"><button id="prev" type="button" aria-label="previous rows">&larr;</button>
<span id="pageno" class="hint"></span><button id="next" type="button" aria-label="next rows">&rarr;</button></span>
</div>
<div class="tablewrap"><table id="targets"><thead></thead><tbody></tbody></table></div>
</section>
<section id="player">
<div class="controls"><span id="ptitle"></span>
<span id="pwarn" class="warn"></span>
<label id="pairpick">example pair <select id="pair"></select></label>
<span class="hint">drag to orbit · wheel to zoom · click a row of the table to show it</span></div>
<div id="caps"></div>
<canvas id="view" width="{w}" height="{h}"></canvas>
<div class="controls">
<button id="play" type="button">Play</button>
<input id="scrub" type="range" min="0" max="1000" value="0" aria-label="time">
<span id="clock"></span>
<label><input id="realtime" type="checkbox"> real time (else matched normalised time)</label>
<button id="resetview" type="button">reset view</button>
</div>
</section>
<section id="curvepanel">
<div class="controls"><b>DOF curves (Fig. 4)</b>
<label>channel <select id="dof"></select></label>
<span id="curvenote" class="hint"></span></div>
<svg id="curves" viewBox="0 0 1320 230" preserveAspectRatio="none" role="img" aria-label="DOF curves"></svg>
</section>
<section id="about" class="cols">
<details id="recipe"><summary>Recipe parameters ({len(recipe)})</summary>
<table class="kv">
{_kv_rows(recipe)}
</table>
<details><summary>recipe as JSON</summary><pre>{html.escape(json.dumps(recipe, indent=2, default=str))}</pre></details>
</details>
<details id="legendbox" open><summary>What the numbers mean</summary>
<dl id="legend">
{legend}
</dl>
</details>
</section>
"""
    tail = f"""<script>{PLAYER_JS}</script>
<script>{JS}</script>
</body>
</html>
"""
    return head, tail
