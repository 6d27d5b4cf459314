"""Writing derived clips (B') with their provenance (used by the pipeline)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from engine import ENGINE_VERSION
from engine.flags import warning_names
from engine.motion import Motion

from .creation import utc_now
from .describe import derived_name, nominal_fps
from .descriptors import columns_of
from .identity import StagedClip, clip_id_of, motion_digest, skeleton_id
from .schema import DERIVATION_FIELDS, QUALITY, STYLE_SCORE_VERSION
from .store import Catalog


@dataclass(frozen=True)
class Parent:
    role: str  # "a", "a_prime" or "b"
    clip_id: str
    digest: str
    pair: int = 0


@dataclass
class DerivedClip:
    """A B' to add: the motion, where it came from, and how good it is.

    ``set_tags`` are the recipe's output tags (``style:elderly``): each replaces B's tag with
    the same key. ``run`` carries what made it, as the caller knows it: the Prefect flow run
    id/name and deployment name, and the mana version and git commit
    (``flow_run_id``, ``flow_run_name``, ``deployment_name``, ``mana_version``, ``git_commit``).
    """

    motion: Motion
    parents: list[Parent]
    recipe: str
    params: dict
    b_tags: list[str]
    set_tags: list[str] = field(default_factory=list)
    metrics: dict[str, float | None] = field(default_factory=dict)
    run: dict[str, str | None] = field(default_factory=dict)
    derivation_key: str | None = None
    b_name: str | None = None  # B's readable name (its row's ``name``); B's clip id if it has none
    style_score: float | None = None  # catalog/style_score.py: None when there is none
    # The example pairs by number, ids and names, each with the weight it had in B''s fit,
    # heaviest first (catalog/examplesets.py, ``weighted_pairs``): kept in the provenance.
    example_pairs: list[dict] = field(default_factory=list)
    described: dict | None = None  # the motion's ``columns_of``, when its maker already has them


def derived_tags(b_tags: list[str], set_tags: list[str], recipe: str) -> list[str]:
    """B's tags with the recipe's applied, plus ``kind:derived`` and ``recipe:<name>``."""
    override = {t.partition(":")[0]: t for t in [*set_tags, "kind:derived", f"recipe:{recipe}"]}
    kept = [t for t in b_tags if t.partition(":")[0] not in override]
    return sorted(set(kept) | set(override.values()))


def stage_derived(item: DerivedClip) -> StagedClip:
    digest = motion_digest(item.motion)
    now = utc_now()
    m = item.motion
    row = {
        "clip_id": clip_id_of(digest),
        "digest": digest,
        "kind": "derived",
        "skeleton_id": skeleton_id(m.skeleton),
        "joints": m.skeleton.n_joints,
        "channels": m.skeleton.n_channels,
        "frames": m.n_frames,
        "fps": nominal_fps(m.frame_time),
        "duration": m.n_frames * m.frame_time,
        "tags": derived_tags(item.b_tags, item.set_tags, item.recipe),
        "ingested_at": now,
        "created_at": now,
        "recipe": item.recipe,
        "derivation_key": item.derivation_key,
        "parents": [{"role": p.role, "pair": p.pair, "clip_id": p.clip_id, "digest": p.digest} for p in item.parents],
        "params": json.dumps(item.params, sort_keys=True),
        "engine_version": ENGINE_VERSION,
        "mana_version": item.run.get("mana_version"),
        "git_commit": item.run.get("git_commit"),
        "flow_run_id": item.run.get("flow_run_id"),
        "flow_run_name": item.run.get("flow_run_name"),
        "deployment_name": item.run.get("deployment_name"),
        **{k: item.metrics.get(k) for k in QUALITY},
        "name": derived_name(item.b_name or _b_id(item), item.recipe),
        "frame_time": float(m.frame_time),
        "style_score": item.style_score,
        **(item.described if item.described is not None else columns_of(m)),
    }
    row["warnings"] = warning_names(row)  # decided once, at commit (engine/flags.py): queryable
    if row["pair_scores"] is not None and not isinstance(row["pair_scores"], str):
        row["pair_scores"] = json.dumps(row["pair_scores"], sort_keys=True)
    provenance = {k: v for k, v in row.items() if k not in ("ingested_at", "created_at")}
    provenance["created_at"] = now.isoformat()
    provenance["params"] = item.params
    provenance["style_score_version"] = STYLE_SCORE_VERSION
    provenance["example_pairs"] = item.example_pairs
    # A B' without a derivation key (made outside a recipe's plan) is not a derivation to record.
    derivation = {k: row[k] for k in DERIVATION_FIELDS} if item.derivation_key else None
    return StagedClip(row=row, motion=m, provenance=json.dumps(provenance, sort_keys=True), derivation=derivation)


def _b_id(item: DerivedClip) -> str:
    return next((p.clip_id for p in item.parents if p.role == "b"), "derived")


def stage_all(items: list[DerivedClip]) -> list[StagedClip]:
    """The clips' index rows and provenance, ready for ``Catalog.commit`` (``row["clip_id"]``
    is each B''s id, whether the commit adds it or finds it there)."""
    return [stage_derived(i) for i in items]


def add_derived(catalog: Catalog, items: list[DerivedClip]) -> list[dict]:
    """Commit B' clips in one batch; returns the rows added (a B' already present gets a
    derivation record instead, when its derivation key is new: catalog/derivations.py)."""
    return catalog.commit(stage_all(items))
