"""The two core types: a Skeleton (the BVH hierarchy) and a Motion (its channel data).

A Motion keeps the BVH channel values exactly as read (Euler angles in degrees, positions
in the file's units), so reading and writing a file loses nothing. Everything else —
rotation matrices, world positions, the analogy DOF matrix — is derived from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .errors import EngineError

ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
AXIS = {"X": 0, "Y": 1, "Z": 2}
# The up axis, +Y as in BVH practice and in both sample datasets, and the two axes of the
# ground plane (x, z): the one place the engine and the figures say which way is up.
UP = AXIS["Y"]
GROUND = np.array([AXIS["X"], AXIS["Z"]])  # an index array: v[..., GROUND] is (..., 2)
GROUND.flags.writeable = False


def from_ground(xz: np.ndarray, height: np.ndarray | float = 0.0) -> np.ndarray:
    """Vectors (..., 3) from their ground-plane part (..., 2), (x, z), and their height (...)
    along ``UP``."""
    xz = np.asarray(xz, dtype=float)
    out = np.empty(xz.shape[:-1] + (3,))
    out[..., GROUND] = xz
    out[..., UP] = height
    return out


def ground_part(v: np.ndarray) -> np.ndarray:
    """The ground-plane part of vectors (..., 3): the up component zeroed, the others kept."""
    mask = np.ones(3)
    mask[UP] = 0.0
    return v * mask


class MotionError(EngineError):
    """A skeleton or motion that is not well formed, or a part of one that is not there (a
    frame range, a joint's channel); one line naming the clip."""


class SkeletonMismatch(EngineError):
    """Two clips do not share a skeleton topology (joint names or parents differ)."""


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A BVH hierarchy.

    Attributes
    ----------
    names : tuple of str, (joints,)
        Joint names in file (depth-first) order; a parent always precedes its children.
    parents : ndarray of int, (joints,)
        Index of each joint's parent, -1 for the root.
    offsets : ndarray of float, (joints, 3)
        OFFSET of each joint in its parent's frame, in the file's units (cm for Bandai).
    channels : tuple of tuple of str, (joints,)
        Each joint's CHANNELS in the order the file lists them.
    end_parents : ndarray of int, (end_sites,)
        Joint that owns each End Site.
    end_offsets : ndarray of float, (end_sites, 3)
        End Site OFFSETs in the owner's frame.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_parents: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    end_offsets: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def __post_init__(self) -> None:
        object.__setattr__(self, "parents", np.asarray(self.parents, dtype=np.int64))
        object.__setattr__(self, "offsets", np.asarray(self.offsets, dtype=np.float64).reshape(-1, 3))
        object.__setattr__(self, "end_parents", np.asarray(self.end_parents, dtype=np.int64))
        object.__setattr__(
            self, "end_offsets", np.asarray(self.end_offsets, dtype=np.float64).reshape(-1, 3)
        )
        for j, p in enumerate(self.parents):
            if p >= j:
                raise MotionError(f"joint {self.names[j]!r}: parent must precede it")

    @property
    def n_joints(self) -> int:
        return len(self.names)

    @cached_property
    def channel_start(self) -> np.ndarray:
        """Column of each joint's first channel in the frame rows, (joints + 1,)."""
        counts = [len(c) for c in self.channels]
        return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

    @property
    def n_channels(self) -> int:
        return int(self.channel_start[-1])

    @cached_property
    def rotation_orders(self) -> tuple[str, ...]:
        """Per joint, the rotation axes in listed order ("ZXY"; "" for none).

        BVH Euler angles are intrinsic in listed order (NOTES 8): R = R_Z · R_X · R_Y for "ZXY".
        """
        return tuple("".join(c[0] for c in ch if c in ROTATION_CHANNELS) for ch in self.channels)

    @cached_property
    def rotation_columns(self) -> tuple[np.ndarray, ...]:
        """Per joint, the frame-row columns of its rotation channels in listed order."""
        return tuple(
            self.channel_start[j] + np.array([k for k, c in enumerate(ch) if c in ROTATION_CHANNELS], dtype=np.int64)
            for j, ch in enumerate(self.channels)
        )

    @cached_property
    def position_columns(self) -> tuple[np.ndarray, ...]:
        """Per joint, a (3,) array of the columns holding X, Y, Z position (-1 where absent)."""
        out = []
        for j, ch in enumerate(self.channels):
            cols = np.full(3, -1, dtype=np.int64)
            for k, c in enumerate(ch):
                if c in POSITION_CHANNELS:
                    cols[AXIS[c[0]]] = self.channel_start[j] + k
            out.append(cols)
        return tuple(out)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no joint named {name!r}") from None

    def check_same_topology(self, other: Skeleton, what: str = "clips") -> None:
        """Raise SkeletonMismatch unless both have the same joint names and parents."""
        if self.names != other.names:
            mine, theirs = set(self.names), set(other.names)
            diff = sorted(mine ^ theirs)[:4]
            detail = f"joints differ ({', '.join(diff)})" if diff else "joint order differs"
            raise SkeletonMismatch(f"{what}: skeletons do not match: {detail}")
        if not np.array_equal(self.parents, other.parents):
            j = int(np.flatnonzero(self.parents != other.parents)[0])
            raise SkeletonMismatch(f"{what}: skeletons do not match: joint {self.names[j]!r} has another parent")


@dataclass(eq=False)
class Motion:
    """A clip: a skeleton and its per-frame channel values.

    Attributes
    ----------
    skeleton : Skeleton
    channels : ndarray of float, (frames, n_channels)
        BVH frame rows: rotations in degrees, positions in the skeleton's units.
    frame_time : float
        Seconds per frame.
    name : str
        Where the clip came from (a file name), for messages.
    """

    skeleton: Skeleton
    channels: np.ndarray
    frame_time: float
    name: str = ""
    _derived: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        # A private read-only copy: derived quantities (rotation matrices, FK) are memoised
        # below, so the channel data must not change under them.
        self.channels = np.array(self.channels, dtype=np.float64)
        self.channels.flags.writeable = False
        if self.channels.ndim != 2 or self.channels.shape[1] != self.skeleton.n_channels:
            raise MotionError(
                f"{self.name or 'motion'}: channel data {self.channels.shape} does not fit "
                f"{self.skeleton.n_channels} channels"
            )

    def derived(self, key: str, compute):
        """``compute(self)``, computed once per Motion (the channels are read-only).

        The result is shared: callers must copy before modifying it. (It is not flagged
        read-only because scipy's Rotation.apply refuses read-only buffers.)
        """
        if key not in self._derived:
            self._derived[key] = compute(self)
        return self._derived[key]

    def has_derived(self, key: str) -> bool:
        """Whether ``derived(key, ...)`` is already computed (costs nothing to ask again)."""
        return key in self._derived

    @property
    def n_frames(self) -> int:
        return int(self.channels.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def duration(self) -> float:
        """Length of the clip, seconds (frames times frame time)."""
        return self.n_frames * self.frame_time

    def with_channels(self, channels: np.ndarray, name: str | None = None) -> Motion:
        """A new Motion on the same skeleton and frame time with other channel values
        (frames, n_channels), degrees and skeleton units; the same name unless one is given."""
        return Motion(self.skeleton, channels, self.frame_time, self.name if name is None else name)

    def copy(self) -> Motion:
        """The same clip as a new Motion, with none of the derived quantities computed yet."""
        return self.with_channels(self.channels)

    def decimate(self, step: int) -> Motion:
        """Every ``step``-th frame from the first, as a new Motion at 1/step the frame rate
        (frame time times ``step``), e.g. a 120 fps capture at 30 fps with ``step=4``."""
        if step < 1:
            raise MotionError(f"{self.name or 'motion'}: decimation step must be at least 1, got {step}")
        return Motion(self.skeleton, self.channels[::step], self.frame_time * step, self.name)

    def trim(self, start: int | None = None, end: int | None = None) -> Motion:
        """Frames [start, end) as a new Motion (Python slice semantics, end exclusive)."""
        s = slice(start, end)
        sub = self.channels[s]
        if sub.shape[0] < 2:
            raise MotionError(f"{self.name}: range {start}:{end} leaves {sub.shape[0]} frame(s) of {self.n_frames}")
        return Motion(self.skeleton, sub.copy(), self.frame_time, self.name)


def channel_curve(motion: Motion, spec: str) -> np.ndarray:
    """The values of BVH channel ``JOINT.CHANNEL`` over frames, (frames,): rotations in
    degrees unwrapped (no 360° jumps), positions in skeleton units. A new array.

    Raises MotionError naming the joint or the channels it has.
    """
    joint, _, channel = spec.rpartition(".")
    sk = motion.skeleton
    if joint not in sk.names:
        raise MotionError(f"{spec}: no joint {joint!r} in {motion.name or 'the clip'}")
    j = sk.names.index(joint)
    if channel not in sk.channels[j]:
        raise MotionError(f"{spec}: joint {joint!r} has channels {' '.join(sk.channels[j]) or 'none'}")
    x = motion.channels[:, sk.channel_start[j] + sk.channels[j].index(channel)]
    return np.unwrap(x, period=360.0) if channel in ROTATION_CHANNELS else x.copy()


def travelling_root(skeleton: Skeleton, motions: list[Motion]) -> int:
    """Topmost joint whose channels move in any of the motions, with only still joints above it.

    Joints above it (``joint_Root`` in the Bandai files) are constant in every clip and are
    carried over from the template clip on reconstruction.
    """
    j = 0
    while True:
        start, stop = skeleton.channel_start[j], skeleton.channel_start[j + 1]
        moves = any(np.ptp(m.channels[:, start:stop], axis=0).max(initial=0.0) > 0 for m in motions)
        children = np.flatnonzero(skeleton.parents == j)
        if moves or children.size != 1:
            return j
        j = int(children[0])
