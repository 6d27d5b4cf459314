"""The engine's one error family.

Every error the engine raises for its inputs (a file, a clip, a setting) is an
:class:`EngineError`, so a caller can tell "this input cannot be analogised" — reported and
remembered for that input — from a bug, which must not be. It is a ``ValueError``: what the
engine refuses is a value it was given.
"""

from __future__ import annotations


def shown(value: object, limit: int = 80) -> str:
    """``repr(value)`` for a one-line error, cut short: a recipe, a flag or a file may hold a
    huge value."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def control_char(text: str) -> str | None:
    """The first control character (Unicode category Cc: C0, DEL, C1) in ``text``, or None.

    A name — of a joint, a file, a recipe — with one cannot be kept: HDF5 refuses NUL in its
    strings, and a newline or an escape sequence would break or forge the one-line errors and
    the tables it is printed in.
    """
    for c in text:
        if c < " " or "\x7f" <= c <= "\x9f":
            return c
    return None


def printable(text: str) -> str:
    """``text`` with control characters and undecodable bytes escaped (a name in a message)."""
    if text.isprintable():
        return text
    text = text.encode("utf-8", "backslashreplace").decode("utf-8")
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class EngineError(ValueError):
    """An input the engine cannot use; the message is one line naming it and what is wrong."""


class AnalogyError(EngineError):
    """The inputs cannot make an analogy (mismatched skeletons, unknown DOF, bad range …)."""


class ConfigError(AnalogyError):
    """An :class:`~engine.config.AnalogyConfig` setting out of its range (see ``engine.params``).

    Attributes
    ----------
    field : str
        The setting's name (``engine.params.Param.name``): ``"slope"``, ``"band"``, … or a
        weight, ``"w_a"``, ``"w_b"``, ``"mu"`` (the names recipes use).
    what : str
        What is wrong, one line, starting with "must": ``"must be ... , got nan"``.
    """

    def __init__(self, field: str, what: str) -> None:
        self.field = field
        self.what = what
        super().__init__(f"{field} {what}")

    def __reduce__(self) -> tuple[type[ConfigError], tuple[str, str]]:
        return type(self), (self.field, self.what)
