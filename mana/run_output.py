"""What `mana enrich`, `nightly` and `demo` show of a run: its progress on stderr while it
runs, then its summary (a table, or JSON) on stdout."""

from __future__ import annotations

import sys
from contextlib import nullcontext

from flows.prefect_env import prefect_label

from . import jsonout, tables
from .progress import LogLines


def progress_display(show: bool, add_listener):
    """The progress of enrich runs on stderr. On a terminal, a bar whose label says what it
    waits for: Prefect starting, then ``enrich RECIPE done/total``. Off a terminal (a log),
    plain lines: the wait, then each recipe's start, every tenth or 30 s, and end (``LogLines``).
    ``add_listener`` registers the flow's progress callback ``(done, total, recipe)``."""
    if not show:
        return nullcontext()
    if not tables.is_terminal(sys.stderr):
        # Off a terminal, `prefect_environment`'s line has said which API the run waits for.
        add_listener(LogLines())
        return nullcontext()
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=tables.console(stderr=True),
        transient=True,
    )
    task = bar.add_task(prefect_label(), total=None)
    add_listener(lambda done, total, name: bar.update(task, completed=done, total=total, description=f"enrich {name}"))
    return bar


def print_summary(summary, fmt: str, dry_run: bool = False, name_of=None) -> None:
    """A ``catalog.runs.RunSummary`` as ``mana enrich`` prints it: a table of targets and the
    counts, or with ``fmt="json"`` the counts, failures and new clips. ``name_of``: a target's
    readable name (``catalog.enrich.Plan.name_of``) for the targets a dry run would compute."""
    from catalog.runs import style_text, warnings_text

    from .set_output import set_json, set_lines

    already = summary.skipped + summary.cached
    if fmt == "json":
        out = {
            "recipe": summary.recipe,
            "run_id": summary.run_id,
            "computed": summary.computed,
            "skipped": already,
            "failed": summary.failed,
            "failures": summary.failures,
            "clips": summary.clips,
            "cached": summary.cached,
            "already_derived": summary.skipped,
            "task_runner": summary.task_runner,
            "excluded_pairs": summary.to_dict()["excluded_pairs"],
            "prefect": summary.prefect,
            "report": summary.report,
        }
        if dry_run:
            out["would_compute"] = summary.would_compute
        jsonout.emit(out | set_json(summary))
        return
    con = tables.console()
    if dry_run:
        con.print(
            f"recipe {summary.recipe}: {len(summary.would_compute)} to compute, "
            f"{summary.skipped} already derived, {len(summary.failures)} failed before, "
            f"{summary.with_counterpart} with a captured counterpart; {len(summary.examples)} example pair(s)"
        )
        for t in summary.would_compute:
            con.print(f"  would compute {named(t, name_of(t) if name_of else None)}")
        for line in set_lines(summary, dry_run=True):
            con.print(line)
        return
    t = tables.Table(
        "target", "clip", "B'", "status", "fit residual", "length ratio", "foot slide", "verdict",
        title=f"recipe {summary.recipe}", ids=["clip", "B'"], drop=["foot slide", "length ratio", "fit residual"],
    )  # fmt: skip

    def num(v):
        return "" if v is None else f"{v:.3g}"

    for r in summary.rows:
        t.add_row(
            r.name or r.target, r.target, r.b_prime or "", r.status, num(r.fit_residual), num(r.length_ratio),
            num(r.foot_slide_after), r.verdict or "",
        )  # fmt: skip
    tables.show(t)
    con.print(
        f"computed {summary.computed}, already done {already} "
        f"({summary.skipped} derived before, {summary.cached} from cache), failed {summary.failed}, "
        + warnings_text([summary])
        + style_text([summary])
        + (f" · ran on {summary.task_runner}" if summary.computed or summary.cached else "")
    )
    names = {r.target: r.name for r in summary.rows}
    for f in summary.failures:
        con.print(
            f"  failed {named(f['target'], names.get(f['target']))}: {f['reason']}"
            + (" (failed before; --retry-failed)" if f.get("known") else "")
        )
    for e in summary.excluded_pairs:
        con.print(f"  example pair {e.pair} ({e.a}, {e.a_prime}) left out for {e.targets} target(s): {e.verdict}")
    for line in set_lines(summary):
        con.print(line)
    if summary.clips:
        con.print("new clips: " + " ".join(summary.clips))
    if summary.report:  # last: where to look next
        con.print(f"report: {summary.report}")


def named(clip: str, name: str | None) -> str:
    """A target as a curator reads it: the name it was ingested under, with its clip id."""
    return f"{name} ({clip})" if name and name != clip else clip


# What a nightly run lists target by target: what changed, failed or was left out; the targets
# already derived before are only counted (most of them, most nights), and so are those with a
# captured counterpart (the same every night: `mana enrich --dry-run` names them).
_QUIET_STATUSES = {"already derived", "captured counterpart"}


def print_recipe_line(summary) -> None:
    """One recipe (a ``catalog.runs.RunSummary``) of a nightly run: a line of counts, then one
    line per target that changed or failed."""
    from catalog.runs import style_text, warnings_text

    counts = (
        f"recipe {summary.recipe}: {summary.computed} computed, {summary.cached} from cache, "
        f"{summary.skipped} already derived, {summary.failed} failed, {warnings_text([summary])}"
        f"{style_text([summary])}"
        + (f", {summary.with_counterpart} with a captured counterpart" if summary.with_counterpart else "")
    )
    print(counts + (f" · report {summary.report}" if summary.report else ""))
    for r in summary.rows:
        if r.status in _QUIET_STATUSES:
            continue
        line = f"  {r.status} {named(r.target, r.name)}"
        if r.b_prime:
            line += f" -> {r.b_prime}"
        if r.reason:
            line += f": {r.reason}"
        print(line)
