"""How close a motion is to another (NOTES, "How a result is scored").

Kept for existing imports: the one implementation is ``engine.metrics.pose_distance``.
"""

from __future__ import annotations

from .metrics import gain, pose_distance

__all__ = ["gain", "pose_distance"]
