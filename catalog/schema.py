"""The index's explicit, versioned pyarrow schema (one row per clip; see catalog/README.md)."""

from __future__ import annotations

import pyarrow as pa

from engine.descriptor import DESCRIPTOR_VERSION, LENGTH

STYLE_SCORE_VERSION = "1"  # the definition of ``style_score`` (catalog/style_score.py): bump when it changes

INDEX_VERSION = "1"

PARENT = pa.struct(
    [
        pa.field("role", pa.string()),  # "a", "a_prime" or "b"
        pa.field("pair", pa.int32()),  # which example pair (0 for b)
        pa.field("clip_id", pa.string()),
        pa.field("digest", pa.string()),
    ]
)


def column(name: str, kind: pa.DataType, description: str, unit: str | None = None, nullable: bool = True) -> pa.Field:
    """An index column, carrying its meaning (and unit, where it has one) in the Parquet field
    metadata: a part read by any Parquet tool says what each column holds (catalog/README.md,
    "Index"). Lengths are in the file's own unit (``file``: cm in the Bandai Namco set), as the
    shards' ``units`` attribute says."""
    meta = {"description": description} | ({"unit": unit} if unit else {})
    return pa.field(name, kind, nullable=nullable, metadata=meta)


INDEX_SCHEMA = pa.schema(
    [
        column("clip_id", pa.string(), "content id: 'c' + the digest's first 16 hex digits", nullable=False),
        column("digest", pa.string(), "SHA-256 of skeleton, OFFSETs, channel data and frame time", nullable=False),
        column("kind", pa.string(), "'captured' (ingested) or 'derived' (made by a recipe)", nullable=False),
        column("skeleton_id", pa.string(), "the skeleton file in skeletons/", nullable=False),
        column("shard", pa.string(), "the file in shards/ holding the clip", nullable=False),
        column("joints", pa.int32(), "joints of the skeleton", nullable=False),
        column("channels", pa.int32(), "channels per frame", nullable=False),
        column("frames", pa.int32(), "frames of the clip", nullable=False),
        column("fps", pa.float64(), "frames per second, rounded as a person writes it", "Hz", nullable=False),
        column("duration", pa.float64(), "frames x frame time", "s", nullable=False),
        column("tags", pa.list_(pa.string()), "key:value tags", nullable=False),
        column("source", pa.string(), "captured: absolute path of the ingested file, its folder resolved"),
        column("replaces", pa.string(), "captured: the clip earlier ingested from the same source path"),
        column("ingested_at", pa.timestamp("us", tz="UTC"), "when the row was committed", "UTC", nullable=False),
        column("batch", pa.string(), "the commit that added the row (names its shard and index part)", nullable=False),
        # provenance of derived clips (null for captured)
        column("recipe", pa.string(), "derived: the recipe that made it first"),
        column("derivation_key", pa.string(), "derived: SHA-256 of recipe, engine settings and version, inputs"),
        column("parents", pa.list_(PARENT), "derived: A, A' (one per example pair) and B, by role"),
        column("params", pa.string(), "derived: the engine parameters (JSON)"),
        column("engine_version", pa.string(), "derived: the engine version that made it"),
        column("mana_version", pa.string(), "derived: mana's installed version"),
        column("git_commit", pa.string(), "derived: the checkout's HEAD or MANA_GIT_COMMIT"),
        column("flow_run_id", pa.string(), "derived: the Prefect flow run"),
        column("flow_run_name", pa.string(), "derived: the Prefect flow run's name"),
        column("deployment_name", pa.string(), "derived: the Prefect deployment"),
        column("created_at", pa.timestamp("us", tz="UTC"), "derived: when it was made", "UTC"),
        # quality metrics of derived clips
        column("fit_residual", pa.float64(), "derived: RMS misfit of the examples, per-DOF standard deviations"),
        column("length_ratio", pa.float64(), "derived: frames(B') / frames(B)"),
        column("contacts", pa.int32(), "derived: foot contacts found on B (footskate cleanup, paper 3.7)"),
        column("foot_slide_before", pa.float64(), "derived: planted-foot sliding before cleanup", "file/frame"),
        column("foot_slide_after", pa.float64(), "derived: planted-foot sliding after cleanup", "file/frame"),
        column("foot_slide_total_after", pa.float64(), "derived: planted-foot sliding after cleanup, total", "file"),
        column("penetration_after", pa.float64(), "derived: deepest foot joint below the floor after cleanup", "file"),
        column("cleanup_max_joint_change", pa.float64(), "derived: largest joint rotation change by cleanup", "deg"),
        # Added later in version 1 (nullable, so parts written before them read with nulls):
        column(
            "foot_slide_own_before", pa.float64(), "derived: sliding on contacts on B' itself, before", "file/frame"
        ),
        column("foot_slide_own_after", pa.float64(), "derived: sliding on contacts on B' itself, after", "file/frame"),
        column("pair_scores", pa.string(), "derived: one JSON object per example pair (engine/pairs.py)"),
        column("excluded_pairs", pa.list_(pa.int32()), "derived: example pairs left out of the fit"),
        column("verdict", pa.string(), "derived: one line when an input looks unfit, else empty"),
        column("name", pa.string(), "readable: the source file's stem, or \"<B's name> -> <recipe>\""),
        column("frame_time", pa.float64(), "seconds per frame, exactly as the BVH gives it", "s"),
        column(
            "warnings",
            pa.list_(pa.string()),
            "derived: why its numbers make it suspect (engine/flags.py NAMES: fit_residual, "
            "cleanup_max_joint_change, length_ratio, verdict); empty when none, null in parts from before",
        ),
        column(
            "descriptor",
            pa.list_(pa.float32(), LENGTH),
            f"motion descriptor (engine/descriptor.py): {LENGTH} values, the content part then the style part; "
            "null when it could not be computed (fsck --repair adds it as a descriptor record)",
        ),
        column("descriptor_version", pa.string(), "the definition of `descriptor` (DESCRIPTOR_VERSION)"),
        column(
            "style_score",
            pa.float64(),
            "derived: how much more it looks like the recipe's style: tag than like B's, by the catalog's "
            "style classifier (catalog/style_score.py): 0 like B's style, 1 like the target's; null without "
            "a style tag on both, or captures of both styles, and in parts from before",
        ),
    ],
    metadata={
        "mana.index.version": INDEX_VERSION,
        "mana.descriptor.version": DESCRIPTOR_VERSION,
        "mana.style_score.version": STYLE_SCORE_VERSION,
    },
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
        table.column(f.name).cast(f.type) if f.name in table.column_names else pa.nulls(n, f.type) for f in INDEX_SCHEMA
    ]
    return pa.Table.from_arrays(cols, schema=INDEX_SCHEMA)


# A derivation record: a second (third, …) derivation of a clip already in the index — another
# recipe or run made the same B' (same digest, so the same clip id). Rows are never rewritten,
# so its recipe, tags and lineage are recorded beside the row, in the batch's
# derivations/derivations-<batch>.parquet (catalog/README.md, "Derivation records").
DERIVATIONS_VERSION = "1"

DERIVATION_SCHEMA = pa.schema(
    [
        column("clip_id", pa.string(), "the clip in the index this derivation made again", nullable=False),
        column("digest", pa.string(), "that clip's digest, as this derivation computed it", nullable=False),
        column("derivation_key", pa.string(), "SHA-256 of recipe, engine settings and version, inputs", nullable=False),
        column("recipe", pa.string(), "the recipe of this derivation", nullable=False),
        column("tags", pa.list_(pa.string()), "the tags this derivation gives the clip", nullable=False),
        column("parents", pa.list_(PARENT), "A, A' (one per example pair) and B, by role", nullable=False),
        column("params", pa.string(), "the engine parameters (JSON)", nullable=False),
        column("engine_version", pa.string(), "the engine version"),
        column("mana_version", pa.string(), "mana's installed version"),
        column("git_commit", pa.string(), "the checkout's HEAD or MANA_GIT_COMMIT"),
        column("flow_run_id", pa.string(), "the Prefect flow run"),
        column("flow_run_name", pa.string(), "the Prefect flow run's name"),
        column("deployment_name", pa.string(), "the Prefect deployment"),
        column("name", pa.string(), 'readable: "<B\'s name> -> <recipe>"'),
        column("created_at", pa.timestamp("us", tz="UTC"), "when it was made", "UTC", nullable=False),
        column("batch", pa.string(), "the commit that added the record (its shard and index part)", nullable=False),
    ],
    metadata={"mana.derivations.version": DERIVATIONS_VERSION},
)

# What a derivation record copies from the staged row of its B' (all its columns but ``batch``).
DERIVATION_FIELDS = tuple(n for n in DERIVATION_SCHEMA.names if n != "batch")


# A descriptor record: a clip's descriptor computed after its row was committed (by `mana fsck
# --repair`, for a row without one or with one of another version). Rows are never rewritten,
# so it is kept beside them in descriptors/descriptors-<batch>.parquet; readers take a clip's
# newest record of the current version over its row's (catalog/descriptors.py).
DESCRIPTOR_RECORD_SCHEMA = pa.schema(
    [
        column("clip_id", pa.string(), "the clip in the index", nullable=False),
        column("digest", pa.string(), "the digest of the data it was computed from", nullable=False),
        column("descriptor", pa.list_(pa.float32(), LENGTH), "the descriptor (engine/descriptor.py)", nullable=False),
        column("descriptor_version", pa.string(), "its definition (DESCRIPTOR_VERSION)", nullable=False),
        column("created_at", pa.timestamp("us", tz="UTC"), "when it was computed", "UTC", nullable=False),
        column("batch", pa.string(), "the commit that added the record", nullable=False),
    ],
    metadata={"mana.descriptor.version": DESCRIPTOR_VERSION},
)


# A tag-edit record: tags added to and removed from a clip after its row was committed (`mana
# tag`). Rows are never rewritten, so each edit is kept beside them in
# tag_edits/tag_edits-<batch>.parquet; readers apply a clip's edits in the order they were made
# (catalog/tagedits.py).
TAG_EDIT_SCHEMA = pa.schema(
    [
        column("clip_id", pa.string(), "the clip in the index", nullable=False),
        column("digest", pa.string(), "that clip's digest", nullable=False),
        column("added", pa.list_(pa.string()), "key:value tags the edit adds", nullable=False),
        column("removed", pa.list_(pa.string()), "key:value tags the edit removes", nullable=False),
        column("user", pa.string(), "who made the edit ($USER, else the login name)", nullable=False),
        column("via", pa.string(), "what made it: 'mana tag' or 'mana tag --accept'", nullable=False),
        column("note", pa.string(), "why, as given by --note (or the accepted suggestion's confidence)"),
        column("created_at", pa.timestamp("us", tz="UTC"), "when the edit was made (its order)", "UTC", nullable=False),
        column("batch", pa.string(), "the commit that added the record", nullable=False),
    ]
)

# A suggestion record: a tag `mana suggest-tags` proposes for a clip lacking one of its key,
# by the clip's nearest labelled neighbours (catalog/suggest.py). Kept apart from the tags:
# readers show the newest per clip and key as `suggested_tags` until the clip has a tag of the key.
SUGGESTION_SCHEMA = pa.schema(
    [
        column("clip_id", pa.string(), "the clip in the index", nullable=False),
        column("digest", pa.string(), "that clip's digest", nullable=False),
        column("key", pa.string(), "the tag key: 'content' or 'style'", nullable=False),
        column("tag", pa.string(), "the key:value tag proposed", nullable=False),
        column("confidence", pa.float64(), "distance-weighted vote share of the neighbours, in (0, 1]", nullable=False),
        column("neighbours", pa.list_(pa.string()), "the labelled clips that voted, nearest first", nullable=False),
        column("created_at", pa.timestamp("us", tz="UTC"), "when it was computed", "UTC", nullable=False),
        column("batch", pa.string(), "the commit that added the record", nullable=False),
    ]
)

SUGGESTED_TAG = pa.struct([pa.field("tag", pa.string()), pa.field("confidence", pa.float64())])
