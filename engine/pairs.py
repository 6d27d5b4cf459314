"""Scoring example pairs (A, A') before they are fitted, and leaving out unfit ones.

Several (A, A') pairs may be given (several takes of one example, a recipe's ``pair_by``).
Their data terms add up in one fit (``model.py``), so one bad pair spoils every B': NOTES 21
saw a 31-frame fragment of a walk paired with a full 242-frame styled take (the A'→A
alignment needed slope 9) ruin every B' made with it. Each pair is therefore scored on three
numbers, and left out of the fit when its length ratio or its alignment cost is far beyond
what good pairs show (the fit residual is reported only: good pairs span its whole range):

``length_ratio``
    The longer of A and A' over the shorter, in frames (>= 1). One definition everywhere: the
    pair's own clips, not A against B (a walk against a short wave is a legitimate analogy).
``align_cost``
    The A'→A alignment's DTW cost per path step (§3.2 as in ``align.py``; z-normalised pose
    features for ``align="auto"``): how well A' matches A phase to phase.
``fit_residual``
    RMS misfit of this pair fitted alone on B's timeline (``model.fit``, normalised units),
    always with the full model and ``SCORE_WEIGHTS``, so that the score means the same
    whatever model and weights the analogy itself uses.

The limits (``PairLimits``) come from measuring every same-content (normal, styled) pair of
the 168 Bandai files in ``../shared`` and the ``data_samples/`` pairs (``bench/pair_scores.py``;
the numbers are in ``bench/RESULTS.md``, "Example pair scores"). A pair is judged on its own
numbers, never against the other pairs: two pairs give no majority.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from .model import Weights

# The weights the fit residual is scored with (the defaults when the limits were measured):
# a fixed definition, not the analogy's own weights, which may be anything.
SCORE_WEIGHTS = Weights(w_a=8.0, w_b=8.0, mu=0.1)


@dataclass(frozen=True)
class PairLimits:
    """Beyond these a pair is left out of the fit (and said so).

    Attributes
    ----------
    length_ratio : float
        The largest of 144 good pairs was 3.49 (run normal 68 frames, run elderly 237;
        bench/RESULTS.md "Example pair scores"); 5 leaves a margin and still catches the
        fragment of NOTES 21 (7.8; 6.4 for a 31-frame cut of a sample walk).
    align_cost : float
        A'→A DTW cost per path step, z-normalised features (dimensionless: about the sum of
        squared z-score differences over the ~60 features). Good pairs: median 133, largest
        301 (the same run pair); 1.5× that.
    fit_residual : float or None
        RMS misfit of the pair fitted alone (normalised units, ``SCORE_WEIGHTS``). None (the
        default): reported, never a reason to exclude. It does not tell a fragment from a good
        pair: neutral→style walk pairs against B of every other content gave median 0.33,
        largest 0.83, a 31-frame walk fragment 0.94–1.14, but good style→style walk pairs
        (walk_S1 : walk_S2 applied to C_S1) reach 1.29, and 3.6 aligned by cycles: a limit of
        1.0 refused 10 of the 210 tuning cases of bench/quality.py (direction and locomotion
        groups) with the DTW, 34 with cycles (bench/RESULTS.md, "Example pair scores").
    """

    length_ratio: float = 5.0
    align_cost: float = 450.0
    fit_residual: float | None = None


# Above these (but within the limits) a pair is kept and the verdict says it is unusual: about
# the largest that good pairs showed (bench/RESULTS.md, "Example pair scores"). No level for
# the fit residual: good pairs span all of its range (see PairLimits).
WARN = {"length_ratio": 3.5, "align_cost": 300.0}


@dataclass
class PairScore:
    """One example pair's scores and whether it was fitted.

    Attributes
    ----------
    pair : int
        Index of the pair as given.
    frames_a, frames_a_prime : int
        Lengths of A and A' (after any range), frames.
    length_ratio : float
        Longer over shorter of A and A', >= 1.
    align_cost : float
        A'→A DTW cost per path step (feature units², z-normalised for ``align="auto"``).
    fit_residual : float or None
        RMS misfit of the pair fitted alone on B's timeline, normalised units; None when no
        limit is set on it (``PairLimits.fit_residual``): a fit per pair and target costs as
        much as the target's own fit, for a number nothing then reads.
    excluded : bool
        Left out of the fit.
    reasons : list of str
        What is wrong (beyond a limit: excluded) or unusual (beyond a warning level: kept).
    """

    pair: int
    frames_a: int
    frames_a_prime: int
    length_ratio: float
    align_cost: float
    fit_residual: float | None = None
    excluded: bool = False
    reasons: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


def length_ratio(n_a: int, n_a_prime: int) -> float:
    """Longer over shorter of two clip lengths (frames, >= 1): the pair's length ratio."""
    short, long_ = sorted((int(n_a), int(n_a_prime)))
    return long_ / max(short, 1)


def judge(scores: list[PairScore], limits: PairLimits) -> list[PairScore]:
    """Mark each pair excluded where a score exceeds its limit; note the unusual ones.

    Parameters
    ----------
    scores : list of PairScore
        Modified in place (``excluded``, ``reasons``) and returned.
    limits : PairLimits
    """
    for s in scores:
        s.reasons = []
        checks = (
            ("length_ratio", s.length_ratio, f"A/A' lengths {s.frames_a}/{s.frames_a_prime} frames"),
            ("align_cost", s.align_cost, "A'->A alignment cost per frame"),
            ("fit_residual", s.fit_residual, "fit residual"),
        )
        for key, value, what in checks:
            limit = getattr(limits, key)
            if limit is not None and value is not None and value > limit:
                s.excluded = True
                s.reasons.append(f"{what} {value:.3g} > {limit:g}")
            elif key in WARN and value is not None and value > WARN[key]:
                s.reasons.append(f"{what} {value:.3g} is high (usual <= {WARN[key]:g})")
    return scores


def verdict(scores: list[PairScore]) -> str:
    """One line about the example pairs: "" when every pair looks fit, else each pair with
    something to say, e.g. ``pair 1 excluded: A/A' lengths 31/242 frames 7.81 > 5``."""
    parts = []
    for s in scores:
        if s.reasons:
            state = "excluded" if s.excluded else "kept"
            parts.append(f"pair {s.pair} {state}: {'; '.join(s.reasons)}")
    return " | ".join(parts)
