"""Writing BVH motion-capture files (the reader is ``bvh.py``).

The writer prints every number as the shortest decimal that reads back to the same float64
(Python ``repr``), so read → write → read is exact; and it refuses what the reader would: a
motion is checked against ``bvh.py``'s bounds before anything is written.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

import numpy as np

from .bvh import FRAME_TIME_RANGE, MAX_VALUE
from .errors import EngineError
from .motion import POSITION_CHANNELS, ROTATION_CHANNELS, Motion

__all__ = ["BvhWriteError", "format_bvh", "write_bvh"]

_CHANNELS = POSITION_CHANNELS + ROTATION_CHANNELS


class BvhWriteError(EngineError):
    """A motion that cannot be written as BVH (a name, a channel or a value a reader would
    refuse); the message is one line naming the motion."""


def _num(x: float) -> str:
    # Shortest text that reads back to the same float64: lossless, and compact for file values.
    return repr(float(x))


def _check_writable(motion: Motion) -> None:
    sk = motion.skeleton
    what = motion.name or "motion"
    roots = np.flatnonzero(sk.parents < 0)
    if roots.size != 1:
        raise BvhWriteError(f"{what}: BVH needs exactly one root joint, the skeleton has {roots.size}")
    for name in sk.names:
        # The reader takes a name as the rest of its line, joined by single spaces.
        if not name or " ".join(name.split()) != name or name.endswith("{"):
            raise BvhWriteError(f"{what}: joint name {name!r} cannot be written to BVH")
    for name, ch in zip(sk.names, sk.channels, strict=True):
        if len(set(ch)) != len(ch) or any(c not in _CHANNELS for c in ch):
            raise BvhWriteError(f"{what}: joint {name!r} has invalid channels {ch}")
    if not np.isfinite(sk.offsets).all() or not np.isfinite(sk.end_offsets).all():
        raise BvhWriteError(f"{what}: non-finite OFFSET")
    if not np.isfinite(motion.channels).all():
        raise BvhWriteError(f"{what}: non-finite channel values cannot be written to BVH")
    # What is written must read back: the reader's bounds apply.
    if not (np.abs(motion.channels) <= MAX_VALUE).all() or not (np.abs(sk.offsets) <= MAX_VALUE).all():
        raise BvhWriteError(f"{what}: values beyond ±{MAX_VALUE:g} cannot be written to BVH")
    lo, hi = FRAME_TIME_RANGE
    if not (np.isfinite(motion.frame_time) and lo <= motion.frame_time <= hi):
        raise BvhWriteError(f"{what}: frame time {motion.frame_time} is outside {lo:g}..{hi:g} s")


def format_bvh(motion: Motion) -> str:
    """The BVH text of a motion (tab-indented, LF line endings).

    Joints are written depth-first (each joint's child joints, then its End Sites), which is the
    skeleton's own order for anything read from BVH; otherwise the frame columns are reordered to
    match, and re-reading gives the joints (and End Sites) in that depth-first order. Numbers are
    written losslessly (shortest round-trip decimal).

    Parameters
    ----------
    motion : Motion

    Returns
    -------
    str

    Raises
    ------
    ValueError
        If the motion cannot be expressed as BVH (several roots, bad names, non-finite values).
    """
    _check_writable(motion)
    sk = motion.skeleton
    children: list[list[int]] = [[] for _ in sk.names]
    for j, p in enumerate(sk.parents.tolist()):
        if p >= 0:
            children[p].append(j)
    end_sites: list[list[int]] = [[] for _ in sk.names]
    for e, p in enumerate(sk.end_parents.tolist()):
        end_sites[p].append(e)

    out = ["HIERARCHY"]
    order: list[int] = []
    # Depth-first with an explicit stack (no recursion, whatever the nesting): an entry is a
    # joint to open, or (with close=True) one whose End Sites and '}' are still to write.
    stack: list[tuple[int, int, bool]] = [(int(np.flatnonzero(sk.parents < 0)[0]), 0, False)]
    while stack:
        j, depth, close = stack.pop()
        ind = "\t" * depth
        if close:
            for e in end_sites[j]:
                out.append(f"{ind}\tEnd Site")
                out.append(f"{ind}\t{{")
                out.append(f"{ind}\t\tOFFSET {' '.join(map(_num, sk.end_offsets[e].tolist()))}")
                out.append(f"{ind}\t}}")
            out.append(f"{ind}}}")
            continue
        order.append(j)
        ch = sk.channels[j]
        out.append(f"{ind}{'JOINT' if depth else 'ROOT'} {sk.names[j]}")
        out.append(f"{ind}{{")
        out.append(f"{ind}\tOFFSET {' '.join(map(_num, sk.offsets[j].tolist()))}")
        out.append(f"{ind}\tCHANNELS {len(ch)}{''.join(' ' + c for c in ch)}")
        stack.append((j, depth, True))
        stack.extend((c, depth + 1, False) for c in reversed(children[j]))

    data = motion.channels
    if order != list(range(sk.n_joints)):
        start = sk.channel_start
        data = data[:, np.concatenate([np.arange(start[j], start[j + 1]) for j in order])]
    out.append("MOTION")
    out.append(f"Frames: {motion.n_frames}")
    out.append(f"Frame Time: {_num(motion.frame_time)}")
    out.extend(" ".join(map(repr, row)) for row in data.tolist())
    return "\n".join(out) + "\n"


def write_bvh(motion: Motion, path: str | os.PathLike[str]) -> None:
    """Write a motion as a BVH file, atomically.

    The text goes to a temporary file in the same folder, which is flushed to disk and then
    renamed over ``path``, so readers never see a half-written file.

    Parameters
    ----------
    motion : Motion
    path : str or PathLike
        Destination; its folder must exist.

    Raises
    ------
    ValueError
        If the motion cannot be expressed as BVH (see :func:`format_bvh`).
    """
    text = format_bvh(motion)  # validate before touching the disk
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    # os.open with 0o666 lets the umask decide permissions, as for a normally created file.
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
