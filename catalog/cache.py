"""A content-addressed cache of per-target results inside the catalog (``CAT/cache/results``).

Keys are derivation keys (recipe, parameters, engine version, input digests): never paths or
Prefect's hashing of arguments. A result is written the moment it is computed, atomically, so
a run killed mid-batch keeps everything it finished and a rerun recomputes only the rest.

The engine's failures are kept too (``<key>.failed``, the one-line reason): the engine is
deterministic, so the same inputs, parameters and engine version fail the same way, and a
nightly rerun should not spend engine time on them again.

A cached file is input like any other: an entry is used only if it carries the SHA-256 of its
payload that ``put`` stored in it and its B' is what a commit would accept (2-D, the target
skeleton's channel count, at least one and at most ``MAX_FRAMES`` frames, finite values, a
sane frame time). Anything else is a miss, logged in one line, and the target is recomputed.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# The bounds a commit accepts (catalog/identity.py): what engine/bvh.py can write back out.
from engine.bvh import FRAME_TIME_RANGE
from engine.bvh import MAX_VALUE as MAX_ABS_VALUE

# What reading an absent or damaged entry raises: either is a miss.
_UNREADABLE = (OSError, KeyError, ValueError, EOFError, TypeError, zipfile.BadZipFile)
MAX_FRAMES = 10_000_000  # a B' longer than this is not a result (~46 h at 60 fps)

log = logging.getLogger("mana.cache")


def _digest(channels: np.ndarray, frame_time: float, diagnostics: str) -> str:
    h = hashlib.sha256()
    h.update(repr(channels.shape).encode())
    h.update(np.ascontiguousarray(channels, dtype="<f8").tobytes())
    h.update(repr(float(frame_time)).encode())
    h.update(diagnostics.encode())
    return h.hexdigest()


def _problem(channels: np.ndarray, frame_time: float, width: int | None) -> str | None:
    """Why a B' cannot be used, or None."""
    if channels.ndim != 2 or not 1 <= channels.shape[0] <= MAX_FRAMES:
        return f"shape {channels.shape} is not (1..{MAX_FRAMES} frames, channels)"
    if width is not None and channels.shape[1] != width:
        return f"shape {channels.shape} does not fit the target's {width} channels"
    if not np.isfinite(channels).all():
        return "non-finite values"
    if np.abs(channels).max() > MAX_ABS_VALUE:
        return f"values beyond ±{MAX_ABS_VALUE:g}"
    lo, hi = FRAME_TIME_RANGE
    if not lo <= frame_time <= hi:
        return f"frame time {frame_time!r} s outside [{lo:g}, {hi:g}]"
    return None


@dataclass(frozen=True)
class CachedResult:
    channels: np.ndarray  # (frames, channels) BVH values of B'
    frame_time: float
    diagnostics: dict


class ResultCache:
    def __init__(self, root: str | os.PathLike[str]):
        self.root = Path(root)

    def _path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.npz"

    def get(self, key: str, width: int | None = None) -> CachedResult | None:
        """The cached result of ``key`` if it is intact and usable (``width``: the channel count
        of the target's skeleton, when known), else None: a miss. A damaged or implausible
        entry is logged once per call, in one line naming the file."""
        path = self._path(key)
        try:
            with np.load(path, allow_pickle=False) as z:
                channels = np.asarray(z["channels"], dtype=np.float64)
                frame_time = float(z["frame_time"])
                diag_text = str(z["diagnostics"])
                stored = str(z["sha256"]) if "sha256" in z.files else None
        except FileNotFoundError:
            return None
        except _UNREADABLE as e:
            log.warning("%s: unreadable cache entry ignored (%s)", path, type(e).__name__)
            return None
        why = None
        if stored != _digest(channels, frame_time, diag_text):
            why = "its payload does not match its digest" if stored else "it has no digest"
        else:
            why = _problem(channels, frame_time, width)
            try:
                diagnostics = json.loads(diag_text)
                if not isinstance(diagnostics, dict):
                    why = why or "its diagnostics are not a JSON object"
            except ValueError:
                why = why or "its diagnostics are not JSON"
        if why:
            log.warning("%s: cache entry ignored, %s; the target is recomputed", path, why)
            return None
        return CachedResult(channels=channels, frame_time=frame_time, diagnostics=diagnostics)

    def channels(self, key: str, width: int | None = None) -> np.ndarray | None:
        """Only B' of a cached result (what a commit needs), or None as ``get``."""
        hit = self.get(key, width)
        return None if hit is None else hit.channels

    def put(self, key: str, result: CachedResult) -> None:
        channels = np.ascontiguousarray(result.channels, dtype=np.float64)
        diagnostics = json.dumps(result.diagnostics)

        def write(f) -> None:
            np.savez(
                f,
                channels=channels,
                frame_time=np.float64(result.frame_time),
                diagnostics=np.str_(diagnostics),
                sha256=np.str_(_digest(channels, result.frame_time, diagnostics)),
            )

        self._write(self._path(key), write)
        self._failure_path(key).unlink(missing_ok=True)

    def _failure_path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.failed"

    def failure(self, key: str) -> str | None:
        """The reason the engine gave for this key's failure, if it failed before."""
        try:
            return self._failure_path(key).read_text(encoding="utf-8").strip() or None
        except OSError:
            return None

    def put_failure(self, key: str, reason: str) -> None:
        self._write(self._failure_path(key), lambda f: f.write(reason.encode("utf-8")))

    @staticmethod
    def _write(path: Path, write) -> None:
        """Write through a temporary file and a rename: a reader never sees half a file. Not
        fsynced: a killed process loses nothing written, and what a power cut could damage
        ``get`` reads as a miss (the catalog's own files are the ones made durable)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".tmp-{uuid.uuid4().hex}{path.suffix}.tmp")  # no *.npz glob matches it
        try:
            with open(tmp, "wb") as f:
                write(f)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)

    def __contains__(self, key: str) -> bool:
        return self._path(key).is_file()
