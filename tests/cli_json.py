"""Reading the CLI's ``--format json`` outputs as a script would (mana/jsonout.py): check the
schema version first, then take the rest."""

from __future__ import annotations

import json

SCHEMA_VERSION = 1  # the version these tests read; mana.jsonout.SCHEMA_VERSION must match


def versioned(text: str) -> dict:
    """A JSON output that is an object: its ``schema_version`` checked."""
    out = json.loads(text)
    assert isinstance(out, dict) and out.get("schema_version") == SCHEMA_VERSION, text[:200]
    return out


def json_rows(text: str) -> list:
    """The rows of a list output (``query``, ``sql``, ``runs``): ``{"schema_version": 1, "rows": [...]}``."""
    out = versioned(text)
    assert set(out) == {"schema_version", "rows"} and isinstance(out["rows"], list), text[:200]
    return out["rows"]
