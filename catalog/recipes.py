"""A recipe, one enrichment job (its file format and checks: ``recipe_parse.py``), and what
it selects in a catalog: its example pairs and targets (:func:`resolve`), and the derivation key
of each B' it makes.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field

from engine import ENGINE_VERSION
from engine import params as engine_params
from engine.config import AnalogyConfig
from engine.errors import printable

from .errors import CatalogError
from .examplesets import Unpaired, clip_name, counterparts, pair_rows
from .query import select
from .store import Catalog


class RecipeError(CatalogError):
    """A broken recipe: one line naming the recipe and the field."""


@dataclass(frozen=True)
class Recipe:
    name: str
    description: str = ""
    a: tuple[str, ...] = ()
    a_prime: tuple[str, ...] = ()
    pair_by: tuple[str, ...] = ("take",)
    pairs: tuple[tuple[str, str], ...] = ()
    example_exclude: tuple[str, ...] = ()
    target_tags: tuple[str, ...] = ()
    target_any: tuple[str, ...] = ()
    exclude: tuple[str, ...] = ()
    target_kind: str | None = "captured"
    set_tags: tuple[str, ...] = ()
    engine: dict = field(default_factory=dict)
    source: str = "<recipe>"

    def config(self) -> AnalogyConfig:
        return engine_params.make_config(self.engine)

    def params(self) -> dict:
        """The engine settings in full (defaults filled in), by name: what the run records,
        provenance and reports show."""
        return engine_params.values(self.config())


def recipe_error(source: str, where: str, what: str) -> RecipeError:
    """A RecipeError in one line: the recipe ``source``, the field ``where``, what is wrong."""
    # The source is a path or an ad-hoc name: escaped, so the error stays on one line.
    return RecipeError(f"recipe {printable(source)}: {where}: {what}")


@dataclass(frozen=True)
class Resolved:
    """A recipe against a catalog: example pairs and targets as index rows.

    ``targets`` are the targets to enrich; ``counterparts`` the targets the recipe selected that
    are an example A themselves, each with its A' (a captured counterpart: not enriched, only
    reported); ``unpaired`` the example clips its queries found no partner for."""

    recipe: Recipe
    pairs: tuple[tuple[dict, dict], ...]
    targets: tuple[dict, ...]
    counterparts: tuple[tuple[dict, dict], ...] = ()
    unpaired: tuple[Unpaired, ...] = ()

    @property
    def example_digests(self) -> list[list[str]]:
        return [[a["digest"], ap["digest"]] for a, ap in self.pairs]

    def example_pairs(self) -> list[dict]:
        """Each pair as provenance and reports name it: ``pair`` (its number), ``a``,
        ``a_prime`` (clip ids) and ``a_name``, ``a_prime_name``."""
        return [
            {"pair": k, "a": a["clip_id"], "a_prime": ap["clip_id"], "a_name": clip_name(a),
             "a_prime_name": clip_name(ap)}
            for k, (a, ap) in enumerate(self.pairs)
        ]

    def derivation_key(self, target: dict) -> str:
        """Content key of one B': recipe name, engine settings (every one of
        ``engine.params``, see ``key_values``) and version, every example pair's digests (in
        pair order: a changed example set is another key) and the target's digest. Same
        inputs → same key, whatever the files are called."""
        payload = {
            "recipe": self.recipe.name,
            "params": engine_params.key_values(self.recipe.config()),
            "engine_version": ENGINE_VERSION,
            "examples": self.example_digests,
            "target": target["digest"],
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


# A target's row as the plan keeps it (``catalog.enrich.prepare`` and the run's names read
# these): a plan holds one per target for the whole run, and a whole index row as Python
# objects is ~26 KiB with its descriptor, ~2.7 KiB without (bench/RESULTS.md, "Enrich pipeline").
PLAN_KEEPS = ("clip_id", "digest", "kind", "tags", "shard", "skeleton_id", "name", "source", "frames", "fps")


def resolve(catalog: Catalog, recipe: Recipe) -> Resolved:
    """Find the recipe's example pairs and targets; refuse empty queries and examples whose
    skeletons differ (targets on another skeleton fail one by one, later). A target that is an
    example A is set apart with its A' (``Resolved.counterparts``)."""
    table = catalog.clips()  # a clip is selected by the tags of all its derivations
    src = recipe.source
    unpaired: list[Unpaired] = []
    if recipe.pairs:
        pairs = []
        for k, (a, ap) in enumerate(recipe.pairs):
            try:
                pairs.append((catalog.row(a), catalog.row(ap)))
            except CatalogError as e:
                raise recipe_error(src, f"examples.pairs[{k}]", str(e)) from None
    else:
        # Examples found by tags are captures: a B' carries the tags its recipe sets, so a
        # recipe whose targets include takes of its examples' kind would otherwise find its own
        # B' among the A' of its next run, and never be done (a clip named by id may be derived).
        rows_a, rows_ap = (_examples(table, recipe, side) for side in ("a", "a_prime"))
        pairs, unpaired = pair_rows(rows_a, rows_ap, recipe.pair_by)
        if not pairs:
            keys = " and ".join(repr(k) for k in recipe.pair_by)
            raise recipe_error(src, "examples.pair_by", f"no A and A' clips share a {keys} tag value")
    skeletons = {r["skeleton_id"] for p in pairs for r in p}
    if len(skeletons) > 1:
        raise recipe_error(src, "examples", f"example clips have {len(skeletons)} different skeletons")
    targets = select(table, recipe.target_tags, recipe.target_any, kind=recipe.target_kind)
    targets = targets.select([c for c in PLAN_KEEPS if c in targets.column_names])
    excluded = set(recipe.exclude)
    rows = [r for r in targets.to_pylist() if not excluded & set(r["tags"])]
    if not rows:
        raise recipe_error(src, "targets", "query matches no clip")
    todo, have = counterparts(rows, pairs)
    return Resolved(
        recipe=recipe, pairs=tuple(pairs), targets=tuple(todo), counterparts=tuple(have), unpaired=tuple(unpaired)
    )


def _examples(table, recipe: Recipe, side: str) -> list[dict]:
    """The captured clips of the recipe's ``a`` or ``a_prime`` query, less ``examples.exclude``."""
    query, left_out = getattr(recipe, side), set(recipe.example_exclude)
    rows = [r for r in select(table, query, kind="captured").to_pylist() if not left_out & set(r["tags"])]
    if not rows:
        less = f" (less examples.exclude {list(recipe.example_exclude)})" if left_out else ""
        raise recipe_error(recipe.source, f"examples.{side}", f"query {list(query)} matches no clip{less}")
    return rows
