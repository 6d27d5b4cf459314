"""What a clip is, as the catalog names it: canonical skeleton text and its id, the content
digest and clip id of a motion, and the check every clip passes before a commit."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass

import numpy as np

from engine.bvh import FRAME_TIME_RANGE, MAX_VALUE
from engine.errors import control_char, printable
from engine.motion import Motion, Skeleton

from .errors import CatalogError

# What a committed clip may hold (catalog/README.md, "What a commit accepts") is what a BVH file
# may hold (engine/bvh.py's FRAME_TIME_RANGE and MAX_VALUE): every committed clip can be
# exported and read back.
MAX_ABS_VALUE = MAX_VALUE


def skeleton_json(sk: Skeleton, offsets: bool = False) -> str:
    """Canonical JSON of a skeleton: the same hierarchy always gives the same text.

    Without ``offsets`` it is the topology and channel layout only — what the catalog stores
    once per skeleton id. OFFSETs (bone lengths, start positions) vary between actors and
    takes of one skeleton, so they are stored with each clip.
    """
    d = {
        "names": list(sk.names),
        "parents": sk.parents.tolist(),
        "channels": [list(c) for c in sk.channels],
        "end_parents": sk.end_parents.tolist(),
    }
    if offsets:
        d["offsets"] = sk.offsets.tolist()
        d["end_offsets"] = sk.end_offsets.tolist()
    return json.dumps(d, separators=(",", ":"))


def skeleton_from_json(text: str, offsets: np.ndarray | None = None, end_offsets: np.ndarray | None = None) -> Skeleton:
    d = json.loads(text)
    n, e = len(d["names"]), len(d["end_parents"])
    return Skeleton(
        names=tuple(d["names"]),
        parents=np.array(d["parents"], dtype=np.int64),
        offsets=np.zeros((n, 3)) if offsets is None else np.asarray(offsets, dtype=np.float64).reshape(n, 3),
        channels=tuple(tuple(c) for c in d["channels"]),
        end_parents=np.array(d["end_parents"], dtype=np.int64),
        end_offsets=np.zeros((e, 3))
        if end_offsets is None
        else np.asarray(end_offsets, dtype=np.float64).reshape(e, 3),
    )


def skeleton_id(sk: Skeleton) -> str:
    """Id of the skeleton's topology and channel layout (clips that can share an analogy)."""
    return "s" + hashlib.sha256(skeleton_json(sk).encode()).hexdigest()[:15]


def motion_digest(m: Motion) -> str:
    """SHA-256 of skeleton (with offsets) + channel data (float64, little-endian) + frame time."""
    h = hashlib.sha256()
    h.update(skeleton_json(m.skeleton, offsets=True).encode())
    h.update(np.ascontiguousarray(m.channels, dtype="<f8").tobytes())
    h.update(repr(float(m.frame_time)).encode())
    return h.hexdigest()


def clip_id_of(digest: str) -> str:
    """Clip ids are content: the first 16 hex digits of the digest, prefixed."""
    return "c" + digest[:16]


@dataclass(frozen=True)
class StagedClip:
    """A clip ready to commit: its index row (all columns but ``shard`` and ``batch``), its
    channel data, and the JSON provenance stored as an attribute on the HDF5 group.

    ``derivation`` (derived clips): the fields of its derivation record
    (``schema.DERIVATION_FIELDS``), what the commit records when the clip is already in the
    index (catalog/derivations.py)."""

    row: dict
    motion: Motion
    provenance: str | None = None
    derivation: dict | None = None



def check_motion(m: Motion, clip_id: str) -> None:
    """Refuse a clip no catalog should hold: a CatalogError naming it if its channels do not
    match its skeleton or its channels, OFFSETs or frame time are not finite and sane."""
    for name in m.skeleton.names:
        if control_char(name) is not None:  # HDF5 refuses NUL; any would break one-line errors
            raise CatalogError(f"{clip_id}: joint name {printable(name)!r} has a control character")
    ch = np.asarray(m.channels)
    width = sum(len(c) for c in m.skeleton.channels)
    if ch.ndim != 2 or ch.shape[0] < 1 or ch.shape[1] != width:
        raise CatalogError(f"{clip_id}: channels of shape {ch.shape}, expected (frames >= 1, {width})")
    for what, a in (("channels", ch), ("offsets", m.skeleton.offsets), ("end_offsets", m.skeleton.end_offsets)):
        a = np.asarray(a, dtype=np.float64)
        if not np.isfinite(a).all():
            raise CatalogError(f"{clip_id}: {what} hold non-finite values (NaN or infinity)")
        if a.size and np.abs(a).max() > MAX_ABS_VALUE:
            raise CatalogError(f"{clip_id}: {what} hold values beyond ±{MAX_ABS_VALUE:g}")
    ft = float(m.frame_time)
    lo, hi = FRAME_TIME_RANGE
    if not (lo <= ft <= hi):  # also false for NaN
        raise CatalogError(f"{clip_id}: frame time {ft!r} s is outside [{lo:g}, {hi:g}] s")


