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
        # Added later (nullable: parts written before them read with nulls, see ``conform``):
        pa.field("name", pa.string()),  # readable: the source file's stem, or "<B's name> -> <recipe>"
        pa.field("frame_time", pa.float64()),  # seconds per frame, exactly as the BVH gives it
    ],
    metadata={"mana.index.version": INDEX_VERSION},
)

COLUMNS = tuple(INDEX_SCHEMA.names)

# The typed quality columns of derived clips, filled from the engine's diagnostics of the same name.
QUALITY = (
    "fit_residual",
    "length_ratio",
    "contacts",
    "foot_slide_before",
    "foot_slide_after",
    "foot_slide_total_after",
    "penetration_after",
    "cleanup_max_joint_change",
)


def missing_fields(schema: pa.Schema) -> list[pa.Field] | None:
    """The index fields a part's ``schema`` lacks, or None if it is not the index schema.

    A part written by an earlier mana lacks the columns added since; it is still the index's
    as long as every field it has is the index's own (name, type, nullability) and every one it
    lacks is nullable. Any other field, or a missing required one, makes it foreign.
    """
    mine = {f.name: f for f in INDEX_SCHEMA}
    if len(set(schema.names)) != len(schema.names):
        return None
    if any(f.name not in mine or not f.equals(mine[f.name]) for f in schema):
        return None
    missing = [f for f in INDEX_SCHEMA if f.name not in schema.names]
    return None if any(not f.nullable for f in missing) else missing


def conform(table: pa.Table) -> pa.Table:
    """A part's rows in the index schema: the columns added since it was written are null.
    The caller has checked ``missing_fields(table.schema)`` is not None."""
    n = table.num_rows
    have = set(table.column_names)
    cols = [table.column(f.name) if f.name in have else pa.nulls(n, f.type) for f in INDEX_SCHEMA]
    return pa.Table.from_arrays(cols, schema=INDEX_SCHEMA)
