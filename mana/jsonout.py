"""Every ``--format json`` output of the CLI, and the JSON files it writes (``analogize
--report``): an object whose first key is ``schema_version``.

A script checks that number before it reads the rest: it changes when a key is renamed or
removed or its meaning changes (adding a key does not change it). The outputs that are a list
of rows (``query``, ``sql``, ``runs``) are the object ``{"schema_version": N, "rows": [...]}``,
so that every output carries its version the same way, at the top.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TextIO

SCHEMA_VERSION = 1


def versioned(payload: Mapping[str, Any] | Sequence[Any]) -> dict[str, Any]:
    """``payload`` with ``schema_version`` first: a mapping's keys after it, a list as ``rows``."""
    if isinstance(payload, Mapping):
        if "schema_version" in payload:  # an output's own version would be silently replaced
            raise ValueError("an output keeps its schema_version under another key")
        return {"schema_version": SCHEMA_VERSION, **payload}
    return {"schema_version": SCHEMA_VERSION, "rows": list(payload)}


def dumps(payload: Mapping[str, Any] | Sequence[Any], default: Callable[[Any], Any] | None = None) -> str:
    return json.dumps(versioned(payload), indent=2, default=default)


def emit(payload: Mapping[str, Any] | Sequence[Any], default: Callable[[Any], Any] | None = None,
         stream: TextIO | None = None) -> None:
    """Print ``payload`` as the versioned JSON object (two-space indents)."""
    print(dumps(payload, default), file=stream or sys.stdout)
