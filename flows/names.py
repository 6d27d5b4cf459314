"""What a run is called on the Prefect server: its name, its tags, its artifacts' keys.

Names say the recipe and the local time (``style-elderly 2026-12-15 02:00``); a deployment's
nightly runs say which deployment made them, and are named while they wait
(``name_scheduled_runs``).
"""

from __future__ import annotations

import hashlib
import threading
from datetime import datetime
from pathlib import Path

from prefect import get_client, runtime
from prefect.context import FlowRunContext

from catalog.recipe_parse import recipe_of
from catalog.recipes import RecipeError
from flows.scheduler import PLANS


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


def enrich_flow_run_name() -> str:
    """`style-elderly 2026-12-15 02:00`: the recipe and the local time the run started."""
    params = runtime.flow_run.parameters
    if (given := PLANS.get(params.get("plan_id") or "")) is not None:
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


def nightly_flow_run_name() -> str:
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


def name_subflow_task(name: str) -> None:
    """Name the task run that stands for this run in its parent's (the nightly's) task list:
    Prefect names it ``enrich-0``, ``enrich-1`` and so on."""
    parent = FlowRunContext.get().flow_run.parent_task_run_id
    if parent is not None:
        with get_client(sync_client=True) as client:
            client.set_task_run_name(parent, name)


def tag_this_run(tag: str) -> None:
    """Add ``tag`` to this flow run's tags on the server, if it lacks it (a deployment's
    tags are fixed when it is made: prefect.yaml cannot know the catalog of the parameters)."""
    run = FlowRunContext.get().flow_run
    if tag not in run.tags:
        with get_client(sync_client=True) as client:
            client.update_flow_run(run.id, tags=[*run.tags, tag])
