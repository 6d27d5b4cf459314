"""What makes the catalog's files readable without mana: a frame rate a person would write,
readable clip names, and the HDF5 attributes that say what each column of a clip is (see
catalog/README.md, "Shards")."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import h5py
import numpy as np

from engine.motion import POSITION_CHANNELS, UP, Skeleton

if TYPE_CHECKING:
    from .identity import StagedClip

# Rates a person writes for a clip: whole numbers, and the NTSC rates (k·1000/1001). A BVH's
# frame time is a rounded decimal (0.0333333 s), so 1/frame_time is near one of these, not on it.
NTSC_RATES = tuple(round(k * 1000 / 1001, 3) for k in (24, 30, 48, 60, 120, 240))  # 23.976, 29.97, ...
FPS_TOLERANCE = 1e-4  # relative: 0.0333333 s is 30.00003 fps, 1e-6 from 30
NAME_SEP = " -> "  # derived names: "<B's name> -> <recipe>", layered: "<B> -> <r1> -> <r2>"
# BVH declares no length unit: positions and OFFSETs are in the file's own (cm in the Bandai
# Namco set, ~5.64 cm in CMU's), so that is what the attributes say rather than a guess.
POSITION_UNIT = "file"
ROTATION_UNIT = "deg"
UP_AXIS = "XYZ"[UP]  # "Y": the engine's up axis, as the catalog records it


def nominal_fps(frame_time: float) -> float:
    """The frame rate a person would write for ``frame_time`` (seconds per frame).

    The nearest whole number or NTSC rate when ``1 / frame_time`` is within ``FPS_TOLERANCE``
    (relative) of it, so that ``WHERE fps = 30`` finds a clip of 0.0333333 s frames; otherwise
    ``1 / frame_time`` rounded to 3 decimals. The exact value stays in ``frame_time``.
    """
    ft = float(frame_time)
    fps = 1.0 / ft if ft > 0 else float("nan")
    if not math.isfinite(fps):  # a frame time the commit refuses (check_motion): no rate to name
        return fps
    for rate in (float(round(fps)), *NTSC_RATES):
        if rate > 0 and abs(fps - rate) <= FPS_TOLERANCE * rate:
            return rate
    return round(fps, 3)


def captured_name(path: str | Path) -> str:
    """A captured clip's name: its source file's stem (``dataset-2_run_normal_001``)."""
    return Path(path).stem


def derived_name(b_name: str, recipe: str) -> str:
    """A derived clip's name: B's name, ``NAME_SEP``, the recipe (``… -> style-elderly``).

    ASCII on purpose: it is typed in SQL (``WHERE name LIKE '%-> style-elderly'``) and in
    shells, and printed in logs and consoles of any encoding.
    """
    return f"{b_name}{NAME_SEP}{recipe}"


def channel_names(sk: Skeleton) -> list[str]:
    """``<joint>.<channel>`` for each column of the frame rows (``Hips.Xposition``), (channels,)."""
    return [f"{joint}.{c}" for joint, chans in zip(sk.names, sk.channels, strict=True) for c in chans]


def channel_units(sk: Skeleton) -> list[str]:
    """``file`` (the BVH's own length unit) for each position column, ``deg`` for each
    rotation column, (channels,)."""
    return [POSITION_UNIT if c in POSITION_CHANNELS else ROTATION_UNIT for chans in sk.channels for c in chans]


def channel_attrs(sk: Skeleton, frame_time: float) -> dict:
    """What the ``channels`` dataset of a clip says about itself (HDF5 attributes)."""
    return {
        "channel_names": channel_names(sk),
        "units": channel_units(sk),
        "joint_names": list(sk.names),
        "rotation_order": list(sk.rotation_orders),
        "frame_time": float(frame_time),
        "fps": nominal_fps(frame_time),
        "up_axis": UP_AXIS,
    }


def offset_attrs(sk: Skeleton) -> dict:
    """What the ``offsets`` dataset says: its rows' joints and their parents (-1: the root)."""
    return {"joint_names": list(sk.names), "parents": np.asarray(sk.parents, dtype=np.int64), "unit": POSITION_UNIT}


def end_offset_attrs(sk: Skeleton) -> dict:
    """What the ``end_offsets`` dataset says: each End Site's owning joint (an index into
    the joints)."""
    return {"parents": np.asarray(sk.end_parents, dtype=np.int64), "unit": POSITION_UNIT}


def write_clip(clips: h5py.Group, staged: StagedClip) -> None:
    """One clip's group in a shard being written: its datasets, each saying what it holds
    (catalog/README.md, "Shards"), so h5py alone can interpret a clip."""
    s = staged
    g = clips.create_group(s.row["clip_id"])
    sk = s.motion.skeleton
    d = g.create_dataset("channels", data=np.asarray(s.motion.channels, dtype="<f8"))
    _set_attrs(d, channel_attrs(sk, s.motion.frame_time))
    _set_attrs(g.create_dataset("offsets", data=sk.offsets), offset_attrs(sk))
    _set_attrs(g.create_dataset("end_offsets", data=sk.end_offsets), end_offset_attrs(sk))
    g.attrs["frame_time"] = float(s.motion.frame_time)
    g.attrs["skeleton_id"] = s.row["skeleton_id"]
    g.attrs["digest"] = s.row["digest"]
    g.attrs["name"] = s.row.get("name") or s.motion.name
    if s.provenance is not None:
        g.attrs["provenance"] = s.provenance


def _set_attrs(obj: h5py.HLObject, attrs: dict) -> None:
    """HDF5 attributes; lists of text as arrays of variable-length UTF-8 strings (what h5py
    reads back as ``str``)."""
    for k, v in attrs.items():
        if isinstance(v, list) and all(isinstance(x, str) for x in v):
            v = np.array(v, dtype=h5py.string_dtype())
        obj.attrs[k] = v
