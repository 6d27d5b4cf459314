"""A : A' :: B → B', end to end (paper §3.1–3.6), in five stages (``Diagnostics.stage_ms``
times each under these names).

1. ``represent``: every clip as a DOF matrix (§3.1, ``represent.py``).
2. ``align_warp``: align A' to A and A to B by slope-limited DTW and compose them (§3.2,
   NOTES 13), so both examples are sampled once per B frame; warp them onto B's timeline
   (``warp.py``).
3. ``fit_transform``: judge the example pairs (``pairs.py``), fit a(t), b(t) per DOF
   (§3.3–3.4, ``model.py``) and transform B (§3.5, Eq. 7).
4. ``retime``: analogise the timing curves, refine and invert them, and resample B̃' onto
   B''s own timeline (§3.6, ``timing.py``).
5. ``cleanup``: clean up footskate (§3.7, ``footskate.py``): B's foot contacts, carried onto
   B''s timeline, pin B''s feet by leg IK, then again with the contacts a detector finds on
   the cleaned B'; where B''s path was transferred, the path first follows the planted feet
   (``glide.py``). Foot sliding before and after is reported either way, on both sets of
   contacts.

Several (A, A') pairs may be given (several takes of one example): each is aligned to B on
its own and their data terms add up in one fit.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Literal

import numpy as np

from . import params
from .align import Alignment, dtw, required_slope
from .contacts import Feet, FootError, detect_contacts, estimate_ground, find_feet, retime_contacts
from .cycles import Strikes, a_cycles, cycle_map, follow, foot_strikes, is_cyclic, sample, unwrap
from .errors import AnalogyError, ConfigError
from .features import pose_features, standardise
from .footskate import CleanupParams, OwnSliding, cleanup_own, own_foot_sliding
from .gate import shares
from .kinematics import body_height, positions
from .metrics import foot_sliding, penetration
from .model import LinearModel, Weights, fit
from .motion import GROUND, Motion, channel_curve, travelling_root
from .pairs import SCORE_WEIGHTS, PairLimits, PairScore, judge, length_ratio, verdict
from .represent import Layout, from_matrix, make_layout, to_matrix
from .stages import StageTimer
from .timing import Retiming, retime
from .warp import compose, resample, source_times, warp

# How far a pair's slope limit is widened for unequal lengths (NOTES 19) before the pair is
# refused: each limit is its own compiled kernel, whose time and run rows grow with it.
MAX_WIDENED_SLOPE = 32


@dataclass(frozen=True)
class AnalogyConfig:
    """What ``analogize`` does.

    Attributes
    ----------
    align : str
        ``"auto"``: DTW on z-normalised root-relative joint positions (NOTES 10); or one BVH
        channel ``"JOINT.CHANNEL"`` (``"Hips.Xrotation"``), the paper's single DOF.
    weights : Weights
        Smoothness weights w_a, w_b and the prior μ toward a = 1 (normalised units), each
        finite and in [0, 1e6].
    root : "transfer", "keep" or "auto"
        Transfer the root's path (heading and ground motion) from the examples, as the paper
        does, or keep B's own path and transfer only the poses (NOTES 18). "auto" transfers it
        only when B travels (its root covers at least ``TRAVELS`` body heights per second): a
        walk's change of pace carried onto a wave made the waving character walk off.
    root_mode : "local" or "world"
        Root DOFs in the character's own frame (NOTES 7) or the paper's world-frame deltas.
    model : "full" or "offset"
        The paper's time-varying a(t), b(t), or the baseline a = 1, b constant.
    shrink : float in [0, 1]
        How far the full model is pulled toward the offset: (1 − shrink)·full + shrink·offset.
    retime : bool
        Apply §3.6 (B' gets its own length and rhythm); off (the default) keeps B's timeline.
    slope : int
        DTW slope limit (the paper's 3), in [3, 10]. Pairs whose lengths differ by more get a
        wider limit, reported in the diagnostics (NOTES 19).
    band : int or None
        Optional Sakoe-Chiba half-width for DTW, in frames, in [0, 100000].
    cleanup : bool
        Apply §3.7's footskate cleanup to B' (default). Off, B' is the analogy's raw output
        (``A : A :: B`` then gives B exactly); the foot sliding is measured either way.
    feet : tuple of (ankle,) or (ankle, toe) joint-name tuples, or None
        The legs' foot joints, for skeletons whose names ``contacts.find_feet`` does not
        recognise; found by name by default.
    cycles : "off" or "auto"
        ``"auto"``: align locomotion step to step against every A cycle away from A's ends
        (``cycles.py``, NOTES 20) when B and every A show enough alternating foot strikes,
        else the DTW; ``"off"``: always the DTW of §3.2.
    cleanup_glide : float in [0, 1]
        Share of the planted feet's sliding the cleanup gives to the root's ground path
        before pinning the feet by leg IK (``glide.py``), where the path was transferred
        (``root``); 0: only the legs move.
    gate : float or None
        σ of the per-joint share of the change (``gate.py``): a joint B moves much more or less
        than A takes less of it, B̃' = B + k·(a·B + b − B), k = exp(−z²/2σ²); None: every
        joint takes all of it (the paper). In (0, 1000].
    cleanup_root_height : bool
        Let the cleanup lower or raise the root where a planted foot is out of reach (§3.7);
        off, only the legs move.
    cycles_per_pair : int or None
        With cycles, use at most this many A cycles per pair (those nearest A's middle); None:
        every cycle away from A's ends.
    pair_limits : PairLimits or None
        Example pairs scoring beyond these are left out of the fit (``pairs.py``, NOTES 21);
        if every pair does, the analogy is refused. None fits every pair whatever its scores.
    """

    align: str = "auto"
    weights: Weights = field(default_factory=Weights)
    # "auto", not the paper's "transfer": transferring a walk's path onto waves and raises made
    # B' walk off and the cleanup then wrecked its legs (bench/RESULTS.md, "Quality benchmark",
    # finding 2: tuning-half median gain 0.85 with transfer, 1.06 with auto).
    root: Literal["transfer", "keep", "auto"] = "auto"
    root_mode: Literal["local", "world"] = "local"
    model: Literal["full", "offset"] = "full"
    # Half-way to the offset: the full model overfits where A and B differ in content; 0.5 had
    # the best tuning-half median gain of the fit grid (bench/RESULTS.md, "Quality benchmark",
    # finding 3).
    shrink: float = 0.5
    # Off: on the tuning half §3.6 doubled the cadence error (0.52 vs 0.26 steps/s against the
    # captured truth) for no pose gain (bench/RESULTS.md, "Quality benchmark", finding 4).
    retime: bool = False
    slope: int = 3
    band: int | None = None
    cleanup: bool = True
    feet: tuple[tuple[str, ...], ...] | None = None
    pair_limits: PairLimits | None = field(default_factory=PairLimits)
    cycles: Literal["off", "auto"] = "off"
    cycles_per_pair: int | None = None
    # The root's path follows the planted feet before they are pinned, and the cleanup leaves
    # the root's height alone: pinning feet where the transferred path slid them, with the root
    # lowered to reach, cost the turning walks their gain; on the tuning half median gain 1.063
    # -> 1.106 (turning walks 1.120 -> 1.342, without cleanup 1.351), sliding after 0.081 ->
    # 0.076 cm per contact frame on B's contacts, 0.076 -> 0.074 on B''s own (bench/RESULTS.md,
    # "Cleanup that keeps the poses").
    cleanup_glide: float = 1.0
    cleanup_root_height: bool = False
    gate: float | None = None

    def __post_init__(self) -> None:
        """Check every field once, here, against ``engine.params.PARAMS``, so a bad value fails
        before any clip is touched (``feet`` is checked against the skeleton, by
        ``contacts.find_feet``).

        Raises
        ------
        ConfigError
            Naming the setting and its allowed range (see ``engine.params``).
        """
        for name, typ in (("weights", Weights), ("pair_limits", PairLimits)):
            value = getattr(self, name)
            if not isinstance(value, typ) and not (name == "pair_limits" and value is None):
                raise ConfigError(name, f"must be a {typ.__name__}, got {type(value).__name__}")
        params.check(self)


@dataclass
class Diagnostics:
    """What happened, for reports and provenance.

    ``alignment_costs``: DTW cost per frame of path, per alignment (feature units², z-normalised
    for ``align="auto"``). ``slopes``: the limit each alignment used; ``widened`` lists those
    beyond ``config.slope``. ``fit_residual``: RMS misfit of the examples (normalised units).
    ``length_ratio``: len(B') / len(B). ``stage_ms``: wall time per stage.

    Footskate (§3.7), on B's foot contacts carried onto B''s timeline; lengths in skeleton
    units ("cm": centimetres for the Bandai files, ~5.64 cm for CMU's):
    ``contacts``: number of contacts (per foot joint). ``foot_slide_before`` /
    ``foot_slide_after``: ground distance planted joints slide, units per contact frame, before
    and after cleanup; ``foot_slide_total_before`` / ``_after``: the same summed over the clip,
    units. ``penetration_before`` / ``_after``: the deepest a foot joint goes below its rest
    height on B's floor, units. ``cleanup_max_joint_change``: the largest rotation change
    cleanup made to any joint on any frame, degrees; ``cleanup_max_root_shift``: its largest
    vertical root shift, units. Without cleanup the "after" values equal the "before" ones.
    ``cleanup_note``: why nothing was measured or cleaned (no foot joints found), else "".
    ``contacts_own`` (on the final B'), ``foot_slide_own_before`` / ``_after``: the sliding
    measured the other way, on contacts detected on B' itself (height and speed, its own
    floor: the detector and measure a captured clip is judged by,
    ``footskate.own_foot_sliding``), before and after cleanup (after: detected again on the
    cleaned clip). A B' that slides fast before cleanup may show no contacts of its own: then the
    value is None ("not measured"), never 0.

    ``alignment``: "dtw" (§3.2) or "cycles" (``cycles.py``); ``steps``: alternating steps found
    on each A and on B (and ``a_cycles``, the A cycles each pair contributed), when looked for.
    With cycles, ``alignment_costs`` holds only the A'->A alignments.

    Example pairs (``pairs.py``): ``pair_scores``, one dict per pair given (``PairScore``:
    length ratio, A'->A alignment cost per frame, fit residual alone, excluded, reasons);
    ``excluded_pairs``: the pairs left out of the fit; ``verdict``: one line when an input
    looks unfit, else "".

    ``root``: how B''s path was made, "transfer" or "keep" (what ``root = "auto"`` chose).
    """

    frames: dict[str, list[int] | int]
    alignment_costs: dict[str, float]
    slopes: dict[str, int]
    widened: list[str]
    fit_residual: float
    length_ratio: float
    stage_ms: dict[str, float]
    contacts: int = 0
    foot_slide_before: float = 0.0
    foot_slide_after: float = 0.0
    foot_slide_total_before: float = 0.0
    foot_slide_total_after: float = 0.0
    penetration_before: float = 0.0
    penetration_after: float = 0.0
    cleanup_max_joint_change: float = 0.0
    cleanup_max_root_shift: float = 0.0
    cleanup_note: str = ""
    contacts_own: int = 0
    foot_slide_own_before: float | None = None
    foot_slide_own_after: float | None = None
    alignment: str = "dtw"
    steps: dict = field(default_factory=dict)
    pair_scores: list[dict] = field(default_factory=list)
    excluded_pairs: list[int] = field(default_factory=list)
    verdict: str = ""
    root: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(eq=False)
class AnalogyResult:
    """B' and how it was made: the layout of DOFs, the fitted model a(t), b(t) on B's
    timeline, the retiming, and diagnostics."""

    motion: Motion
    layout: Layout
    model: LinearModel
    retiming: Retiming
    diagnostics: Diagnostics


# Below this many body heights per second of net ground travel, B counts as in place for
# root = "auto". On the Bandai developer set: walks, turns and runs cover 0.27-2.7 body heights
# per second, waves and raises at most 0.017 (bench/RESULTS.md, "Quality benchmark").
TRAVELS = 0.15


def travel_speed(m: Motion) -> float:
    """Net horizontal travel of the travelling root over the clip's duration, units per second."""
    root = travelling_root(m.skeleton, [m])
    p = positions(m)[:, root]
    return float(np.hypot(*(p[-1, GROUND] - p[0, GROUND])) / m.duration)


def _as_list(x: Motion | list[Motion] | tuple[Motion, ...]) -> list[Motion]:
    return [x] if isinstance(x, Motion) else list(x)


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


def _channel_feature(m: Motion, spec: str) -> np.ndarray:
    try:
        return channel_curve(m, spec)
    except ValueError as e:
        raise AnalogyError(f"--align {e}") from None


def _align(fx: np.ndarray, fy: np.ndarray, config: AnalogyConfig, name: str, diag: Diagnostics) -> Alignment:
    fx, fy = standardise([fx, fy])
    slope = max(config.slope, required_slope(fx.shape[0], fy.shape[0]))
    if slope > MAX_WIDENED_SLOPE:  # NOTES 19: widen the limit, or refuse with a clear message
        raise AnalogyError(
            f"{name}: lengths {fx.shape[0]} and {fy.shape[0]} frames differ more than {MAX_WIDENED_SLOPE}x;"
            " trim the longer clip (a range) to the part that matches"
        )
    if slope > config.slope:
        diag.widened.append(name)
    al = dtw(fx, fy, slope=slope, band=config.band)
    diag.alignment_costs[name] = al.cost / al.path_x.size
    diag.slopes[name] = slope
    return al


def analogize(
    a: Motion | list[Motion],
    a_prime: Motion | list[Motion],
    b: Motion,
    config: AnalogyConfig | None = None,
    *,
    range_a: tuple[int | None, int | None] | list | None = None,
    range_a_prime: tuple[int | None, int | None] | list | None = None,
    range_b: tuple[int | None, int | None] | None = None,
) -> AnalogyResult:
    """Make B' from B as A' is made from A.

    Parameters
    ----------
    a, a_prime : Motion, or lists of Motions of equal length (several example pairs)
    b : Motion
        The target; B' is written on its skeleton, starting where and facing the way it does.
    config : AnalogyConfig
    range_a, range_a_prime, range_b : (start, end) frames, end exclusive, optional
        Trim the clips first (the paper lets the user pick start and end frames). For several
        pairs, ``range_a`` / ``range_a_prime`` may be lists of ranges.

    Returns
    -------
    AnalogyResult

    Raises
    ------
    AnalogyError
        Mismatched skeletons or frame rates, an unknown alignment channel, a bad range.

    The stages are those of the module docstring; their wall times are
    ``diagnostics.stage_ms``.
    """
    config = config or AnalogyConfig()
    timer = StageTimer()
    with timer("represent"):
        a_list, ap_list, b = _inputs(a, a_prime, b, range_a, range_a_prime, range_b)
        feet = _find_feet(b, config)
        layout = make_layout(b.skeleton, [*a_list, *ap_list, b], reference_motions=a_list, root_mode=config.root_mode)
        xa = [to_matrix(m, layout) for m in a_list]
        xap = [to_matrix(m, layout) for m in ap_list]
        xb = to_matrix(b, layout)

    with timer("align_warp"):
        diag = Diagnostics(
            frames={"a": [m.n_frames for m in a_list], "a_prime": [m.n_frames for m in ap_list], "b": b.n_frames},
            alignment_costs={},
            slopes={},
            widened=[],
            fit_residual=0.0,
            length_ratio=1.0,
            stage_ms={},
        )
        height = body_height(b)
        floor = np.where(layout.angular, 1e-2, 1e-3 * height)
        on_b = _examples_on_b(a_list, ap_list, b, xa, xap, layout, feet, config, diag)

    with timer("fit_transform"):
        keep = _judge_pairs(on_b.scores, on_b.wa, on_b.wap, floor, config, diag, b.name)
    if diag.excluded_pairs:
        # Start again from the fit pairs alone: the excluded ones must leave no trace, not even
        # in the reference rotations of the layout or the normalisation of the fit.
        return _without_excluded(a_list, ap_list, b, keep, config, diag, timer)
    with timer("fit_transform"):
        model, bt = _transform(on_b, xa, xb, b, layout, floor, height, config, diag)

    with timer("retime"):
        retiming, xbp = _retime(on_b, bt, b.n_frames, layout, config)
        motion = from_matrix(xbp, layout, template=b)
        motion.name = f"{b.name}'"

    with timer("cleanup"):
        motion = _footskate(b, motion, retiming, feet, config, diag)

    diag.length_ratio = retiming.length_ratio
    diag.stage_ms = timer.ms
    return AnalogyResult(motion=motion, layout=layout, model=model, retiming=retiming, diagnostics=diag)


def _inputs(
    a: Motion | list[Motion],
    a_prime: Motion | list[Motion],
    b: Motion,
    range_a: tuple[int | None, int | None] | list | None,
    range_a_prime: tuple[int | None, int | None] | list | None,
    range_b: tuple[int | None, int | None] | None,
) -> tuple[list[Motion], list[Motion], Motion]:
    """The example pairs and B, trimmed to their ranges and checked to make an analogy: as
    many A as A', frames in every clip, one skeleton and one frame rate."""
    a_list, ap_list = _as_list(a), _as_list(a_prime)
    if len(a_list) != len(ap_list) or not a_list:
        raise AnalogyError(f"need as many A as A' clips (got {len(a_list)} and {len(ap_list)})")
    ra = range_a if isinstance(range_a, list) else [range_a] * len(a_list)
    rap = range_a_prime if isinstance(range_a_prime, list) else [range_a_prime] * len(ap_list)
    a_list = [_trim(m, r) for m, r in zip(a_list, ra, strict=True)]
    ap_list = [_trim(m, r) for m, r in zip(ap_list, rap, strict=True)]
    b = _trim(b, range_b)
    for m in [*a_list, *ap_list, b]:
        if m.n_frames == 0:  # a valid BVH ("Frames: 0"), but there is nothing to analogise
            raise AnalogyError(f"{m.name or 'clip'}: has no frames")
    for m in [*a_list, *ap_list]:
        try:
            m.skeleton.check_same_topology(b.skeleton, f"{m.name} vs {b.name}")
        except ValueError as e:
            raise AnalogyError(str(e)) from None
        if not np.isclose(m.frame_time, b.frame_time, rtol=1e-3):
            raise AnalogyError(
                f"{m.name} vs {b.name}: frame rates differ ({m.fps:.4g} vs {b.fps:.4g} fps); resample first"
            )
    return a_list, ap_list, b


def _find_feet(b: Motion, config: AnalogyConfig) -> Feet | None:
    """B's foot joints (``config.feet`` or found by name), or None when none are found by name."""
    try:
        return find_feet(b.skeleton, config.feet)
    except FootError as e:
        if config.feet is not None:
            raise AnalogyError(f"{b.name}: {e}") from None
        return None  # a skeleton without recognisable feet: no cleanup, said in the diagnostics


@dataclass
class _OnB:
    """The example pairs on B's timeline, per pair: a list with one entry per A cycle used (one
    entry without cycles). ``wa``, ``wap``: A and A' DOF matrices sampled once per B frame;
    ``sa``, ``sap``: their timing curves S_A, S_A' (§3.6); ``slopes``: the slope limits the
    timing fit needs (B side, A' side); ``scores``: the pair scores so far."""

    wa: list[list[np.ndarray]] = field(default_factory=list)
    wap: list[list[np.ndarray]] = field(default_factory=list)
    sa: list[list[np.ndarray]] = field(default_factory=list)
    sap: list[list[np.ndarray]] = field(default_factory=list)
    slopes: list[tuple[int, int]] = field(default_factory=list)
    scores: list[PairScore] = field(default_factory=list)


def _examples_on_b(
    a_list: list[Motion],
    ap_list: list[Motion],
    b: Motion,
    xa: list[np.ndarray],
    xap: list[np.ndarray],
    layout: Layout,
    feet: Feet | None,
    config: AnalogyConfig,
    diag: Diagnostics,
) -> _OnB:
    """§3.2: align A' to A and A to B (or cycle to cycle) and warp both examples onto B's
    timeline; score each pair's alignment."""
    if config.align == "auto":
        feats = {id(m): pose_features(m, layout.root) for m in [*a_list, *ap_list, b]}
    else:
        feats = {id(m): _channel_feature(m, config.align) for m in [*a_list, *ap_list, b]}
    n_b = b.n_frames
    out = _OnB()
    strikes = _strikes(a_list, b, feet, config, diag)
    for p, (ma, map_) in enumerate(zip(a_list, ap_list, strict=True)):
        al_apa = _align(feats[id(map_)], feats[id(ma)], config, f"A'{p}->A{p}", diag)
        if strikes is not None:
            ap_of_a = source_times(al_apa.path_x, al_apa.path_y, map_.n_frames, ma.n_frames)[0]
            got, need = _by_cycles(xa[p], xap[p], ap_of_a, strikes[p], strikes[-1], n_b, layout.delta, config)
            for lst, per_pair in zip(got, (out.wa, out.wap, out.sa, out.sap), strict=True):
                per_pair.append(lst)
            out.slopes.append((need, al_apa.slope))
        else:
            al_ab = _align(feats[id(ma)], feats[id(b)], config, f"A{p}->B", diag)
            ap_b = compose((al_apa.path_x, al_apa.path_y), (al_ab.path_x, al_ab.path_y))
            out.wa.append([warp(xa[p], al_ab.path_x, al_ab.path_y, n_b, layout.delta)])
            out.wap.append([warp(xap[p], ap_b[0], ap_b[1], n_b, layout.delta)])
            out.sa.append([source_times(al_ab.path_x, al_ab.path_y, ma.n_frames, n_b)[0]])
            out.sap.append([source_times(ap_b[0], ap_b[1], map_.n_frames, n_b)[0]])
            out.slopes.append((al_ab.slope, al_apa.slope))
        out.scores.append(
            PairScore(
                pair=p,
                frames_a=ma.n_frames,
                frames_a_prime=map_.n_frames,
                length_ratio=length_ratio(ma.n_frames, map_.n_frames),
                align_cost=diag.alignment_costs[f"A'{p}->A{p}"],
            )
        )
    return out


def _transform(
    on_b: _OnB,
    xa: list[np.ndarray],
    xb: np.ndarray,
    b: Motion,
    layout: Layout,
    floor: np.ndarray,
    height: float,
    config: AnalogyConfig,
    diag: Diagnostics,
) -> tuple[LinearModel, np.ndarray]:
    """§3.3–3.5: fit a(t), b(t) on every kept pair and transform B (Eq. 7); B's own path where
    the root is kept. ``xa``: the A clips' own DOF matrices (for ``config.gate``). Returns the
    model and B̃, (frames of B, dofs)."""
    wa, wap = ([x for per_pair in lst for x in per_pair] for lst in (on_b.wa, on_b.wap))
    model = fit(wa, wap, config.weights, floor=floor, kind=config.model, shrink=config.shrink)
    bt = model.apply(xb)
    if config.gate is not None:  # each joint takes the share of the change its likeness to A earns
        bt = xb + shares(xa, xb, layout, float(config.gate)) * (bt - xb)
    diag.root = config.root
    if diag.root == "auto":
        diag.root = "transfer" if travel_speed(b) >= TRAVELS * height else "keep"
    if diag.root == "keep":
        bt[:, layout.path] = xb[:, layout.path]
    diag.fit_residual = model.residual
    return model, bt


def _retime(
    on_b: _OnB, bt: np.ndarray, n_b: int, layout: Layout, config: AnalogyConfig
) -> tuple[Retiming, np.ndarray]:
    """§3.6 when ``config.retime``: B̃ resampled onto B''s own timeline; else B's timeline.
    Returns the retiming and B' as a DOF matrix, (frames of B', dofs)."""
    if not config.retime:
        frames = np.arange(n_b, dtype=float)
        return Retiming(b_prime_of_b=frames, b_of_b_prime=frames), bt
    sa, sap = ([x for per_pair in lst for x in per_pair] for lst in (on_b.sa, on_b.sap))
    slope = max(max(s) for s in on_b.slopes)
    retiming = retime(sa, sap, config.weights, slope_limit=slope)
    return retiming, resample(bt, retiming.b_of_b_prime, layout.delta)


def _by_cycles(
    xa: np.ndarray,
    xap: np.ndarray,
    ap_of_a: np.ndarray,
    st_a: Strikes,
    st_b: Strikes,
    n_b: int,
    delta: np.ndarray,
    config: AnalogyConfig,
) -> tuple[tuple[list[np.ndarray], ...], int]:
    """One pair on B's timeline by cycles (``cycles.py``): per A cycle used, A and A' sampled
    once per B frame and their timing curves S_A, S_A' (§3.6); and the slope limit the timing
    fit needs (the largest local A'/A rate ratio, at least ``config.slope``)."""
    got: tuple[list[np.ndarray], ...] = ([], [], [], [])
    need = config.slope
    for c in a_cycles(st_a, config.cycles_per_pair):
        ta, ra = cycle_map(st_b, n_b, st_a, c, xa.shape[0])
        tap, rap = follow(ta, ra, ap_of_a)
        values = (sample(xa, ta, ra, delta), sample(xap, tap, rap, delta), unwrap(ta, ra), unwrap(tap, rap))
        for lst, v in zip(got, values, strict=True):
            lst.append(v)
        ratio = rap / ra
        need = max(need, int(np.ceil(max(ratio.max(), 1.0 / max(ratio.min(), 1e-9)))))
    return got, need


def _strikes(
    a_list: list[Motion], b: Motion, feet: Feet | None, config: AnalogyConfig, diag: Diagnostics
) -> list[Strikes] | None:
    """Foot strikes of every A and of B (last) when the analogy aligns cycle to cycle, else None.

    ``config.cycles == "auto"``: when B and every A show at least ``cycles.MIN_STEPS``
    alternating steps (locomotion); otherwise, and for skeletons without recognised feet, the
    DTW of §3.2. The choice and the step counts are in the diagnostics.
    """
    diag.alignment = "dtw"
    if config.cycles == "off" or feet is None:
        return None
    found = [foot_strikes(m, feet) for m in [*a_list, b]]
    diag.steps = {"a": [s.n_steps for s in found[:-1]], "b": found[-1].n_steps}
    if not all(is_cyclic(s) for s in found):
        return None
    diag.alignment = "cycles"
    diag.steps["a_cycles"] = [len(a_cycles(s, config.cycles_per_pair)) for s in found[:-1]]
    return found


def _without_excluded(
    a_list: list[Motion],
    ap_list: list[Motion],
    b: Motion,
    keep: list[int],
    config: AnalogyConfig,
    diag: Diagnostics,
    timer: StageTimer,
) -> AnalogyResult:
    """The analogy made with the kept pairs only, carrying the scores of all the pairs given
    (their alignments, slopes, verdict) and the time spent scoring them."""
    result = analogize([a_list[p] for p in keep], [ap_list[p] for p in keep], b, replace(config, pair_limits=None))
    d = result.diagnostics
    # (alignment and steps are the rerun's own: it decides again, on the kept pairs)
    for name in ("frames", "alignment_costs", "slopes", "widened", "pair_scores", "excluded_pairs", "verdict"):
        setattr(d, name, getattr(diag, name))
    timer.add(d.stage_ms)
    d.stage_ms = timer.ms
    return result


def _judge_pairs(
    scores: list[PairScore],
    wa: list[list[np.ndarray]],
    wap: list[list[np.ndarray]],
    floor: np.ndarray,
    config: AnalogyConfig,
    diag: Diagnostics,
    b_name: str,
) -> list[int]:
    """Score each pair's own fit, judge every pair (``pairs.py``) and return the pairs to fit.

    Raises AnalogyError, one line naming B, when every pair is unfit: a B' made from them
    falls apart (NOTES 21), and an error says why where a broken clip would not.
    """
    for s in scores:
        p = s.pair
        s.fit_residual = fit(wa[p], wap[p], SCORE_WEIGHTS, floor=floor).residual
    if config.pair_limits is not None:
        judge(scores, config.pair_limits)
    diag.pair_scores = [s.to_dict() for s in scores]
    diag.excluded_pairs = [s.pair for s in scores if s.excluded]
    diag.verdict = verdict(scores)
    keep = [s.pair for s in scores if not s.excluded]
    if not keep:
        raise AnalogyError(f"{b_name}: every example pair looks unfit: {diag.verdict}")
    return keep


def _measured(own: OwnSliding) -> float | None:
    """Own-contact sliding per contact frame, or None when the detector found no contact: a
    B' that slides fast has none of its own, and 0 would read as "no sliding at all"."""
    return own.per_frame if own.contacts else None


def _footskate(
    b: Motion, b_prime: Motion, retiming: Retiming, feet: Feet | None, config: AnalogyConfig, diag: Diagnostics
) -> Motion:
    """§3.7 on B': detect contacts on B (B' slides where B was planted, so on B' itself a
    sliding foot would not even count as planted), carry them through the retiming, measure,
    clean. B's floor is B''s floor."""
    if feet is None:
        diag.cleanup_note = "no foot joints found by name; nothing measured or cleaned (name them: feet=...)"
        return b_prime
    ground = estimate_ground(b, feet)
    contacts = retime_contacts(detect_contacts(b, feet, ground), retiming.b_of_b_prime)
    before = foot_sliding(b_prime, contacts)
    diag.contacts = contacts.n_contacts
    diag.foot_slide_before = diag.foot_slide_after = before.per_frame
    diag.foot_slide_total_before = diag.foot_slide_total_after = before.total
    diag.penetration_before = diag.penetration_after = penetration(b_prime, ground, feet)
    own = own_foot_sliding(b_prime, feet)
    diag.contacts_own = own.contacts
    diag.foot_slide_own_before = diag.foot_slide_own_after = _measured(own)
    if not config.cleanup:
        return b_prime
    # Cleaned on B's contacts and then also on those a detector finds on the cleaned B'
    # (footskate.cleanup_own): the second is how a captured clip's sliding is judged.
    # The path follows the feet only where it was transferred: a kept path is B's own, which
    # B's legs already agree with (bench/RESULTS.md, "Cleanup that keeps the poses").
    glide = float(config.cleanup_glide) if diag.root == "transfer" else 0.0
    params = CleanupParams(glide=glide, root=bool(config.cleanup_root_height))
    result = cleanup_own(b_prime, contacts, params)
    own = own_foot_sliding(result.motion, feet)
    diag.contacts_own = own.contacts
    diag.foot_slide_own_after = _measured(own)
    after = foot_sliding(result.motion, contacts)
    diag.foot_slide_after = after.per_frame
    diag.foot_slide_total_after = after.total
    diag.penetration_after = penetration(result.motion, ground, feet)
    diag.cleanup_max_joint_change = result.max_joint_change
    diag.cleanup_max_root_shift = result.max_root_shift
    if len(result.legs) < len(feet.sides):
        diag.cleanup_note = "legs without three rotation channels per joint were left alone"
    return result.motion
