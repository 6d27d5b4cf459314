"""The example pairs of an analogy, prepared once for any number of targets.

Everything that depends on the examples alone — their DOF matrices on one layout, their
alignment features, the A'→A alignments of §3.2 and the pairs' own scores (``pairs.py``) — is
computed here, once per run, and reused for every target B (``analogy.transfer``). What a
target adds is its own alignments A_k→B, the relevance of each pair to it
(``relevance.py``), the fit and the cleanup.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .align import Alignment, dtw, required_slope
from .config import AnalogyConfig
from .contacts import FootError, find_feet
from .cycles import Strikes, foot_strikes
from .errors import AnalogyError
from .features import pose_features, standardise
from .kinematics import body_height
from .motion import Motion, channel_curve, travelling_root
from .pairs import PairScore, judge, length_ratio
from .relevance import point_speeds
from .represent import Layout, make_layout, to_matrix
from .stages import StageTimer

# How far a pair's slope limit is widened for unequal lengths (NOTES 19) before the pair is
# refused: the DP's time and run rows grow with the limit.
MAX_WIDENED_SLOPE = 32


@dataclass
class Aligned:
    """What one alignment says, for the diagnostics: cost per path step and the slope used."""

    costs: dict[str, float] = field(default_factory=dict)
    slopes: dict[str, int] = field(default_factory=dict)
    widened: list[str] = field(default_factory=list)


@dataclass(eq=False)
class ExampleSet:
    """K example pairs (A_k, A'_k), ready for ``analogy.transfer``.

    Attributes
    ----------
    a, a_prime : list of Motion
        The pairs, trimmed to their ranges.
    layout : Layout
        DOF columns and reference rotations (the A's, NOTES 16).
    xa, xap : list of ndarray, each (frames, dofs)
        Their DOF matrices.
    feats_a, feats_ap : list of ndarray
        Alignment features (``features.pose_features`` for ``align="auto"``, else the channel).
    points_a : list of ndarray, each (frames, points, 3)
        A's root-relative points, for the relevance of each pair to a target.
    speeds_a : list of ndarray, each (points,)
        Their RMS speeds, body heights per second (``relevance.point_speeds``).
    apa : list of Alignment
        A'_k → A_k.
    scores : list of PairScore
        Each pair's own scores, judged against the config's limits.
    aligned : Aligned
        The A'→A alignments' costs and slopes, named ``A'k->Ak``.
    strikes : list of Strikes or None
        Each A's foot strikes when the config aligns by cycles (and feet were found).
    ms : dict
        Wall time spent preparing, per stage name.
    """

    a: list[Motion]
    a_prime: list[Motion]
    layout: Layout
    xa: list[np.ndarray]
    xap: list[np.ndarray]
    feats_a: list[np.ndarray]
    feats_ap: list[np.ndarray]
    points_a: list[np.ndarray]
    speeds_a: list[np.ndarray]
    apa: list[Alignment]
    scores: list[PairScore]
    aligned: Aligned
    strikes: list[Strikes] | None
    config: AnalogyConfig
    ms: dict[str, float] = field(default_factory=dict)

    @property
    def n_pairs(self) -> int:
        return len(self.a)

    def subset(self, keep: list[int], b: Motion) -> ExampleSet:
        """The kept pairs alone, prepared again as if only they had been given (their pair i
        is pair ``keep[i]`` here), for target ``b``.

        The excluded pairs leave no trace, not even in the layout's reference rotations; the
        pair limits are off (the kept pairs passed them). Where B's root choice differs from
        the kept pairs' own (``motion.travelling_root``), the layout is made with B among the
        clips and every matrix and feature is made again on it.
        """
        config = replace(self.config, pair_limits=None)
        a = [self.a[p] for p in keep]
        ap = [self.a_prime[p] for p in keep]
        sub = prepare(a, ap, config)
        if travelling_root(b.skeleton, [*a, *ap, b]) != sub.layout.root:
            sub.layout = make_layout(b.skeleton, [*a, *ap, b], reference_motions=a, root_mode=config.root_mode)
            sub.xa = [to_matrix(m, sub.layout) for m in a]
            sub.xap = [to_matrix(m, sub.layout) for m in ap]
            sub.feats_a = [features_of(m, sub.layout, config.align) for m in a]
            sub.feats_ap = [features_of(m, sub.layout, config.align) for m in ap]
            sub.points_a = [pose_features(m, sub.layout.root) for m in a]
            sub.speeds_a = [point_speeds(pt, body_height(m), m.fps) for pt, m in zip(sub.points_a, a, strict=True)]
        return sub


def align(fx: np.ndarray, fy: np.ndarray, slope_min: int, band: int | None, name: str, into: Aligned) -> Alignment:
    """§3.2's slope-limited DTW of x onto y on z-normalised features (``standardise``), the limit
    widened for unequal lengths (NOTES 19) and said so in ``into``."""
    fx, fy = standardise([fx, fy])
    slope = max(slope_min, required_slope(fx.shape[0], fy.shape[0]))
    if slope > MAX_WIDENED_SLOPE:  # NOTES 19: widen the limit, or refuse with a clear message
        raise AnalogyError(
            f"{name}: lengths {fx.shape[0]} and {fy.shape[0]} frames differ more than {MAX_WIDENED_SLOPE}x;"
            " trim the longer clip (a range) to the part that matches"
        )
    if slope > slope_min:
        into.widened.append(name)
    al = dtw(fx, fy, slope=slope, band=band)
    into.costs[name] = al.cost / al.path_x.size
    into.slopes[name] = slope
    return al


def features_of(m: Motion, layout: Layout, spec: str) -> np.ndarray:
    """The alignment features of a clip: joint positions for ``"auto"``, else one channel."""
    if spec == "auto":
        return pose_features(m, layout.root)
    try:
        return channel_curve(m, spec)
    except ValueError as e:
        raise AnalogyError(f"--align {e}") from None


def _trim(m: Motion, rng: tuple[int | None, int | None] | None) -> Motion:
    if rng is None:
        return m
    start, end = rng
    if (start is not None and not 0 <= start < m.n_frames) or (end is not None and not 0 < end <= m.n_frames):
        raise AnalogyError(f"{m.name}: range {start}:{end} is outside its {m.n_frames} frames")
    try:
        return m.trim(start, end)
    except ValueError as e:
        raise AnalogyError(str(e)) from None


def trimmed(ms: list[Motion], ranges: tuple | list | None) -> list[Motion]:
    """The clips cut to their ranges (one range for all, or a list of one per clip)."""
    rs = ranges if isinstance(ranges, list) else [ranges] * len(ms)
    if len(rs) != len(ms):
        raise AnalogyError(f"{len(rs)} ranges for {len(ms)} clips")
    return [_trim(m, r) for m, r in zip(ms, rs, strict=True)]


def check_frames(ms: list[Motion]) -> None:
    for m in ms:
        if m.n_frames == 0:  # a valid BVH ("Frames: 0"), but there is nothing to analogise
            raise AnalogyError(f"{m.name or 'clip'}: has no frames")


def check_match(m: Motion, b: Motion) -> None:
    """One skeleton and one frame rate, or an AnalogyError naming both clips."""
    try:
        m.skeleton.check_same_topology(b.skeleton, f"{m.name} vs {b.name}")
    except ValueError as e:
        raise AnalogyError(str(e)) from None
    if not np.isclose(m.frame_time, b.frame_time, rtol=1e-3):
        raise AnalogyError(f"{m.name} vs {b.name}: frame rates differ ({m.fps:.4g} vs {b.fps:.4g} fps); resample first")


def prepare(
    a: Motion | list[Motion],
    a_prime: Motion | list[Motion],
    config: AnalogyConfig,
    *,
    range_a: tuple[int | None, int | None] | list | None = None,
    range_a_prime: tuple[int | None, int | None] | list | None = None,
) -> ExampleSet:
    """The example pairs, checked, aligned A'→A and judged, once for every target.

    Parameters
    ----------
    a, a_prime : Motion, or lists of Motions of equal length
    config : AnalogyConfig
    range_a, range_a_prime : (start, end) frames, end exclusive, or lists of them, optional

    Raises
    ------
    AnalogyError
        Unequal numbers of A and A', an empty clip, mismatched skeletons or frame rates among
        the examples, a bad range, or every pair beyond the config's limits (NOTES 21).
    """
    timer = StageTimer()
    with timer("represent"):
        a_list = [a] if isinstance(a, Motion) else list(a)
        ap_list = [a_prime] if isinstance(a_prime, Motion) else list(a_prime)
        if len(a_list) != len(ap_list) or not a_list:
            raise AnalogyError(f"need as many A as A' clips (got {len(a_list)} and {len(ap_list)})")
        a_list, ap_list = trimmed(a_list, range_a), trimmed(ap_list, range_a_prime)
        check_frames([*a_list, *ap_list])
        for m in [*a_list[1:], *ap_list]:
            check_match(m, a_list[0])
        layout = make_layout(a_list[0].skeleton, [*a_list, *ap_list], reference_motions=a_list,
                             root_mode=config.root_mode)
    with timer("align_warp"):
        aligned = Aligned()
        feats_a = [features_of(m, layout, config.align) for m in a_list]
        feats_ap = [features_of(m, layout, config.align) for m in ap_list]
        points_a = feats_a if config.align == "auto" else [pose_features(m, layout.root) for m in a_list]
        speeds_a = [point_speeds(pt, body_height(m), m.fps) for pt, m in zip(points_a, a_list, strict=True)]
        apa = [
            align(fap, fa, config.slope, config.band, f"A'{p}->A{p}", aligned)
            for p, (fa, fap) in enumerate(zip(feats_a, feats_ap, strict=True))
        ]
        scores = [
            PairScore(pair=p, frames_a=ma.n_frames, frames_a_prime=map_.n_frames,
                      length_ratio=length_ratio(ma.n_frames, map_.n_frames), align_cost=aligned.costs[f"A'{p}->A{p}"])
            for p, (ma, map_) in enumerate(zip(a_list, ap_list, strict=True))
        ]
        if config.pair_limits is not None:
            judge(scores, config.pair_limits)
        strikes = _strikes(a_list, config)
    with timer("represent"):
        xa = [to_matrix(m, layout) for m in a_list]
        xap = [to_matrix(m, layout) for m in ap_list]
    return ExampleSet(
        a=a_list, a_prime=ap_list, layout=layout, xa=xa, xap=xap, feats_a=feats_a, feats_ap=feats_ap,
        points_a=points_a, speeds_a=speeds_a, apa=apa, scores=scores, aligned=aligned, strikes=strikes,
        config=config, ms=timer.ms,
    )


def _strikes(a_list: list[Motion], config: AnalogyConfig) -> list[Strikes] | None:
    if config.cycles == "off":
        return None
    try:
        feet = find_feet(a_list[0].skeleton, config.feet)
    except FootError:
        return None
    return [foot_strikes(m, feet) for m in a_list]
