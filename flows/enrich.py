"""The enrich and nightly flows: orchestration only (logic in catalog.enrich, tasks in tasks/).

enrich: take the recipe's plan (made once: by the caller, or here), map coarse batches of
targets onto the task runner, commit each batch as it completes — the flow process is the
catalog's single writer — and publish the run's summary (``catalog.runs.RunSummary``).
Per-target failures are recorded, not raised.
"""

# No ``from __future__ import annotations``: Prefect validates a flow's parameters against its
# annotations, and a deployment's runner loads this file as a script, where a string annotation
# may no longer resolve in the module's namespace.
import contextlib
import functools
import hashlib
import itertools
import json
import os
import queue
import signal
import socket
import subprocess
import threading
import uuid
from collections.abc import Callable, Iterator
from datetime import datetime
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from prefect import flow, get_client, get_run_logger, runtime, tags
from prefect.artifacts import (
    create_link_artifact,
    create_markdown_artifact,
    create_progress_artifact,
    create_table_artifact,
    update_progress_artifact,
)
from prefect.context import FlowRunContext
from prefect.states import Completed, Failed, State

from catalog import Catalog
from catalog.enrich import Plan, batches, commit_patiently
from catalog.recipes import RecipeError, load_recipe, recipe_of
from catalog.runs import CACHED, COMPUTED, FAILED, FAILED_BEFORE, ROW_METRICS, RunRow, RunSummary, save_run
from catalog.space import DiskFull, disk_full_message
from engine import flags
from engine.errors import printable
from flows.local_api import use_local_api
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


def run_tags(recipe: str, catalog: str | Path, kind: str) -> tuple[str, ...]:
    """Tags of a run on the Prefect server: the recipe, the catalog's folder name, and the kind
    of run ("enrich" from the command line, "nightly" in a nightly run)."""
    return (f"recipe:{recipe}", f"catalog:{Path(catalog).resolve().name}", kind)


def catalog_key(catalog: str | Path) -> str:
    """The catalog in an artifact key: its folder name and a short hash of its resolved path
    (two catalogs of the same folder name elsewhere get different keys), as a key allows:
    lowercase ASCII letters, digits and dashes."""
    path = Path(catalog).resolve()
    digest = hashlib.sha256(str(path).encode("utf-8", "surrogateescape")).hexdigest()[:8]
    return f"{key_part(path.name) or 'catalog'}-{digest}"


def key_part(text: str, limit: int = 40) -> str:
    """``text`` as part of an artifact key: lowercase ASCII letters and digits, anything else a
    dash (runs of them one), at most ``limit`` characters."""
    out = "".join(c if c.isascii() and c.isalnum() else "-" for c in text.lower())
    return "-".join(p for p in out.split("-") if p)[:limit].strip("-")


def _local_time() -> str:
    return datetime.now().astimezone().strftime("%Y-%m-%d %H:%M")


def _enrich_run_name() -> str:
    """`style-elderly 2026-12-15 02:00`: the recipe and the local time the run started."""
    params = runtime.flow_run.parameters
    if (given := _PLANS.get(params.get("plan_id") or "")) is not None:
        return f"{given.recipe.name} {_local_time()}"
    recipe = params.get("recipe")
    try:
        name = recipe_of(recipe).name
    except RecipeError:  # the flow itself reports a broken recipe
        name = Path(recipe).stem if isinstance(recipe, str) else "enrich"
    return f"{name} {_local_time()}"


def nightly_run_name(recipes: str, deployment: str | None, when: datetime | None = None) -> str:
    """`nightly recipes 2026-12-15 02:00` from the command line; a deployment's run says which
    deployment made it (`nightly/mana-serve recipes …`, `nightly/nightly recipes …` for
    prefect.yaml's), so that serve's runs and a work pool's are told apart by name, and the
    time it was scheduled for (local time): the name it is given while scheduled holds."""
    when_ = (when or datetime.now()).astimezone().strftime("%Y-%m-%d %H:%M")
    return f"nightly{'/' + deployment if deployment else ''} {Path(recipes).name} {when_}"


def _nightly_run_name() -> str:
    deployment = runtime.deployment.name
    when = runtime.flow_run.scheduled_start_time if deployment else None
    return nightly_run_name(runtime.flow_run.parameters.get("recipes", "."), deployment, when)


def name_scheduled_runs(deployment: str, every: float = 10.0) -> threading.Event:
    """Give the scheduled runs of the nightly's ``deployment`` their names now, not when they
    start (Prefect's scheduler names them at random, and a deployment has no run name of its
    own): a daemon thread, every ``every`` seconds, until the event it returns is set."""
    from prefect.client.schemas.filters import (
        DeploymentFilter,
        DeploymentFilterName,
        FlowFilter,
        FlowFilterName,
        FlowRunFilter,
        FlowRunFilterState,
        FlowRunFilterStateType,
    )
    from prefect.client.schemas.objects import StateType

    stop = threading.Event()
    filters = {
        "flow_filter": FlowFilter(name=FlowFilterName(any_=["nightly"])),
        "deployment_filter": DeploymentFilter(name=DeploymentFilterName(any_=[deployment])),
        "flow_run_filter": FlowRunFilter(
            state=FlowRunFilterState(type=FlowRunFilterStateType(any_=[StateType.SCHEDULED]))
        ),
    }

    def loop() -> None:
        while True:
            try:
                with get_client(sync_client=True) as client:
                    for run in client.read_flow_runs(**filters, limit=200):
                        name = nightly_run_name(run.parameters.get("recipes", "."), deployment, run.expected_start_time)
                        if run.name != name:
                            client.update_flow_run(run.id, name=name)
            except Exception:  # noqa: BLE001 - the server away for a moment: next time
                pass
            if stop.wait(every):
                return

    threading.Thread(target=loop, name="name-scheduled-runs", daemon=True).start()
    return stop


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


@functools.cache
def git_commit() -> str | None:
    """The checkout's commit, when mana runs from a git checkout (``MANA_GIT_COMMIT`` says it
    for an installed copy; asked once per process: the code a process runs is the code it
    imported)."""
    if os.environ.get("MANA_GIT_COMMIT"):
        return os.environ["MANA_GIT_COMMIT"]
    here = Path(__file__).resolve().parents[1]
    try:
        out = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def _mana_version() -> str | None:
    try:
        return version("mana")
    except PackageNotFoundError:
        return None


def _run_info() -> dict:
    """What made this run's B' (each derived row keeps it): the flow run, mana, its commit."""
    return {
        "flow_run_id": str(runtime.flow_run.id) if runtime.flow_run.id else None,
        "flow_run_name": runtime.flow_run.name,
        "deployment_name": runtime.deployment.name,
        "mana_version": _mana_version(),
        "git_commit": git_commit(),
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
    plan_id: str | None = None,
) -> State:
    """Enrich a catalog with one recipe (a TOML path or the recipe as a dict).

    ``plan_id``: the id under which ``run_enrich`` holds the recipe's plan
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
    the_plan = _PLANS.get(plan_id or "") or plan_recipe(catalog, recipe_of(recipe), retry_failed)
    _name_subflow_task(f"enrich {the_plan.recipe.name}")
    info = _run_info()
    summary = RunSummary.planned(the_plan, info["flow_run_id"] or uuid.uuid4().hex, info["flow_run_name"])
    summary.task_runner = type(FlowRunContext.get().task_runner).__name__
    summary.prefect = _prefect_used()
    if dry_run:
        return Completed(message=f"dry run: {len(the_plan.todo)} to compute", data=summary)
    n = len(the_plan.todo)
    log.info(
        "recipe %s: %d targets, %d already derived, %d failed before, %d to do",
        summary.recipe, summary.targets, len(the_plan.done), len(the_plan.known_failures), n,
    )  # fmt: skip
    cat = Catalog(catalog)
    summary.start(os.getpid(), socket.gethostname())
    save_run(cat, summary)
    progress = _Progress(summary.recipe, n)
    # The report streams: each batch's targets go to it as the batch is committed, with the
    # player data its worker encoded (so memory stays one batch's, and no clip is read twice).
    writer = run_writer(cat, summary) if report and n else None
    work = _batches(catalog, the_plan, batch_size or batch_size_for(n, workers), players=writer is not None)
    try:
        for row in summary.rows:
            if row.status == FAILED_BEFORE:
                _log_row(log, row)
                if writer is not None:
                    add_target(writer, summary.recipe, row, {})
        done: queue.SimpleQueue = queue.SimpleQueue()
        with _ctrl_c_into(done):
            for fut in _in_flight(work, workers, done):
                outcomes = fut.result()
                # A batch a full disk stopped: what it computed is committed, then the run stops.
                fault = next((o.fault for o in outcomes if o.fault), None)
                outcomes = [o for o in outcomes if not o.fault]
                ids = commit_patiently(
                    cat, the_plan, outcomes, info, on_wait=lambda w: log.warning("%s; trying again", w)
                )
                for o in outcomes:
                    row = summary.add(o, ids.get(o.job.target), the_plan.name_of(o.job.target))
                    _log_row(log, row)
                    if writer is not None:
                        add_target(writer, summary.recipe, row, o.extra or {})
                save_run(cat, summary)  # what is committed is on record, whatever happens next
                _release(fut, outcomes)
                progress.advance(len(outcomes))
                if fault is not None:
                    raise DiskFull.said(fault)
    except BaseException as e:
        _abandon(cat, summary, writer, e)
        raise
    summary.finish(report=str(writer.close()) if writer is not None else None)
    progress.advance(0, final=True)
    _publish(cat, summary, catalog)
    return final_state(summary)


# How many failed targets a state's message names (the run's table artifact lists them all).
NAMED_IN_MESSAGE = 3


def target_warnings(row: RunRow) -> list[str]:
    """What makes a target's result suspect, one short line each (empty for a failed target or
    one derived before this run), by the one definition the index's ``warnings`` column and the
    HTML report use (``engine.flags``)."""
    if row.status not in (COMPUTED, CACHED):
        return []
    return [line for _, line in flags.warnings({k: getattr(row, k) for k in ROW_METRICS})]


def _shown_name(row: RunRow) -> str:
    return printable(row.name or row.target)


def _log_row(log, row: RunRow) -> None:
    """A target's line in the run's logs on the server: ERROR if it failed, WARNING if its
    result has a warning, nothing otherwise (the table artifact lists every target)."""
    if row.status in (FAILED, FAILED_BEFORE):
        again = " (failed before; --retry-failed tries it again)" if row.status == FAILED_BEFORE else ""
        log.error("failed %s (%s): %s%s", _shown_name(row), row.target, printable(row.reason or "?"), again)
    elif warns := target_warnings(row):
        log.warning("warning %s (%s): %s", _shown_name(row), row.target, printable("; ".join(warns)))


def final_state(summary: RunSummary) -> State:
    """The enrich run's final state, its data the summary: Failed naming how many targets
    failed and the first few by name; else Completed with the counts, and how many targets
    have a warning."""
    counts = f"{summary.computed} computed, {summary.cached} from cache, {summary.skipped} already derived"
    failed = [r for r in summary.rows if r.status in (FAILED, FAILED_BEFORE)]
    if failed:
        names = ", ".join(_shown_name(r) for r in failed[:NAMED_IN_MESSAGE])
        more = f" and {len(failed) - NAMED_IN_MESSAGE} more" if len(failed) > NAMED_IN_MESSAGE else ""
        message = f"{len(failed)} of {summary.targets} target(s) failed: {names}{more} ({counts})"
        return Failed(message=message, data=summary)
    warned = sum(1 for r in summary.rows if target_warnings(r))
    return Completed(message=counts + (f"; {warned} target(s) with warnings" if warned else ""), data=summary)


def summary_of(state: State):
    """What a flow run returned (``return_state=True``), whether its state is Completed or
    Failed: a run that ends Failed on failed targets still returns its summary. A run that
    raised raises the same exception here."""
    result = state.result(raise_on_failure=False)
    if isinstance(result, BaseException):
        raise result
    return result


def _name_subflow_task(name: str) -> None:
    """Name the task run that stands for this run in its parent's (the nightly's) task list:
    Prefect names it ``enrich-0``, ``enrich-1`` and so on."""
    parent = FlowRunContext.get().flow_run.parent_task_run_id
    if parent is not None:
        with get_client(sync_client=True) as client:
            client.set_task_run_name(parent, name)


class _Progress:
    """The run's progress: a Prefect progress artifact and the in-process listeners."""

    def __init__(self, recipe: str, total: int):
        self.recipe, self.total, self.done = recipe, total, 0
        self.id = create_progress_artifact(progress=0.0, description=f"enrich {recipe}")
        _progress(0, total, recipe)

    def advance(self, n: int, final: bool = False) -> None:
        self.done += n
        share = 100.0 if final else 100.0 * self.done / max(self.total, 1)
        update_progress_artifact(artifact_id=self.id, progress=share)
        if not final:
            _progress(self.done, self.total, self.recipe)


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


_INTERRUPT = object()  # put among the completed batches by a Ctrl-C (``_ctrl_c_into``)


@contextlib.contextmanager
def _ctrl_c_into(done: queue.SimpleQueue) -> Iterator[None]:
    """A Ctrl-C while the batches run is raised (KeyboardInterrupt) where the flow waits for the
    next completed batch (``_in_flight``), not wherever the main thread happens to be: one that
    landed in Prefect's submit came out of pydantic as a PydanticSerializationError traceback
    (status 1), and a commit under way ends first. A second Ctrl-C raises at once (a commit
    waiting for another writer's lock). Only where Ctrl-C raises KeyboardInterrupt (the main
    thread, SIGINT not ignored)."""
    if threading.current_thread() is not threading.main_thread() or (
        signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield
        return

    def ctrl_c(*_) -> None:
        signal.signal(signal.SIGINT, previous)
        done.put(_INTERRUPT)  # SimpleQueue.put is reentrant: safe in a signal handler

    previous = signal.signal(signal.SIGINT, ctrl_c)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _in_flight(work: list[Callable], workers: int, done: queue.SimpleQueue | None = None) -> Iterator:
    """Submit the batches a few at a time (two per worker) and yield each future as it
    completes. Not all at once: a finished future keeps its result (for a process pool, the
    pickled batch) for as long as anything holds it, so a flow that mapped every batch up
    front would hold them all to the end and its memory would grow with the number of
    targets. Completion comes through a queue, not ``as_completed``: each of its generators
    leaves callbacks on the futures still pending, and those chain every finished future to
    the pending ones, so none would be freed either. ``done``: that queue (a Ctrl-C comes
    through it too, ``_ctrl_c_into``)."""
    done = queue.SimpleQueue() if done is None else done
    todo = iter(work)
    running = 0

    def start(submit: Callable) -> None:
        submit().add_done_callback(done.put)

    for batch in itertools.islice(todo, 2 * max(workers, 1)):
        start(batch)
        running += 1
    while running:
        fut = done.get()
        if fut is _INTERRUPT:
            raise KeyboardInterrupt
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


def _publish(cat: Catalog, summary: RunSummary, catalog: str) -> None:
    """Artifacts for the Prefect UI (a table of targets by name, the summary, a link to the
    report), and the run's record in CAT/runs/ (for reports). Their keys name the recipe and
    the catalog (``catalog_key``): runs of one recipe over two catalogs keep apart."""
    table = []
    for r in summary.to_dict()["rows"]:
        name = r.pop("name")
        table.append({"name": name, **{k: ("" if v is None else v) for k, v in r.items()}})
    key = f"enrich-{key_part(summary.recipe)}-{catalog_key(catalog)}"
    create_table_artifact(table=table, key=key, description=f"enrich {summary.recipe}: targets by name")
    path = save_run(cat, summary)
    if summary.report:
        create_link_artifact(
            link=Path(summary.report).resolve().as_uri(),
            link_text=f"report of {summary.recipe} ({Path(summary.report).parent.name})",
            key=key + "-report",
            description="the run's HTML report (a folder that opens offline, on the machine that ran it)",
        )
    create_markdown_artifact(
        markdown=(
            f"**{summary.recipe}**: {summary.computed} computed, {summary.cached} cached, "
            f"{summary.skipped} already derived, {summary.failed} failed.\n\nRun record: `{path}`"
            + (f"\n\nReport: `{summary.report}`" if summary.report else "")
        ),
        key=key + "-summary",
    )


# Plans made by the caller of ``run_enrich``, by id, for the flow it runs in this process. A Plan
# holds a row per target (~1.5 KB each) and flow parameters are posted to and stored by the
# Prefect API, so a run of thousands of targets would send megabytes; the API sees only the id.
# A flow run that finds no plan under its id (a retry started from the UI) plans again.
_PLANS: dict[str, Plan] = {}


def run_enrich(catalog: Path, recipe: str | dict, runner, plan: Plan | None = None, **params) -> RunSummary:
    """The enrich flow on ``runner`` (``flows.runners.task_runner``), from a command line:
    its Prefect API and the runner's workers end with this process (``catalog.lifeline``), the
    run is tagged ``enrich``. ``plan``: the recipe's plan, made already (the flow uses it as it
    is); ``params``: the flow's other parameters."""
    from catalog.lifeline import supervise

    # Prefect's state lives in the catalog too: on a read-only one its API would not start.
    Catalog(catalog).check_writable()
    supervise()  # Prefect's temporary API and the runner's workers end with this process
    name = plan.recipe.name if plan is not None else recipe_of(recipe).name
    plan_id = None
    if plan is not None:
        plan_id = uuid.uuid4().hex
        _PLANS[plan_id] = plan
    try:
        use_local_api(runner)
        with tags(*run_tags(name, catalog, "enrich")):
            state = enrich.with_options(task_runner=runner)(
                str(catalog), recipe, plan_id=plan_id, return_state=True, **params
            )
        return summary_of(state)
    finally:
        _PLANS.pop(plan_id or "", None)


# A deployment (``mana serve``, prefect.yaml) runs the flow as decorated: on processes, which
# start only if some recipe has work.
@flow(name="nightly", flow_run_name=_nightly_run_name, task_runner=task_runner("processes", None, os.cpu_count() or 2))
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
    _tag_this_run(run_tags("", catalog, "nightly")[1])  # a deployment's run has its own tags only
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


def _tag_this_run(tag: str) -> None:
    """Add ``tag`` to this flow run's tags on the server, if it lacks it (a deployment's
    tags are fixed when it is made: prefect.yaml cannot know the catalog of the parameters)."""
    run = FlowRunContext.get().flow_run
    if tag not in run.tags:
        with get_client(sync_client=True) as client:
            client.update_flow_run(run.id, tags=[*run.tags, tag])
