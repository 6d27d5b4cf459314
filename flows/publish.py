"""What an enrich run says of itself: its final state, its log lines, its progress, its
artifacts in the Prefect UI, and what made its B' (``run_info``).
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from prefect import runtime
from prefect.artifacts import (
    create_link_artifact,
    create_markdown_artifact,
    create_progress_artifact,
    create_table_artifact,
    update_progress_artifact,
)
from prefect.states import Completed, Failed, State

from catalog import Catalog
from catalog.runs import CACHED, COMPUTED, FAILED, FAILED_BEFORE, ROW_METRICS, RunRow, RunSummary, save_run
from engine import flags
from engine.errors import printable
from flows.names import catalog_key, key_part
from flows.scheduler import tell_progress


def prefect_used() -> dict:
    """Which Prefect API this run reports to, as ``mana`` chose it (``flows.prefect_env``), or as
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


def run_info() -> dict:
    """What made this run's B' (each derived row keeps it): the flow run, mana, its commit."""
    return {
        "flow_run_id": str(runtime.flow_run.id) if runtime.flow_run.id else None,
        "flow_run_name": runtime.flow_run.name,
        "deployment_name": runtime.deployment.name,
        "mana_version": _mana_version(),
        "git_commit": git_commit(),
    }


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


def log_row(log, row: RunRow) -> None:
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


class Progress:
    """The run's progress: a Prefect progress artifact and the in-process listeners."""

    def __init__(self, recipe: str, total: int):
        self.recipe, self.total, self.done = recipe, total, 0
        self.id = create_progress_artifact(progress=0.0, description=f"enrich {recipe}")
        tell_progress(0, total, recipe)

    def advance(self, n: int, final: bool = False) -> None:
        self.done += n
        share = 100.0 if final else 100.0 * self.done / max(self.total, 1)
        update_progress_artifact(artifact_id=self.id, progress=share)
        if not final:
            tell_progress(self.done, self.total, self.recipe)


def publish(cat: Catalog, summary: RunSummary, catalog: str) -> None:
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
