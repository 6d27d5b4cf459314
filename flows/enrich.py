"""The enrich and nightly flows: orchestration only (logic in catalog.enrich, tasks in tasks/).

enrich: take the recipe's plan (made once: by the caller, or here), map coarse batches of
targets onto the task runner, commit each batch as it completes — the flow process is the
catalog's single writer — and publish the run's summary (``catalog.runs.RunSummary``).
Per-target failures are recorded, not raised.
"""

# No ``from __future__ import annotations``: Prefect validates a flow's parameters against its
# annotations, and a deployment's runner loads this file as a script, where a string annotation
# may no longer resolve in the module's namespace.
import os
import queue
import socket
import uuid
from collections.abc import Callable
from pathlib import Path

from prefect import flow, get_run_logger, tags
from prefect.artifacts import create_table_artifact
from prefect.context import FlowRunContext
from prefect.states import Completed, Failed, State

from catalog import Catalog
from catalog.enrich import RUN_WITHOUT, Plan, batches, commit_patiently
from catalog.recipe_parse import load_recipe, recipe_of
from catalog.recipes import RecipeError
from catalog.runs import FAILED_BEFORE, RunSummary, save_run
from catalog.space import DiskFull, disk_full_message
from engine.errors import printable
from flows.names import (
    catalog_key,
    enrich_flow_run_name,
    name_subflow_task,
    nightly_flow_run_name,
    run_tags,
    tag_this_run,
)
from flows.publish import Progress, final_state, log_row, prefect_used, publish, run_info, summary_of, target_warnings
from flows.runners import task_runner
from flows.scheduler import PLANS, batch_size_for, ctrl_c_into, in_flight, release
from tasks.enrich import analogize_batch, plan_recipe
from viz.runs import add_target, run_writer


@flow(name="enrich", flow_run_name=enrich_flow_run_name)
def enrich(
    catalog: str,
    recipe: str | dict,
    batch_size: int | None = None,
    dry_run: bool = False,
    report: bool = True,
    workers: int = 2,
    retry_failed: bool = False,
    plan_id: str | None = None,
) -> State:
    """Enrich a catalog with one recipe (a TOML path or the recipe as a dict).

    ``plan_id``: the id under which ``flows.scheduler.PLANS`` holds the recipe's plan
    (``catalog.enrich.prepare``) when the caller made it already (the CLI does, to answer a dry
    run and to choose the runner); else, or when this process holds no such plan, it is made
    here, once.
    Targets the engine already failed on with the same derivation key are reported as failed
    again without engine work, unless ``retry_failed``. With ``report``, a run that computes
    anything writes its HTML report to ``CAT/reports/``, streamed batch by batch with the
    player data the workers encoded, and links it from a markdown artifact.

    The run ends in a state that says how it went (``final_state``), its data the run's
    ``RunSummary`` (``summary_of``): Failed when a target failed, Completed otherwise; a
    WARNING log line per target with a warning, an ERROR line per failed target.
    """
    log = get_run_logger()
    the_plan = PLANS.get(plan_id or "") or plan_recipe(catalog, recipe_of(recipe), retry_failed)
    summary, info = _planned(the_plan)
    if dry_run:
        return Completed(message=f"dry run: {len(the_plan.todo)} to compute", data=summary)
    cat = Catalog(catalog, without=RUN_WITHOUT)
    _started(cat, summary, the_plan, log)
    progress = Progress(summary.recipe, len(the_plan.todo))
    # The report streams: each batch's targets go to it as the batch is committed, with the
    # player data its worker encoded (so memory stays one batch's, and no clip is read twice).
    writer = run_writer(cat, summary) if report and the_plan.todo else None
    size = batch_size or batch_size_for(len(the_plan.todo), workers)
    work = _batches(catalog, the_plan, size, players=writer is not None)
    try:
        _failed_before(summary, log, writer)
        done: queue.SimpleQueue = queue.SimpleQueue()
        with ctrl_c_into(done):
            for fut in in_flight(work, workers, done):
                committed, fault = _commit(cat, the_plan, summary, fut.result(), info, log, writer)
                release(fut, committed)
                progress.advance(len(committed))
                if fault is not None:  # what the batch computed is committed, then the run stops
                    raise DiskFull.said(fault)
    except BaseException as e:
        _abandon(cat, summary, writer, e)
        raise
    summary.finish(report=str(writer.close()) if writer is not None else None)
    progress.advance(0, final=True)
    publish(cat, summary, catalog)
    return final_state(summary)


def _planned(the_plan: Plan) -> tuple[RunSummary, dict]:
    """The run's summary before any work (every target's row as planned), and what made this
    run (``run_info``, which each derived row keeps)."""
    name_subflow_task(f"enrich {the_plan.recipe.name}")
    info = run_info()
    summary = RunSummary.planned(the_plan, info["flow_run_id"] or uuid.uuid4().hex, info["flow_run_name"])
    summary.task_runner = type(FlowRunContext.get().task_runner).__name__
    summary.prefect = prefect_used()
    return summary, info


def _started(cat: Catalog, summary: RunSummary, the_plan: Plan, log) -> None:
    """The run's counts in its log, and its record in CAT/runs/, saying it runs here."""
    log.info(
        "recipe %s: %d targets, %d already derived, %d failed before, %d to do",
        summary.recipe, summary.targets, len(the_plan.done), len(the_plan.known_failures), len(the_plan.todo),
    )  # fmt: skip
    summary.start(os.getpid(), socket.gethostname())
    save_run(cat, summary)


def _failed_before(summary: RunSummary, log, writer) -> None:
    """The targets that failed before with the same inputs: logged and in the report again."""
    for row in summary.rows:
        if row.status == FAILED_BEFORE:
            log_row(log, row)
            if writer is not None:
                add_target(writer, summary.recipe, row, {})


def _commit(cat: Catalog, the_plan: Plan, summary: RunSummary, outcomes: list, info: dict, log, writer):
    """Commit a completed batch (patiently: another writer may hold the lock), its rows into
    the summary, the log and the report, and the run's record saved (what is committed is on
    record, whatever happens next). Returns the outcomes committed, and the fault of a full
    disk that stopped the batch (None if none did)."""
    fault = next((o.fault for o in outcomes if o.fault), None)
    outcomes = [o for o in outcomes if not o.fault]
    ids = commit_patiently(cat, the_plan, outcomes, info, on_wait=lambda w: log.warning("%s; trying again", w))
    for o in outcomes:
        row = summary.add(o, ids.get(o.job.target), the_plan.name_of(o.job.target))
        log_row(log, row)
        if writer is not None:
            add_target(writer, summary.recipe, row, o.extra or {})
    save_run(cat, summary)
    return outcomes, fault


def _batches(catalog: str, the_plan: Plan, size: int, players: bool) -> list[Callable]:
    """The plan's targets as batches, each a callable that submits it as a task named for the
    server's task list (which batch of how many, and its size)."""
    work = batches(the_plan.todo, size)
    pairs = the_plan.pair_ids()

    def submitter(i: int, jobs: list):
        name = f"analogize batch {i}/{len(work)} ({len(jobs)} target{'s' if len(jobs) != 1 else ''})"
        task = analogize_batch.with_options(task_run_name=name)
        return lambda: task.submit(catalog, the_plan.recipe, pairs, jobs, players)

    return [submitter(i, jobs) for i, jobs in enumerate(work, 1)]


def _abandon(cat: Catalog, summary: RunSummary, writer, e: BaseException) -> None:
    """A run that stops on an error: its report is not written, its record says it failed."""
    if writer is not None:
        writer.abort()
    summary.fail(e)
    try:
        save_run(cat, summary)
    except OSError:
        pass  # the record stays "running": fsck lists it


# A deployment (``mana serve``, prefect.yaml) runs the flow as decorated: on processes, which
# start only if some recipe has work.
@flow(
    name="nightly", flow_run_name=nightly_flow_run_name, task_runner=task_runner("processes", None, os.cpu_count() or 2)
)
def nightly(
    catalog: str, recipes: str, batch_size: int | None = None, workers: int = 2, retry_failed: bool = False
) -> State:
    """Every ``*.toml`` recipe in a folder, one after the other, then a summary: ``recipes``
    (a ``RunSummary`` each), ``broken`` (the recipes that could not be read: path and reason),
    ``stopped`` (the runs a full disk stopped, having committed what they could: path and
    reason), and the counts over all of them — the data of the run's final state
    (``summary_of``): Failed, naming them, if a recipe's run failed, a recipe is broken or a
    full disk stopped one, else Completed.

    Each recipe's enrich subflow runs on a copy of this flow's task runner (a subflow would
    otherwise use its own decorator's default, whatever runner the nightly run was given).
    """
    tag_this_run(run_tags("", catalog, "nightly")[1])  # a deployment's run has its own tags only
    folder = Path(recipes)
    paths = sorted(folder.glob("*.toml"))
    results: list[RunSummary] = []
    broken = []
    stopped = []
    runner = FlowRunContext.get().task_runner
    for p in paths:
        try:
            name = load_recipe(str(p)).name
            one = enrich.with_options(task_runner=runner.duplicate())
            with tags(*run_tags(name, catalog, "nightly")):
                state = one(catalog, str(p), batch_size, workers=workers, retry_failed=retry_failed, return_state=True)
            results.append(summary_of(state))
        except RecipeError as e:  # a broken recipe stops only itself
            # The path escaped (a newline in a file name), as the error already has it.
            broken.append({"recipe": printable(str(p)), "reason": str(e).splitlines()[0]})
        except OSError as e:  # so does a full disk: another recipe may have nothing to write
            if (full := disk_full_message(e)) is None:
                raise
            stopped.append({"recipe": printable(str(p)), "reason": full})
    total = {k: sum(getattr(r, k) for r in results) for k in ("computed", "cached", "skipped", "failed")}
    create_table_artifact(
        table=[{"recipe": r.recipe, **{k: getattr(r, k) for k in total}} for r in results]
        + [
            {"recipe": b["recipe"], "computed": 0, "cached": 0, "skipped": 0, "failed": b["reason"]}
            for b in broken + stopped
        ],
        key=f"nightly-summary-{catalog_key(catalog)}",
    )
    out = {"recipes": results, "broken": broken, "stopped": stopped, **total, "pid": os.getpid()}
    failed = [f"{r.recipe} ({r.failed} of {r.targets} target(s) failed)" for r in results if r.failed]
    failed += [f"{b['recipe']} (broken: {b['reason']})" for b in broken]
    failed += [f"{b['recipe']} (stopped: {b['reason']})" for b in stopped]
    if failed:
        return Failed(message=f"{len(failed)} of {len(paths)} recipe(s) failed: " + "; ".join(failed), data=out)
    warned = sum(1 for r in results for row in r.rows if target_warnings(row))
    counts = f"{total['computed']} computed, {total['cached']} from cache, {total['skipped']} already derived"
    message = f"{len(results)} recipe(s): {counts}" + (f"; {warned} target(s) with warnings" if warned else "")
    return Completed(message=message, data=out)
