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
        pa.field("name", pa.string()),  # readable: the source file's stem, or "<B's name> -> <recipe>"
        pa.field("frame_time", pa.float64()),  # seconds per frame, exactly as the BVH gives it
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


def schema_mismatch(schema: pa.Schema) -> str | None:
    """Why a part with this schema is not an index part, or None when it is one.

    A part may lack columns added later in the same version (every one of them nullable: it
    reads with nulls there, catalog/README.md); any other difference — a column the index does
    not have, a type changed, a required column missing — makes it foreign.
    """
    ours = {f.name: f for f in INDEX_SCHEMA}
    if len(set(schema.names)) != len(schema.names):
        return "a column appears twice"
    for f in schema:
        if f.name not in ours:
            return f"column {f.name!r} is not an index column"
        if not f.type.equals(ours[f.name].type):
            return f"column {f.name!r} is {f.type}, not {ours[f.name].type}"
        if f.nullable and not ours[f.name].nullable:
            return f"column {f.name!r} may hold nulls"
    missing = [f.name for f in INDEX_SCHEMA if f.name not in schema.names and not f.nullable]
    if missing:
        return f"required column {missing[0]!r} is missing"
    return None


def conform(table: pa.Table) -> pa.Table:
    """An index part's rows (``schema_mismatch`` is None) in ``INDEX_SCHEMA``: columns added
    since it was written are null."""
    n = table.num_rows
    cols = [
        table.column(f.name).cast(f.type) if f.name in table.column_names else pa.nulls(n, f.type)
        for f in INDEX_SCHEMA
    ]
    return pa.Table.from_arrays(cols, schema=INDEX_SCHEMA)
