"""The command line's own error: a user error that is not a file's, a clip's or a recipe's."""

from __future__ import annotations


class UsageError(Exception):
    """A user error: reported as one line, exit status 1, no traceback."""
