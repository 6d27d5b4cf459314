"""A content-addressed cache of per-target results inside the catalog (``CAT/cache/results``).

Keys are derivation keys (recipe, parameters, engine version, input digests): never paths or
Prefect's hashing of arguments. A result is written the moment it is computed, atomically, so
a run killed mid-batch keeps everything it finished and a rerun recomputes only the rest.

The engine's failures are kept too (``<key>.failed``, the one-line reason): the engine is
deterministic, so the same inputs, parameters and engine version fail the same way, and a
nightly rerun should not spend engine time on them again.

A cached file is input like any other: an entry is used only if it carries the SHA-256 of its
payload that ``put`` stored in it, names the derivation key and target digest it was made for
(an entry copied or renamed to another key is not that key's result), and its B' fits its
target (``Target``: the target skeleton's channel count, a length within ``max_ratio`` of the
target's either way, the target's frame time, finite values, not frozen when the target has
more than one frame). Anything else is a miss, logged in one line, and the target is
recomputed. A failure record names its key and target the same way. Entries are opened
without following symbolic links; one that is not a regular file is a miss too.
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

from .atomic import open_nofollow

# What reading an absent or damaged entry raises: either is a miss.
_UNREADABLE = (OSError, KeyError, ValueError, EOFError, TypeError, zipfile.BadZipFile)
MAX_FRAMES = 10_000_000  # a B' longer than this is not a result (~46 h at 60 fps)
# B' is B retimed by the examples' timing (§3.6), whose A/A' length ratio the pair limits cap
# (engine/pairs.py, PairLimits.length_ratio, 5 by default): twice that either way is no retiming.
RATIO_MARGIN = 2.0

log = logging.getLogger("mana.cache")


@dataclass(frozen=True)
class Target:
    """What a cached B' must fit: the target it was made for, as the catalog's index row and
    skeleton say (never as the entry says)."""

    digest: str  # the target clip's content digest
    width: int | None = None  # its skeleton's channel count
    frames: int | None = None
    frame_time: float | None = None  # seconds
    max_ratio: float = 5.0 * RATIO_MARGIN  # B' frames / B frames, either way


def _digest(channels: np.ndarray, frame_time: float, diagnostics: str, binding: str = "") -> str:
    h = hashlib.sha256()
    h.update(binding.encode())
    h.update(repr(channels.shape).encode())
    h.update(np.ascontiguousarray(channels, dtype="<f8").tobytes())
    h.update(repr(float(frame_time)).encode())
    h.update(diagnostics.encode())
    return h.hexdigest()


def b_prime_problem(channels: np.ndarray, frame_time: float, target: Target | None) -> str | None:
    """Why a B' cannot be the result for ``target``, or None.

    Parameters
    ----------
    channels : (frames, channels) array of B''s BVH values
    frame_time : B''s frame time, s
    target : what it was made for (None: only the bounds every clip must hold)
    """
    if channels.ndim != 2 or not 1 <= channels.shape[0] <= MAX_FRAMES:
        return f"shape {channels.shape} is not (1..{MAX_FRAMES} frames, channels)"
    width = target.width if target is not None else None
    if width is not None and channels.shape[1] != width:
        return f"shape {channels.shape} does not fit the target's {width} channels"
    if not np.isfinite(channels).all():
        return "non-finite values"
    if np.abs(channels).max() > MAX_ABS_VALUE:
        return f"values beyond ±{MAX_ABS_VALUE:g}"
    lo, hi = FRAME_TIME_RANGE
    if not lo <= frame_time <= hi:
        return f"frame time {frame_time!r} s outside [{lo:g}, {hi:g}]"
    if target is None:
        return None
    if target.frame_time is not None and not np.isclose(frame_time, target.frame_time, rtol=1e-3):
        return f"frame time {frame_time:g} s is not the target's {target.frame_time:g} s"
    n = channels.shape[0]
    if target.frames and not target.frames / target.max_ratio <= n <= target.frames * target.max_ratio:
        return f"{n} frames for a {target.frames}-frame target (more than {target.max_ratio:g}x apart)"
    if n > 1 and (target.frames or 0) > 1 and not np.ptp(channels, axis=0).any():
        return "it does not move at all (every channel constant)"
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

    def get(self, key: str, target: Target | None = None) -> CachedResult | None:
        """The cached result of ``key`` if it is intact, made for ``key`` (and ``target``'s
        digest) and fits ``target``, else None: a miss. A damaged, foreign or implausible entry
        is logged once per call, in one line naming the file."""
        path = self._path(key)
        try:
            fd = open_nofollow(path)
            with os.fdopen(fd, "rb") as f, np.load(f, allow_pickle=False) as z:
                channels = np.asarray(z["channels"], dtype=np.float64)
                frame_time = float(z["frame_time"])
                diag_text = str(z["diagnostics"])
                stored = str(z["sha256"]) if "sha256" in z.files else None
                binding = str(z["binding"]) if "binding" in z.files else ""
        except FileNotFoundError:
            return None
        except _UNREADABLE as e:
            log.warning("%s: unreadable cache entry ignored (%s)", path, type(e).__name__)
            return None
        why = None
        if stored != _digest(channels, frame_time, diag_text, binding):
            why = "its payload does not match its digest" if stored else "it has no digest"
        else:
            why = _binding_problem(binding, key, target) or b_prime_problem(channels, frame_time, target)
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

    def channels(self, key: str, target: Target | None = None) -> np.ndarray | None:
        """Only B' of a cached result (what a commit needs), or None as ``get``."""
        hit = self.get(key, target)
        return None if hit is None else hit.channels

    def put(self, key: str, result: CachedResult, target: str) -> bool:
        """Keep ``result`` as the B' of ``key``, made for the target of digest ``target``.
        False (logged) if it cannot be kept: the caller then still has it in memory."""
        channels = np.ascontiguousarray(result.channels, dtype=np.float64)
        diagnostics = json.dumps(result.diagnostics)
        binding = _binding(key, target)

        def write(f) -> None:
            np.savez(
                f,
                channels=channels,
                frame_time=np.float64(result.frame_time),
                diagnostics=np.str_(diagnostics),
                binding=np.str_(binding),
                sha256=np.str_(_digest(channels, result.frame_time, diagnostics, binding)),
            )

        if not self._write(self._path(key), write):
            return False
        self._remove(self._failure_path(key))
        return True

    def _failure_path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.failed"

    def failure(self, key: str, target: str | None = None) -> str | None:
        """The reason the engine gave for this key's failure (for the target of digest
        ``target``, when given), if it failed before. A record made for another key or target,
        or one that is not a record, is no failure (logged): the target is computed."""
        path = self._failure_path(key)
        try:
            fd = open_nofollow(path)
            with os.fdopen(fd, "rb") as f:
                record = json.loads(f.read(64 * 1024).decode("utf-8"))
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as e:
            log.warning("%s: unreadable failure record ignored (%s)", path, type(e).__name__)
            return None
        why = "it is not a failure record" if not isinstance(record, dict) else None
        why = why or _binding_problem(json.dumps({k: record.get(k) for k in ("key", "target")}), key, None)
        if not why and target is not None and record.get("target") != target:
            why = "it was made for another target"
        reason = record.get("reason") if isinstance(record, dict) else None
        if not why and not (isinstance(reason, str) and reason.strip()):
            why = "it gives no reason"
        if why:
            log.warning("%s: failure record ignored, %s; the target is computed", path, why)
            return None
        return reason.strip()

    def put_failure(self, key: str, reason: str, target: str) -> None:
        text = json.dumps({"key": key, "target": target, "reason": reason})
        self._write(self._failure_path(key), lambda f: f.write(text.encode("utf-8")))

    @staticmethod
    def _write(path: Path, write) -> bool:
        """Write through a temporary file and a rename: a reader never sees half a file. Not
        fsynced: a killed process loses nothing written, and what a power cut could damage
        ``get`` reads as a miss (the catalog's own files are the ones made durable). False
        (logged) where something that is not a regular file holds the entry's name: it is
        left as it is."""
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            if path.is_symlink() or (path.exists() and not path.is_file()):
                raise IsADirectoryError(f"{path} is not a regular file")
        except OSError as e:
            log.warning("%s: cannot keep this cache entry (%s)", path, e)
            return False
        tmp = path.with_name(f".tmp-{uuid.uuid4().hex}{path.suffix}.tmp")  # no *.npz glob matches it
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
            with os.fdopen(fd, "wb") as f:
                write(f)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        return True

    @staticmethod
    def _remove(path: Path) -> None:
        """Remove a file mana wrote (never a folder or what a link points at)."""
        try:
            if path.is_symlink() or path.is_file():
                path.unlink()
        except FileNotFoundError:
            pass

    def entries(self) -> list[Path]:
        """Every result and failure file in the cache (what ``fsck`` checks)."""
        found = self.root.glob("??/*")
        return sorted(p for p in found if p.suffix in (".npz", ".failed") and not p.name.startswith("."))

    def check_entry(self, path: Path) -> str | None:
        """Why the cache file ``path`` would not be used for the key it is named by, or None."""
        key = path.stem
        if path.suffix == ".failed":
            ok = self.failure(key) is not None
            return None if ok else "a failure record that is not this key's (never believed)"
        return None if self.get(key) is not None else "a result that is not this key's, or damaged (never used)"

    def __contains__(self, key: str) -> bool:
        return self._path(key).is_file()


def _binding(key: str, target: str) -> str:
    return json.dumps({"key": key, "target": target}, sort_keys=True)


def _binding_problem(binding: str, key: str, target: Target | None) -> str | None:
    """Why an entry's binding says it is not ``key``'s result (for ``target``), or None."""
    try:
        b = json.loads(binding) if binding else None
    except ValueError:
        b = None
    if not isinstance(b, dict):
        return "it names no derivation key (written by an older mana, or not by mana)"
    if b.get("key") != key:
        return "it was made for another derivation key"
    if target is not None and b.get("target") != target.digest:
        return "it was made for another target"
    return None
