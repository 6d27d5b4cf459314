"""A : A' :: B → B', end to end (paper §3.1–3.6), in five stages (``Diagnostics.stage_ms``
times each under these names). What it is told is an ``AnalogyConfig`` (``config.py``), what it
reports an ``AnalogyResult`` with its ``Diagnostics`` (``diagnostics.py``).

1. ``represent``: every clip as a DOF matrix (§3.1, ``represent.py``).
2. ``align_warp``: align A' to A and A to B by slope-limited DTW and compose them (§3.2,
   NOTES 13), or step to step by foot strikes (``cycles.py``), so both examples are sampled
   once per B frame; warp them onto B's timeline (``on_b.py``, ``warp.py``).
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

from dataclasses import replace

import numpy as np

from .config import AnalogyConfig
from .contacts import Feet, FootError, detect_contacts, estimate_ground, find_feet, retime_contacts
from .diagnostics import AnalogyResult, Diagnostics, renumbered
from .errors import AnalogyError
from .examples import ExampleSet, check_frames, check_match, prepare, trimmed
from .features import pose_features
from .footskate import CleanupParams, OwnSliding, cleanup_own, own_foot_sliding
from .gate import shares
from .kinematics import body_height
from .metrics import foot_sliding, penetration
from .model import LinearModel, fit
from .motion import Motion, travelling_root
from .on_b import OnB, examples_on_b
from .pairs import SCORE_WEIGHTS, PairScore, judge, verdict
from .relevance import Relevance, below, dof_joints, mismatch, point_joints, point_speeds, relevance, spread_mismatch
from .represent import Layout, from_matrix, to_matrix
from .stages import StageTimer
from .timing import Retiming, invert, retime
from .warp import resample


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
        diag = _begun(examples, b.n_frames)
        height = body_height(b)
        floor = np.where(layout.angular, 1e-2, 1e-3 * height)
        on_b = examples_on_b(examples, b, feet, diag)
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
    """The analogy made again from the kept pairs alone (``ExampleSet.subset``), its diagnostics
    told for every pair given (``diagnostics.renumbered``: their scores, alignments, slopes and
    verdict) with the time spent scoring them. ``diag``: what the first try found, if it got as
    far as judging the pairs on B."""
    result = transfer(examples.subset(keep, b), b)
    rerun = result.diagnostics
    if diag is None:
        diag = _begun(examples, rerun.frames["b"])
        diag.pair_scores = [s.to_dict() for s in examples.scores]
        diag.excluded_pairs = [s.pair for s in examples.scores if s.excluded]
        diag.verdict = verdict(examples.scores)
    d = renumbered(rerun, diag, keep, examples.n_pairs)
    timer.add(d.stage_ms)
    d.stage_ms = timer.ms
    result.diagnostics = d
    return result


def _begun(examples: ExampleSet, n_b: int) -> Diagnostics:
    """A target's diagnostics before its own alignments: the clips' lengths (``n_b``: B's
    frames) and the examples' A'->A alignments."""
    return Diagnostics(
        frames={"a": [m.n_frames for m in examples.a], "a_prime": [m.n_frames for m in examples.a_prime], "b": n_b},
        alignment_costs=dict(examples.aligned.costs),
        slopes=dict(examples.aligned.slopes),
        widened=list(examples.aligned.widened),
        fit_residual=0.0,
        length_ratio=1.0,
        stage_ms={},
    )


def _find_feet(b: Motion, config: AnalogyConfig) -> Feet | None:
    """B's foot joints (``config.feet`` or found by name), or None when none are found by name."""
    try:
        return find_feet(b.skeleton, config.feet)
    except FootError as e:
        if config.feet is not None:
            raise AnalogyError(f"{b.name}: {e}") from None
        return None  # a skeleton without recognisable feet: no cleanup, said in the diagnostics


def _relevance(examples: ExampleSet, on_b: OnB, b: Motion, height: float, diag: Diagnostics) -> Relevance:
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
    on_b: OnB,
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
    on_b: OnB, rel: Relevance, bt: np.ndarray, n_b: int, layout: Layout, config: AnalogyConfig, diag: Diagnostics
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
