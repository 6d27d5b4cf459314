"""The enrich and nightly flows: orchestration only (logic in catalog.enrich, tasks in tasks/).

enrich: plan the recipe (skip targets already derived with the same derivation key), map
coarse batches of targets onto the task runner, and commit each batch as it completes — the
flow process is the catalog's single writer. Per-target failures are recorded, not raised.
"""

from __future__ import annotations

import itertools
import json
import os
import queue
import socket
import uuid
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from pathlib import Path

from prefect import flow, get_run_logger, runtime, tags
from prefect.artifacts import (
    create_link_artifact,
    create_markdown_artifact,
    create_progress_artifact,
    create_table_artifact,
    update_progress_artifact,
)
from prefect.context import FlowRunContext

from catalog import Catalog
from catalog.enrich import CommitAbandoned, batches, commit_patiently, note_excluded_pairs, summary_of
from catalog.recipes import Recipe, load_recipe, parse_recipe
from catalog.store import _atomic_write
from flows.runners import task_runner
from tasks.enrich import analogize_batch, plan_recipe
from viz.runs import add_target, run_writer

# Targets per task when not given: enough batches to keep every worker busy to the end (about
# four per worker), each large enough that Prefect's per-task cost (~15 ms on threads; on a
# process pool ~40 ms to submit and ~75 ms of a worker, more on Dask) and the per-commit cost
# stay small. In the clip order of the plan: shrinking batches or longest clips first measured
# slower on 1,000 targets (bench/RESULTS.md).
MAX_BATCH = 50
BATCHES_PER_WORKER = 4


def batch_size_for(n_targets: int, workers: int) -> int:
    return max(1, min(MAX_BATCH, -(-n_targets // (BATCHES_PER_WORKER * max(workers, 1)))))


# In-process listeners for progress (the CLI's progress bar). Not a flow parameter: callables
# are not serialisable for the API or a deployment.
_listeners: list[Callable[[int, int, str], None]] = []


def add_progress_listener(fn: Callable[[int, int, str], None]) -> None:
    _listeners.append(fn)


def _progress(done: int, total: int, recipe: str) -> None:
    for fn in _listeners:
        fn(done, total, recipe)


def _recipe(recipe: str | dict) -> Recipe:
    return load_recipe(recipe) if isinstance(recipe, str) else parse_recipe(recipe, recipe.get("name", "<ad hoc>"))


def run_tags(recipe: str, catalog: str | Path, kind: str) -> tuple[str, ...]:
    """Tags of a run on the Prefect server: the recipe, the catalog's folder name, and the kind
    of run ("enrich" from the command line, "nightly" in a nightly run)."""
    return (f"recipe:{recipe}", f"catalog:{Path(catalog).resolve().name}", kind)


def _local_time() -> str:
    return datetime.now().astimezone().strftime("%Y-%m-%d %H:%M")


def _enrich_run_name() -> str:
    """`style-elderly 2026-12-15 02:00`: the recipe and the local time the run started."""
    recipe = runtime.flow_run.parameters.get("recipe")
    try:
        name = _recipe(recipe).name
    except (ValueError, OSError, TypeError, AttributeError):  # the flow itself reports a broken recipe
        name = Path(recipe).stem if isinstance(recipe, str) else "enrich"
    return f"{name} {_local_time()}"


def _nightly_run_name() -> str:
    return f"nightly {Path(runtime.flow_run.parameters.get('recipes', '.')).name} {_local_time()}"


def _clip_name(row: dict) -> str:
    """A clip's readable name: its own, else the stem of the file it was ingested from, else its id."""
    if row.get("name"):
        return str(row["name"])
    return Path(row["source"]).stem if row.get("source") else row["clip_id"]


def _prefect_used() -> dict:
    """Which Prefect API this run reports to, as ``mana`` chose it (pipeline_commands), or as
    Prefect resolved it for a run started elsewhere (a deployment's worker)."""
    if os.environ.get("MANA_PREFECT_USED"):
        try:
            return json.loads(os.environ["MANA_PREFECT_USED"])
        except ValueError:
            pass
    from prefect.context import SettingsContext
    from prefect.settings import get_current_settings

    ctx = SettingsContext.get()
    return {"api": get_current_settings().api.url, "profile": ctx.profile.name if ctx else None}


def _run_info() -> dict:
    return {
        "flow_run_id": str(runtime.flow_run.id) if runtime.flow_run.id else None,
        "flow_run_name": runtime.flow_run.name,
        "deployment_name": runtime.deployment.name,
    }


@flow(name="enrich", flow_run_name=_enrich_run_name)
def enrich(
    catalog: str,
    recipe: str | dict,
    batch_size: int | None = None,
    dry_run: bool = False,
    report: bool = True,
    workers: int = 2,
    retry_failed: bool = False,
) -> dict:
    """Enrich a catalog with one recipe (a TOML path or the recipe as a dict).

    Targets the engine already failed on with the same derivation key are reported as failed
    again without engine work, unless ``retry_failed``. With ``report``, a run that computes
    anything writes its HTML report to ``CAT/reports/``, streamed batch by batch with the
    player data the workers encoded, and links it from a markdown artifact.
    """
    log = get_run_logger()
    the_recipe = _recipe(recipe)
    the_plan = plan_recipe(catalog, the_recipe, retry_failed)
    n = len(the_plan.todo)
    info = _run_info()
    summary = summary_of(the_plan, info["flow_run_id"] or uuid.uuid4().hex, info["flow_run_name"])
    summary["task_runner"] = type(FlowRunContext.get().task_runner).__name__
    summary["prefect"] = _prefect_used()
    if dry_run:
        summary["would_compute"] = [j.target for j in the_plan.todo]
        return summary
    log.info(
        "recipe %s: %d targets, %d already derived, %d failed before, %d to do",
        the_recipe.name,
        summary["targets"],
        len(the_plan.done),
        len(the_plan.known_failures),
        n,
    )
    cat = Catalog(catalog)
    summary |= {"status": "running", "started_at": _now(), "finished_at": None, "pid": os.getpid()}
    summary["host"] = socket.gethostname()
    _write_record(cat, summary)
    progress_id = create_progress_artifact(progress=0.0, description=f"enrich {the_recipe.name}")
    _progress(0, n, the_recipe.name)
    pairs = the_plan.pair_ids()
    work = list(enumerate(batches(the_plan.todo, batch_size or batch_size_for(n, workers)), 1))
    names = {t["clip_id"]: _clip_name(t) for t in the_plan.resolved.targets}

    def submit(numbered):
        i, jobs = numbered
        # Named for the server's task list: which batch of how many, and its size.
        name = f"analogize batch {i}/{len(work)} ({len(jobs)} target{'s' if len(jobs) != 1 else ''})"
        task = analogize_batch.with_options(task_run_name=name)
        return task.submit(catalog, the_recipe, pairs, jobs, writer is not None)

    # The report streams: each batch's targets go to it as the batch is committed, with the
    # player data its worker encoded (so memory stays one batch's, and no clip is read twice).
    writer = run_writer(cat, summary) if report and n else None
    summary["report"] = None
    done = 0
    try:
        for row in summary["rows"]:
            if writer is not None and row["status"] == "failed before":
                add_target(writer, the_recipe.name, row, {})
        for fut in _in_flight(work, workers, submit):
            outcomes = fut.result()
            ids = commit_patiently(
                cat, the_plan, outcomes, info, on_wait=lambda why: log.warning("%s; trying again", why)
            )
            for o in outcomes:
                if o.status == "failed":
                    summary["failed"] += 1
                    summary["failures"].append({"target": o.job.target, "reason": o.error})
                else:
                    summary[o.status] += 1
                    summary["clips"].append(ids[o.job.target])
                row = {
                    "target": o.job.target,
                    "b_prime": ids.get(o.job.target),
                    "status": o.status,
                    "tags": list(o.job.tags),
                    **{
                        k: o.diagnostics.get(k)
                        for k in (
                            "fit_residual",
                            "length_ratio",
                            "foot_slide_after",
                            "cleanup_max_joint_change",
                            "excluded_pairs",
                            "verdict",
                        )
                    },
                    "reason": o.error,
                }
                summary["rows"].append(row)
                note_excluded_pairs(summary, the_plan, o)
                if writer is not None:
                    add_target(writer, the_recipe.name, row, o.extra or {})
            done += len(outcomes)
            _write_record(cat, summary)  # what is committed is on record, whatever happens next
            _release(fut, outcomes)
            update_progress_artifact(artifact_id=progress_id, progress=100.0 * done / max(n, 1))
            _progress(done, n, the_recipe.name)
    except BaseException as e:
        if writer is not None:
            writer.abort()
        summary |= {"status": "failed", "finished_at": _now(), "error": _first_line(e)}
        try:
            _write_record(cat, summary)
        except OSError:
            pass  # the record stays "running": fsck lists it
        raise
    update_progress_artifact(artifact_id=progress_id, progress=100.0)
    if writer is not None:
        summary["report"] = str(writer.close())
    summary |= {"status": "completed", "finished_at": _now()}
    _publish(cat, summary, names)
    return summary


def _now() -> str:
    return datetime.now(UTC).isoformat()


def _first_line(e: BaseException) -> str:
    return str(e).splitlines()[0] if str(e) else type(e).__name__


def _write_record(cat: Catalog, summary: dict) -> Path:
    """The run's record in CAT/runs/ (the report is made from it), written atomically."""
    runs = cat.root / "runs"
    runs.mkdir(exist_ok=True)
    path = runs / f"{summary['run_id']}.json"
    _atomic_write(path, lambda p: p.write_text(json.dumps(summary, indent=2, default=str) + "\n"))
    return path


def _in_flight(work: list, workers: int, submit: Callable) -> Iterator:
    """Submit the batches a few at a time (two per worker) and yield each future as it
    completes. Not all at once: a finished future keeps its result (for a process pool, the
    pickled batch) for as long as anything holds it, so a flow that mapped every batch up
    front would hold them all to the end and its memory would grow with the number of
    targets. Completion comes through a queue, not ``as_completed``: each of its generators
    leaves callbacks on the futures still pending, and those chain every finished future to
    the pending ones, so none would be freed either."""
    done: queue.SimpleQueue = queue.SimpleQueue()
    todo = iter(work)
    running = 0

    def start(batch) -> None:
        submit(batch).add_done_callback(done.put)

    for batch in itertools.islice(todo, 2 * max(workers, 1)):
        start(batch)
        running += 1
    while running:
        fut = done.get()
        running -= 1
        for batch in itertools.islice(todo, 1):
            start(batch)
            running += 1
        yield fut


def _release(fut, outcomes) -> None:
    """Free a committed batch's B' data (channels the commit read, player data, skeletons):
    a future keeps its task's result while anything holds it (and a dask cluster keeps its
    futures' results until released), so memory could otherwise grow with the number of
    targets."""
    for o in outcomes:
        o.channels = o.extra = o.skeleton = None
    release = getattr(getattr(fut, "wrapped_future", None), "release", None)  # a dask future
    if callable(release):
        release()


def _publish(cat: Catalog, summary: dict, names: dict[str, str]) -> None:
    """Artifacts for the Prefect UI (a table of targets by name, the summary, a link to the
    report), and the run's record in CAT/runs/ (for reports)."""
    table = [
        {"name": names.get(r["target"], ""), **{k: ("" if v is None else v) for k, v in r.items()}}
        for r in summary["rows"]
    ]
    key = "enrich-" + "".join(c if c.isalnum() else "-" for c in summary["recipe"].lower())
    create_table_artifact(table=table, key=key, description=f"enrich {summary['recipe']}: targets by name")
    path = _write_record(cat, summary)
    if summary.get("report"):
        create_link_artifact(
            link=Path(summary["report"]).resolve().as_uri(),
            link_text=f"report of {summary['recipe']} ({Path(summary['report']).name})",
            key=key + "-report",
            description="the run's HTML report (one offline file, on the machine that ran it)",
        )
    create_markdown_artifact(
        markdown=(
            f"**{summary['recipe']}**: {summary['computed']} computed, {summary['cached']} cached, "
            f"{summary['skipped']} already derived, {summary['failed']} failed.\n\nRun record: `{path}`"
            + (f"\n\nReport: `{summary['report']}`" if summary.get("report") else "")
        ),
        key=key + "-summary",
    )


# A deployment (``mana serve``, prefect.yaml) runs the flow as decorated: on processes, which
# start only if some recipe has work.
@flow(name="nightly", flow_run_name=_nightly_run_name, task_runner=task_runner("processes", None, os.cpu_count() or 2))
def nightly(
    catalog: str, recipes: str, batch_size: int | None = None, workers: int = 2, retry_failed: bool = False
) -> dict:
    """Every ``*.toml`` recipe in a folder, one after the other, then a summary.

    Each recipe's enrich subflow runs on a copy of this flow's task runner (a subflow would
    otherwise use its own decorator's default, whatever runner the nightly run was given).
    """
    folder = Path(recipes)
    paths = sorted(folder.glob("*.toml"))
    results, broken = [], []
    runner = FlowRunContext.get().task_runner
    for p in paths:
        try:
            name = load_recipe(str(p)).name
            one = enrich.with_options(task_runner=runner.duplicate())
            with tags(*run_tags(name, catalog, "nightly")):
                results.append(one(catalog, str(p), batch_size, workers=workers, retry_failed=retry_failed))
        except CommitAbandoned:
            raise  # the catalog stayed locked: the next recipe could not commit either
        except ValueError as e:  # a broken recipe stops only itself
            broken.append({"recipe": str(p), "reason": str(e).splitlines()[0]})
    total = {k: sum(r[k] for r in results) for k in ("computed", "cached", "skipped", "failed")}
    create_table_artifact(
        table=[{"recipe": r["recipe"], **{k: r[k] for k in total}} for r in results]
        + [{"recipe": b["recipe"], "computed": 0, "cached": 0, "skipped": 0, "failed": b["reason"]} for b in broken],
        key="nightly-summary",
    )
    return {"recipes": results, "broken": broken, **total, "pid": os.getpid()}
