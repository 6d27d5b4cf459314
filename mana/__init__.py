"""mana — motion analogies for motion-capture libraries."""

from importlib.metadata import PackageNotFoundError, version

try:
    # The installed distribution's version (pyproject.toml), the one the flows record in each
    # derived row: one number, whichever says it.
    __version__ = version("mana")
except PackageNotFoundError:  # run from a checkout that was never installed
    __version__ = "unknown"
