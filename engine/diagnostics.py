"""What an analogy reports: :class:`Diagnostics` (for reports and provenance) and
:class:`AnalogyResult`, B' with how it was made; and ``renumbered``, the diagnostics of an
analogy made again from some of its example pairs told in the numbering of the pairs given."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

from .model import LinearModel
from .motion import Motion
from .represent import Layout
from .timing import Retiming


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


def renumbered(rerun: Diagnostics, given: Diagnostics, keep: list[int], n_pairs: int) -> Diagnostics:
    """The diagnostics of an analogy made again from the kept pairs alone, told for the pairs
    as given: the rerun's pair i is pair ``keep[i]``.

    Parameters
    ----------
    rerun : Diagnostics
        The analogy made from the kept pairs; its own alignments to B, its choice of alignment
        and steps (it decides again, on the kept pairs), fit, retiming and footskate stay.
    given : Diagnostics
        What was known of every pair given: the clips' frames, the A'->A alignments, the pairs'
        scores, exclusions and verdict; these are taken from it.
    keep : list of int
        The pairs kept, in the numbering of those given, in the rerun's order.
    n_pairs : int
        How many pairs were given. A pair left out has weight 0 and NaN mismatch and spread,
        and is among ``left_out``.

    Returns
    -------
    Diagnostics
        A new one; ``rerun`` and ``given`` are left as they were.
    """

    def renamed(name: str) -> str:
        for i, p in enumerate(keep):
            if name in (f"A{i}->B", f"A'{i}->A{i}"):
                return name.replace(str(i), str(p))
        return name

    def on_b(d: dict) -> dict:
        return {renamed(k): v for k, v in d.items() if k.endswith("->B")}

    def per_pair(values: list, missing: float) -> list:
        out = [missing] * n_pairs
        for i, p in enumerate(keep):
            out[p] = values[i]
        return out

    return replace(
        rerun,
        frames=given.frames,
        pair_scores=given.pair_scores,
        excluded_pairs=given.excluded_pairs,
        verdict=given.verdict,
        alignment_costs={**{k: v for k, v in given.alignment_costs.items() if not k.endswith("->B")},
                         **on_b(rerun.alignment_costs)},
        slopes={**{k: v for k, v in given.slopes.items() if not k.endswith("->B")}, **on_b(rerun.slopes)},
        widened=[k for k in given.widened if not k.endswith("->B")]
        + [renamed(k) for k in rerun.widened if k.endswith("->B")],
        pair_weights=per_pair(rerun.pair_weights, 0.0),
        left_out=sorted({keep[i] for i in rerun.left_out} | (set(range(n_pairs)) - set(keep))),
        pair_mismatch=per_pair(rerun.pair_mismatch, float("nan")),
        pair_spread=per_pair(rerun.pair_spread, float("nan")),
    )
