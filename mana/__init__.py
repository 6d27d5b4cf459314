"""mana — motion analogies for motion-capture libraries."""

__version__ = "0.1.0"
