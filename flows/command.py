"""A run of the pipeline from a command line, owned from its start to its end by one function
(``own_run``; ``run_enrich`` and ``run_nightly`` say which flow).

Its start, once each and in this order: Prefect's temporary API starts, before the command
imports Prefect (``start_first``: it is most of a short run's time, and is not used before
the flow starts; before the command plans, on a catalog's first run); the catalog must be
writable (Prefect's state lives in it too: on a read-only one its temporary API would not
start), the task runner must be one that can be made (said before Prefect is set up),
Prefect's API is chosen and set up (``flows.prefect_env.prefect_environment``, before anything
else imports Prefect), everything started from then on ends with this process
(``catalog.lifeline.supervise``), and the runner is made. Then the command's progress display,
the flow, and its end: the final state read into the run's summary, whether the run Completed
or Failed (``flows.publish.summary_of``).

Nothing here imports Prefect before the environment is set: a command imports this module
first, calls ``start_first``, and plans, before any of that.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flows.scheduler import held

if TYPE_CHECKING:
    from types import ModuleType

    from catalog.enrich import Plan
    from catalog.runs import RunSummary


def start_first(
    catalog: Path, *, unplanned: bool = False, address: str | None = None, verbose: bool = False, **_
) -> None:
    """The first step of a run that will report to Prefect: start the keeper of Prefect's
    temporary API, unless a server is configured (``flows.local_api.start_local_api``); it
    imports Prefect's server meanwhile and writes nothing until the run asks for it.

    Parameters
    ----------
    unplanned : bool
        Called before the command knows there is work: the keeper starts only for a catalog
        whose temporary API never ran (its first run; one with nothing to do, rare, ends the
        keeper before it wrote anything). A rerun, which may have nothing to do, starts nothing
        of Prefect before its plan says there is work. Nothing starts for a folder that is not
        a catalog or cannot be written: the run's own checks say so, in one line.
    address, verbose :
        As for ``own_run`` (its other keywords are taken and ignored).
    """
    from catalog.atomic import creation_refused
    from catalog.marker import CATALOG_MARKER
    from flows.local_api import start_local_api
    from flows.prefect_env import temporary_settings

    if unplanned and not (Path(catalog) / CATALOG_MARKER).is_file():
        return  # not a catalog: the command's own check says so in one line, and nothing starts
    if creation_refused(Path(catalog)) is not None:
        return  # read-only: ``own_run``'s check says so in one line (Prefect would warn that it
        # cannot make its home there), and nothing starts
    home, settings = temporary_settings(catalog, verbose)
    if unplanned and (home / "prefect.db").exists():
        return
    start_local_api(home, settings, address)


def own_run(
    catalog: Path,
    start: Callable[[ModuleType, Any], Any],
    *,
    runner: str = "local",
    address: str | None = None,
    workers: int = 2,
    todo: int | None = None,
    verbose: bool = False,
    display: Callable[[], AbstractContextManager] | None = None,
):
    """Start a run, run its flow, and return what it returned (the data of its final state).

    Parameters
    ----------
    catalog : Path
    start : callable
        ``start(flows.enrich, task_runner)`` calls the flow with ``return_state=True``, and
        returns its state.
    runner, address, workers, todo :
        The task runner (``flows.runners.task_runner``); ``todo``, the targets to compute
        (for ``local`` to choose by), unknown for a nightly run.
    verbose : bool
        Show Prefect's logs.
    display : callable, optional
        The command's progress display, made once Prefect is set up (its label says which
        API the run waits for) and entered before the API is waited for.
    """
    from catalog import Catalog
    from catalog.lifeline import supervise
    from flows.local_api import use_local_api
    from flows.prefect_env import prefect_environment, silence_shutdown_noise
    from flows.runners import check_runner, task_runner

    Catalog(catalog).check_writable()  # before anything imports Prefect, which may make its home there
    check_runner(runner, address)
    prefect_environment(catalog, verbose)
    supervise()  # Prefect's API (started first: a child, it is seen) and the runner's workers end with this one
    the_runner = task_runner(runner, address, workers, todo)
    silence_shutdown_noise()
    import flows.enrich
    from flows.publish import summary_of

    with display() if display is not None else nullcontext():
        use_local_api(the_runner)
        return summary_of(start(flows.enrich, the_runner))


def run_enrich(catalog: Path, recipe: str | dict, plan: Plan, **how) -> RunSummary:
    """The enrich flow on the recipe's ``plan`` (``catalog.enrich.prepare``, made already: the
    flow uses it as it is), tagged ``enrich``. ``how``: ``own_run``'s keywords, and the flow's
    parameters ``batch_size`` and ``retry_failed`` (``workers`` is both)."""
    params = {k: how.pop(k) for k in ("batch_size", "retry_failed") if k in how}
    params["workers"] = how.setdefault("workers", 2)

    def start(flows, runner):
        from prefect import tags

        from flows.names import run_tags

        # The API sees the plan's id only: a Plan holds a row per target (``flows.scheduler.PLANS``).
        with held(plan) as plan_id, tags(*run_tags(plan.recipe.name, catalog, "enrich")):
            one = flows.enrich.with_options(task_runner=runner)
            return one(str(catalog), recipe, plan_id=plan_id, return_state=True, **params)

    return own_run(catalog, start, todo=len(plan.todo), **how)


def run_nightly(catalog: Path, recipes: Path, **how) -> dict:
    """The nightly flow over every recipe in ``recipes``, tagged with the catalog and
    ``nightly``; its state is Failed when a recipe failed, and its summary is returned all the
    same. ``how``: ``own_run``'s keywords, and the flow's ``retry_failed``."""
    params = {"retry_failed": how.pop("retry_failed", False), "workers": how.setdefault("workers", 2)}

    def start(flows, runner):
        from prefect import tags

        with tags(f"catalog:{catalog.resolve().name}", "nightly"):
            return flows.nightly.with_options(task_runner=runner)(
                str(catalog), str(recipes), return_state=True, **params
            )

    return own_run(catalog, start, **how)
