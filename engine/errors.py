"""The engine's one error family.

Every error the engine raises for its inputs (a file, a clip, a setting) is an
:class:`EngineError`, so a caller can tell "this input cannot be analogised" — reported and
remembered for that input — from a bug, which must not be. It is a ``ValueError``: what the
engine refuses is a value it was given.
"""

from __future__ import annotations


class EngineError(ValueError):
    """An input the engine cannot use; the message is one line naming it and what is wrong."""
