"""Prefect tasks for enrichment: thin wrappers over catalog.enrich.

Tasks take the catalog's path, never an open catalog or HDF5 handle, so they run the same on
a thread, a local process or a remote Dask worker. ``NO_CACHE``: caching is by content key
inside ``compute_batch`` (catalog/cache.py), never Prefect's hashing of arguments.
"""

from __future__ import annotations

from prefect import task
from prefect.cache_policies import NO_CACHE

from catalog import Catalog
from catalog.enrich import Job, Outcome, Plan, compute_batch, prepare
from catalog.recipes import Recipe
from engine.errors import EngineError
from engine.motion import Motion
from viz.report import EncodedClip, VizError, encode_target


@task(name="plan-recipe", cache_policy=NO_CACHE)
def plan_recipe(catalog_root: str, recipe: Recipe, retry_failed: bool = False) -> Plan:
    return prepare(Catalog(catalog_root), recipe, retry_failed)


@task(name="analogize-batch", cache_policy=NO_CACHE)
def analogize_batch(
    catalog_root: str, recipe: Recipe, pairs: list[tuple[str, str]], jobs: list[Job], players: bool = False
) -> list[Outcome]:
    """``players``: also encode each target's B and B' for the run report, here, where their
    kinematics are already computed (``Outcome.extra``)."""
    return compute_batch(catalog_root, recipe, pairs, jobs, extra=_players if players else None)


def _players(b: Motion | None, b_prime: Motion | None) -> dict[str, EncodedClip | None]:
    try:
        return encode_target(b, b_prime)
    except (VizError, EngineError):  # a clip the player cannot show: the report lists the target without it
        return {}
