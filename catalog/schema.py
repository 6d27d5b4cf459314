"""The index's explicit, versioned pyarrow schema (one row per clip; see catalog/README.md)."""

from __future__ import annotations

import pyarrow as pa

INDEX_VERSION = "1"

PARENT = pa.struct(
    [
        pa.field("role", pa.string()),  # "a", "a_prime" or "b"
        pa.field("pair", pa.int32()),  # which example pair (0 for b)
        pa.field("clip_id", pa.string()),
        pa.field("digest", pa.string()),
    ]
)

INDEX_SCHEMA = pa.schema(
    [
        pa.field("clip_id", pa.string(), nullable=False),
        pa.field("digest", pa.string(), nullable=False),
        pa.field("kind", pa.string(), nullable=False),  # "captured" | "derived"
        pa.field("skeleton_id", pa.string(), nullable=False),
        pa.field("shard", pa.string(), nullable=False),
        pa.field("joints", pa.int32(), nullable=False),
        pa.field("channels", pa.int32(), nullable=False),
        pa.field("frames", pa.int32(), nullable=False),
        pa.field("fps", pa.float64(), nullable=False),
        pa.field("duration", pa.float64(), nullable=False),  # seconds
        pa.field("tags", pa.list_(pa.string()), nullable=False),
        pa.field("source", pa.string()),  # absolute path of the ingested file (captured)
        pa.field("replaces", pa.string()),  # clip earlier ingested from the same source path
        pa.field("ingested_at", pa.timestamp("us", tz="UTC"), nullable=False),
        pa.field("batch", pa.string(), nullable=False),  # the commit that added the row
        # provenance of derived clips (null for captured)
        pa.field("recipe", pa.string()),
        pa.field("derivation_key", pa.string()),  # content key of (recipe, params, engine, inputs)
        pa.field("parents", pa.list_(PARENT)),
        pa.field("params", pa.string()),  # JSON
        pa.field("engine_version", pa.string()),
        pa.field("mana_version", pa.string()),
        pa.field("git_commit", pa.string()),
        pa.field("flow_run_id", pa.string()),
        pa.field("flow_run_name", pa.string()),
        pa.field("deployment_name", pa.string()),
        pa.field("created_at", pa.timestamp("us", tz="UTC")),
        # quality metrics of derived clips
        pa.field("fit_residual", pa.float64()),
        pa.field("length_ratio", pa.float64()),
        pa.field("contacts", pa.int32()),  # foot contacts found on B (footskate cleanup, §3.7)
        pa.field("foot_slide_before", pa.float64()),  # planted-foot sliding before cleanup, cm per contact frame
        pa.field("foot_slide_after", pa.float64()),  # … after cleanup, cm per contact frame
        pa.field("foot_slide_total_after", pa.float64()),  # … after cleanup, total cm over the clip
        pa.field("penetration_after", pa.float64()),  # deepest foot joint below the floor after cleanup, cm
        pa.field("cleanup_max_joint_change", pa.float64()),  # largest joint rotation change by cleanup, degrees
        # Added later in version 1 (nullable, so parts written before them read with nulls):
        pa.field("foot_slide_own_before", pa.float64()),  # sliding on contacts detected on B' itself, cm/frame
        pa.field("foot_slide_own_after", pa.float64()),  # … after cleanup
        pa.field("pair_scores", pa.string()),  # JSON list, one object per example pair (engine/pairs.py)
        pa.field("excluded_pairs", pa.list_(pa.int32())),  # example pairs left out of the fit
        pa.field("verdict", pa.string()),  # one line when an input looks unfit, else ""
    ],
    metadata={"mana.index.version": INDEX_VERSION},
)

COLUMNS = tuple(INDEX_SCHEMA.names)

# The quality columns of derived clips, filled from the engine's diagnostics of the same name
# (``pair_scores``, a list of dicts there, is stored as JSON).
QUALITY = (
    "fit_residual",
    "length_ratio",
    "contacts",
    "foot_slide_before",
    "foot_slide_after",
    "foot_slide_total_after",
    "penetration_after",
    "cleanup_max_joint_change",
    "foot_slide_own_before",
    "foot_slide_own_after",
    "pair_scores",
    "excluded_pairs",
    "verdict",
)
