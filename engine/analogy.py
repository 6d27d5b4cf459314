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

Several (A, A') pairs may be given — an example set: one style captured for several kinds of
motion, or several takes. Each is aligned to B on its own; how much each counts, frame by
frame and joint by joint, and how far the examples are trusted at all follow from how well
each A matches B (``relevance.py``). What depends on the examples alone is prepared once
(``examples.prepare``) and reused for every target (``transfer``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Literal

import numpy as np

from . import params
from .contacts import Feet, FootError, detect_contacts, estimate_ground, find_feet, retime_contacts
from .cycles import Strikes, a_cycles, cycle_map, follow, foot_strikes, is_cyclic, sample, unwrap
from .errors import AnalogyError, ConfigError
from .examples import ExampleSet, align, check_frames, check_match, features_of, prepare, trimmed
from .features import pose_features
from .footskate import CleanupParams, OwnSliding, cleanup_own, own_foot_sliding
from .gate import shares
from .kinematics import body_height
from .metrics import foot_sliding, penetration
from .model import LinearModel, Weights, fit
from .motion import Motion, travelling_root
from .pairs import SCORE_WEIGHTS, PairLimits, PairScore, judge, verdict
from .relevance import Relevance, below, dof_joints, mismatch, point_joints, point_speeds, relevance, spread_mismatch
from .represent import Layout, from_matrix, make_layout, to_matrix
from .stages import StageTimer
from .timing import Retiming, invert, retime
from .warp import compose, resample, source_times, warp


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
        does, or keep B's own path and transfer only the poses (NOTES 18). "auto": B''s path is
        the transferred one where the examples are trusted and B's own where they are not,
        frame by frame (``relevance.py``): a walk's change of pace carried onto a wave made the
        waving character walk off.
    root_mode : "local" or "world"
        Root DOFs in the character's own frame (NOTES 7) or the paper's world-frame deltas.
    model : "full" or "offset"
        The paper's time-varying a(t), b(t), or the baseline a = 1, b constant.
    shrink : float in [0, 1]
        A fixed pull of the full model toward the offset, (1 − shrink)·full + shrink·offset, on
        top of the trust's (``relevance``). 0 (the default): only the trust pulls.
    retime : bool
        Apply §3.6 (B' gets its own length and rhythm), as far as the examples are trusted
        (``relevance``: B's own rate where they are not); off keeps B's timeline.
    relevance : "match" or "equal"
        ``"match"`` (``relevance.py``): each pair counts, per frame and joint, by how well its A
        matches B, and the examples are trusted by how well the best of them match — the full
        model, the retiming and the path where B moves as they do, the offset, B's timing and
        B's path where it does not. ``"equal"``: every pair counts the same and is trusted
        fully (the paper).
    relevance_width, spread_width, trust_width : float
        σ, ζ and τ of ``relevance.py``: how fast a pair's weight falls with its A's pose
        mismatch to B (body heights) and with how unlike B's its movement is, and how fast the
        trust in the examples falls with the latter.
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
    # finding 2); "auto" follows the trust, so B = A still gets A''s path.
    root: Literal["transfer", "keep", "auto"] = "auto"
    root_mode: Literal["local", "world"] = "local"
    model: Literal["full", "offset"] = "full"
    shrink: float = 0.0
    retime: bool = True
    relevance: Literal["match", "equal"] = "match"
    # Chosen on the tuning half of bench/example_sets.py, protocol (a) (bench/RESULTS.md,
    # "Example sets"): σ 0.1 and ζ 1.5 raised the set's median gain from 1.25 (σ 0.05, ζ 0.6)
    # to 1.33 and left a one-walk-pair recipe as it was; a wider τ raised the set's gain further
    # (1.35 at 0.8) but cost the walk pair on in-place targets (1.005 -> 0.978) and style.
    relevance_width: float = 0.1
    spread_width: float = 1.5
    trust_width: float = 0.6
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

    ``root``: how B''s path was made, "transfer", "keep" or "trust" (``root = "auto"``: as far
    as the examples are trusted).

    Relevance (``relevance.py``): ``pair_weights``, each pair's share of the fit (summing to 1,
    0 for a pair left out); ``left_out``: the pairs whose A matched B too poorly to count;
    ``pair_mismatch``: each pair's median mismatch to B, body heights; ``pair_spread``: how
    unlike B's its A's movement is over the whole body (dimensionless); ``trust``: the mean
    trust in the examples for the poses, the timing and the path, in [0, 1].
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
    pair_weights: list[float] = field(default_factory=list)
    left_out: list[int] = field(default_factory=list)
    pair_mismatch: list[float] = field(default_factory=list)
    pair_spread: list[float] = field(default_factory=list)
    trust: dict[str, float] = field(default_factory=dict)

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

    ``prepare`` then ``transfer``: for many targets, prepare the examples once and call
    ``transfer`` per target. The stages are those of the module docstring; their wall times
    (the preparation's included) are ``diagnostics.stage_ms``.
    """
    config = config or AnalogyConfig()
    examples = prepare(a, a_prime, config, range_a=range_a, range_a_prime=range_a_prime)
    result = transfer(examples, b, range_b=range_b)
    stage_ms = dict(result.diagnostics.stage_ms)
    for k, v in examples.ms.items():
        stage_ms[k] = stage_ms.get(k, 0.0) + v
    result.diagnostics.stage_ms = stage_ms
    return result


def transfer(examples: ExampleSet, b: Motion, *, range_b: tuple[int | None, int | None] | None = None) -> AnalogyResult:
    """B' for one target from prepared examples (``examples.prepare``).

    Raises
    ------
    AnalogyError
        B's skeleton or frame rate differs from the examples', a bad range, or every example
        pair is unfit (NOTES 21).
    """
    config: AnalogyConfig = examples.config
    timer = StageTimer()
    with timer("represent"):
        (b,) = trimmed([b], range_b)
        check_frames([b])
        for m in [*examples.a, *examples.a_prime]:
            check_match(m, b)
        keep = [s.pair for s in examples.scores if not s.excluded]
        if not keep:
            raise AnalogyError(f"{b.name}: every example pair looks unfit: {verdict(examples.scores)}")
        if len(keep) < examples.n_pairs or travelling_root(b.skeleton, [*examples.a, *examples.a_prime, b]) != (
            examples.layout.root
        ):
            # The excluded pairs must leave no trace, not even in the reference rotations of the
            # layout; and B's root must be the examples'.
            return _again(examples, keep, b, timer)
        feet = _find_feet(b, config)
        layout = examples.layout
        xb = to_matrix(b, layout)

    with timer("align_warp"):
        diag = Diagnostics(
            frames={"a": [m.n_frames for m in examples.a], "a_prime": [m.n_frames for m in examples.a_prime],
                    "b": b.n_frames},
            alignment_costs=dict(examples.aligned.costs),
            slopes=dict(examples.aligned.slopes),
            widened=list(examples.aligned.widened),
            fit_residual=0.0,
            length_ratio=1.0,
            stage_ms={},
        )
        height = body_height(b)
        floor = np.where(layout.angular, 1e-2, 1e-3 * height)
        on_b = _examples_on_b(examples, b, feet, diag)
        rel = _relevance(examples, on_b, b, height, diag)

    with timer("fit_transform"):
        scores = [replace(s, reasons=list(s.reasons)) for s in examples.scores]
        keep = _judge_pairs(scores, on_b.wa, on_b.wap, floor, config, diag, b.name)
    if diag.excluded_pairs:
        return _again(examples, keep, b, timer, diag)
    with timer("fit_transform"):
        model, bt = _transform(on_b, rel, examples.xa, xb, layout, floor, config, diag)

    with timer("retime"):
        retiming, xbp = _retime(on_b, rel, bt, b.n_frames, layout, config, diag)
        motion = from_matrix(xbp, layout, template=b)
        motion.name = f"{b.name}'"

    with timer("cleanup"):
        motion = _footskate(b, motion, retiming, feet, config, diag)

    diag.length_ratio = retiming.length_ratio
    diag.stage_ms = timer.ms
    return AnalogyResult(motion=motion, layout=layout, model=model, retiming=retiming, diagnostics=diag)


def _again(
    examples: ExampleSet, keep: list[int], b: Motion, timer: StageTimer, diag: Diagnostics | None = None
) -> AnalogyResult:
    """The analogy made again from the kept pairs alone, on a layout that includes B's root
    choice, carrying the scores of every pair given (their alignments, slopes, verdict) and the
    time spent scoring them."""
    config = replace(examples.config, pair_limits=None)
    a = [examples.a[p] for p in keep]
    ap = [examples.a_prime[p] for p in keep]
    sub = prepare(a, ap, config)
    if travelling_root(b.skeleton, [*a, *ap, b]) != sub.layout.root:
        sub.layout = make_layout(b.skeleton, [*a, *ap, b], reference_motions=a, root_mode=config.root_mode)
        sub.xa = [to_matrix(m, sub.layout) for m in a]
        sub.xap = [to_matrix(m, sub.layout) for m in ap]
        sub.feats_a = [features_of(m, sub.layout, config.align) for m in a]
        sub.feats_ap = [features_of(m, sub.layout, config.align) for m in ap]
        sub.points_a = [pose_features(m, sub.layout.root) for m in a]
        sub.speeds_a = [point_speeds(pt, body_height(m), m.fps) for pt, m in zip(sub.points_a, a, strict=True)]
    result = transfer(sub, b)
    d = result.diagnostics
    if diag is None:
        diag = Diagnostics(frames=d.frames, alignment_costs=dict(examples.aligned.costs),
                           slopes=dict(examples.aligned.slopes), widened=list(examples.aligned.widened),
                           fit_residual=0.0, length_ratio=1.0, stage_ms={},
                           pair_scores=[s.to_dict() for s in examples.scores],
                           excluded_pairs=[s.pair for s in examples.scores if s.excluded],
                           verdict=verdict(examples.scores))
        diag.frames = {"a": [m.n_frames for m in examples.a], "a_prime": [m.n_frames for m in examples.a_prime],
                       "b": d.frames["b"]}
    # (alignment and steps are the rerun's own: it decides again, on the kept pairs). The
    # rerun's pair i is pair keep[i] as given.
    def renamed(name: str) -> str:
        for i, p in enumerate(keep):
            if name in (f"A{i}->B", f"A'{i}->A{i}"):
                return name.replace(str(i), str(p))
        return name

    own = {"alignment_costs": {renamed(k): v for k, v in d.alignment_costs.items() if k.endswith("->B")},
           "slopes": {renamed(k): v for k, v in d.slopes.items() if k.endswith("->B")},
           "widened": [renamed(k) for k in d.widened if k.endswith("->B")]}
    for name in ("frames", "pair_scores", "excluded_pairs", "verdict"):
        setattr(d, name, getattr(diag, name))
    d.alignment_costs = {**{k: v for k, v in diag.alignment_costs.items() if not k.endswith("->B")},
                         **own["alignment_costs"]}
    d.slopes = {**{k: v for k, v in diag.slopes.items() if not k.endswith("->B")}, **own["slopes"]}
    d.widened = [k for k in diag.widened if not k.endswith("->B")] + own["widened"]
    weights = [0.0] * examples.n_pairs
    for i, p in enumerate(keep):
        weights[p] = d.pair_weights[i]
    d.pair_weights = weights
    d.left_out = sorted({keep[i] for i in d.left_out} | (set(range(examples.n_pairs)) - set(keep)))
    for name in ("pair_mismatch", "pair_spread"):
        values = [float("nan")] * examples.n_pairs
        for i, p in enumerate(keep):
            values[p] = getattr(d, name)[i]
        setattr(d, name, values)
    timer.add(d.stage_ms)
    d.stage_ms = timer.ms
    return result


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
    ``sa``, ``sap``: their timing curves S_A, S_A' (§3.6); ``at``: the A frame (fractional,
    within A) each B frame sees; ``slopes``: the slope limits the timing fit needs (B side, A'
    side)."""

    wa: list[list[np.ndarray]] = field(default_factory=list)
    wap: list[list[np.ndarray]] = field(default_factory=list)
    sa: list[list[np.ndarray]] = field(default_factory=list)
    sap: list[list[np.ndarray]] = field(default_factory=list)
    at: list[list[np.ndarray]] = field(default_factory=list)
    slopes: list[tuple[int, int]] = field(default_factory=list)


def _examples_on_b(examples: ExampleSet, b: Motion, feet: Feet | None, diag: Diagnostics) -> _OnB:
    """§3.2: align each A to B (or cycle to cycle) and warp both examples onto B's timeline
    through the prepared A'→A alignments."""
    config, layout = examples.config, examples.layout
    fb = features_of(b, layout, config.align)
    n_b = b.n_frames
    out = _OnB()
    strikes = _strikes(examples, b, feet, diag)
    for p, (ma, map_) in enumerate(zip(examples.a, examples.a_prime, strict=True)):
        al_apa = examples.apa[p]
        xa, xap = examples.xa[p], examples.xap[p]
        if strikes is not None:
            ap_of_a = source_times(al_apa.path_x, al_apa.path_y, map_.n_frames, ma.n_frames)[0]
            got, need = _by_cycles(xa, xap, ap_of_a, strikes[p], strikes[-1], n_b, layout.delta, config)
            for lst, per_pair in zip(got, (out.wa, out.wap, out.sa, out.sap, out.at), strict=True):
                per_pair.append(lst)
            out.slopes.append((need, al_apa.slope))
        else:
            al_ab = align(examples.feats_a[p], fb, config.slope, config.band, f"A{p}->B", _Into(diag))
            ap_b = compose((al_apa.path_x, al_apa.path_y), (al_ab.path_x, al_ab.path_y))
            out.wa.append([warp(xa, al_ab.path_x, al_ab.path_y, n_b, layout.delta)])
            out.wap.append([warp(xap, ap_b[0], ap_b[1], n_b, layout.delta)])
            times = source_times(al_ab.path_x, al_ab.path_y, ma.n_frames, n_b)[0]
            out.sa.append([times])
            out.at.append([times])
            out.sap.append([source_times(ap_b[0], ap_b[1], map_.n_frames, n_b)[0]])
            out.slopes.append((al_ab.slope, al_apa.slope))
    return out


class _Into:
    """Lets ``examples.align`` write a target's alignment costs straight into its diagnostics."""

    def __init__(self, diag: Diagnostics):
        self.costs, self.slopes, self.widened = diag.alignment_costs, diag.slopes, diag.widened


def _relevance(examples: ExampleSet, on_b: _OnB, b: Motion, height: float, diag: Diagnostics) -> Relevance:
    """Each example entry's weight and the trust in the examples (``relevance.py``), on B's
    timeline per DOF column; said in the diagnostics per pair."""
    config, layout = examples.config, examples.layout
    entries = [(p, t) for p, per_pair in enumerate(on_b.at) for t in per_pair]
    n_b, d = b.n_frames, layout.n_dofs
    if config.relevance == "equal":
        k = len(entries)
        zeros = np.zeros(k)
        rel = Relevance(weights=np.full((k, n_b, d), 1.0 / k), trust=np.ones((n_b, d)), mismatch=zeros, spread=zeros)
    else:
        points = point_joints(b.skeleton, layout.root)
        members = below(b.skeleton, points)
        pose_b = pose_features(b, layout.root)
        r = np.stack([mismatch(examples.points_a[p], t, pose_b, members, height, b.fps) for p, t in entries])
        speeds_b = point_speeds(pose_b, height, b.fps)
        z = np.stack([spread_mismatch(examples.speeds_a[p], speeds_b, members) for p, _ in entries])
        rel = relevance(r, z, dof_joints(layout), layout.root, config.relevance_width, config.spread_width,
                        config.trust_width)
    share = rel.pair_weights
    per_pair = np.zeros(examples.n_pairs)
    mism = np.zeros(examples.n_pairs)
    counts = np.zeros(examples.n_pairs)
    for i, (p, _) in enumerate(entries):
        per_pair[p] += share[i]
        mism[p] += rel.mismatch[i]
        counts[p] += 1
    diag.pair_weights = [float(w) for w in per_pair]
    diag.pair_mismatch = [float(m) for m in mism / np.maximum(counts, 1)]
    spread = np.zeros(examples.n_pairs)
    np.add.at(spread, [p for p, _ in entries], rel.spread)
    diag.pair_spread = [float(v) for v in spread / np.maximum(counts, 1)]
    diag.left_out = [p for p in range(examples.n_pairs) if per_pair[p] == 0.0]
    root_cols = np.zeros(d, dtype=bool)
    root_cols[layout.root_dofs] = True
    diag.trust = {
        "pose": rel.trust_of(~root_cols),
        "timing": rel.trust_of(root_cols),
        "path": rel.trust_of(layout.path),
    }
    return rel


def _transform(
    on_b: _OnB,
    rel: Relevance,
    xa: list[np.ndarray],
    xb: np.ndarray,
    layout: Layout,
    floor: np.ndarray,
    config: AnalogyConfig,
    diag: Diagnostics,
) -> tuple[LinearModel, np.ndarray]:
    """§3.3–3.5: fit a(t), b(t) on every entry that counts, weighted by its relevance and kept
    by the trust, and transform B (Eq. 7); B's own path as far as the examples are not trusted
    (``root = "auto"``) or wholly (``"keep"``). ``xa``: the A clips' own DOF matrices (for
    ``config.gate``). Returns the model and B̃, (frames of B, dofs)."""
    wa, wap = ([x for per_pair in lst for x in per_pair] for lst in (on_b.wa, on_b.wap))
    used = [i for i in range(len(wa)) if rel.weights[i].any()]
    model = fit(
        [wa[i] for i in used],
        [wap[i] for i in used],
        config.weights,
        floor=floor,
        kind=config.model,
        shrink=config.shrink,
        pair_weights=rel.weights[used],
        trust=rel.trust,
    )
    bt = model.apply(xb)
    if config.gate is not None:  # each joint takes the share of the change its likeness to A earns
        bt = xb + shares(xa, xb, layout, float(config.gate)) * (bt - xb)
    if config.root == "keep":
        bt[:, layout.path] = xb[:, layout.path]
    elif config.root == "auto":
        # Where the examples are not trusted a constant offset of their path is no better than
        # their path: a walk's pace on a wave walks it off. B's own path there.
        c = rel.trust[:, layout.path]
        bt[:, layout.path] = c * bt[:, layout.path] + (1.0 - c) * xb[:, layout.path]
    diag.root = "trust" if config.root == "auto" else config.root
    diag.fit_residual = model.residual
    return model, bt


def _retime(
    on_b: _OnB, rel: Relevance, bt: np.ndarray, n_b: int, layout: Layout, config: AnalogyConfig, diag: Diagnostics
) -> tuple[Retiming, np.ndarray]:
    """§3.6 when ``config.retime``: B̃ resampled onto B''s own timeline; else B's timeline.

    B''s rate follows the analogised timing curve as far as the examples are trusted at each
    B frame (the root's trust, which takes the whole body) and B's own rate where they are not:
    rate(t) = c(t)·S'(t) + (1 − c(t)). Returns the retiming and B' as a DOF matrix, (frames of
    B', dofs)."""
    if not config.retime:
        frames = np.arange(n_b, dtype=float)
        return Retiming(b_prime_of_b=frames, b_of_b_prime=frames), bt
    sa, sap = ([x for per_pair in lst for x in per_pair] for lst in (on_b.sa, on_b.sap))
    used = [i for i in range(len(sa)) if rel.weights[i].any()]
    slope = max(max(s) for s in on_b.slopes)
    share = rel.weights[used][:, :, layout.root_dofs.start]  # (entries, frames), the whole body's
    retiming = retime([sa[i] for i in used], [sap[i] for i in used], config.weights, slope_limit=slope,
                      pair_weights=share / share.sum(axis=0, keepdims=True))
    c = rel.trust[:, layout.root_dofs.start]
    if np.any(c < 1.0) and n_b > 1:
        rate = np.diff(retiming.b_prime_of_b)
        mid = 0.5 * (c[1:] + c[:-1])
        curve = np.concatenate([[0.0], np.cumsum(mid * rate + (1.0 - mid))])
        retiming = Retiming(b_prime_of_b=curve, b_of_b_prime=invert(curve))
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
    once per B frame, their timing curves S_A, S_A' (§3.6) and the A frame of each B frame;
    and the slope limit the timing
    fit needs (the largest local A'/A rate ratio, at least ``config.slope``)."""
    got: tuple[list[np.ndarray], ...] = ([], [], [], [], [])
    need = config.slope
    for c in a_cycles(st_a, config.cycles_per_pair):
        ta, ra = cycle_map(st_b, n_b, st_a, c, xa.shape[0])
        tap, rap = follow(ta, ra, ap_of_a)
        values = (sample(xa, ta, ra, delta), sample(xap, tap, rap, delta), unwrap(ta, ra), unwrap(tap, rap), ta)
        for lst, v in zip(got, values, strict=True):
            lst.append(v)
        ratio = rap / ra
        need = max(need, int(np.ceil(max(ratio.max(), 1.0 / max(ratio.min(), 1e-9)))))
    return got, need


def _strikes(examples: ExampleSet, b: Motion, feet: Feet | None, diag: Diagnostics) -> list[Strikes] | None:
    """Foot strikes of every A (prepared) and of B (last) when the analogy aligns cycle to
    cycle, else None.

    ``config.cycles == "auto"``: when B and every A show at least ``cycles.MIN_STEPS``
    alternating steps (locomotion); otherwise, and for skeletons without recognised feet, the
    DTW of §3.2. The choice and the step counts are in the diagnostics.
    """
    config = examples.config
    diag.alignment = "dtw"
    if config.cycles == "off" or feet is None or examples.strikes is None:
        return None
    found = [*examples.strikes, foot_strikes(b, feet)]
    diag.steps = {"a": [s.n_steps for s in found[:-1]], "b": found[-1].n_steps}
    if not all(is_cyclic(s) for s in found):
        return None
    diag.alignment = "cycles"
    diag.steps["a_cycles"] = [len(a_cycles(s, config.cycles_per_pair)) for s in found[:-1]]
    return found


def _judge_pairs(
    scores: list[PairScore],
    wa: list[list[np.ndarray]],
    wap: list[list[np.ndarray]],
    floor: np.ndarray,
    config: AnalogyConfig,
    diag: Diagnostics,
    b_name: str,
) -> list[int]:
    """Score each pair's own fit (where a limit asks for it), judge every pair (``pairs.py``)
    and return the pairs to fit.

    Raises AnalogyError, one line naming B, when every pair is unfit: a B' made from them
    falls apart (NOTES 21), and an error says why where a broken clip would not.
    """
    if config.pair_limits is not None and config.pair_limits.fit_residual is not None:
        for s in scores:
            s.fit_residual = fit(wa[s.pair], wap[s.pair], SCORE_WEIGHTS, floor=floor).residual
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
    # The path follows the feet as far as it was transferred: a kept path is B's own, which
    # B's legs already agree with (bench/RESULTS.md, "Cleanup that keeps the poses").
    path_share = {"transfer": 1.0, "keep": 0.0}.get(diag.root, diag.trust.get("path", 0.0))
    glide = float(config.cleanup_glide) * path_share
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
