"""The example pairs on a target's timeline (paper §3.2, stage ``align_warp`` of
``analogy.py``): each A aligned to B by slope-limited DTW, or step to step by foot strikes
(``cycles.py``, NOTES 20) where B and every A are locomotion, and A and A' warped onto B's
frames through the prepared A'→A alignments (``examples.prepare``)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .config import AnalogyConfig
from .contacts import Feet
from .cycles import Strikes, a_cycles, cycle_map, follow, foot_strikes, is_cyclic, sample, unwrap
from .diagnostics import Diagnostics
from .examples import ExampleSet, align, features_of
from .motion import Motion
from .warp import compose, source_times, warp


@dataclass
class OnB:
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


def examples_on_b(examples: ExampleSet, b: Motion, feet: Feet | None, diag: Diagnostics) -> OnB:
    """§3.2: align each A to B (or cycle to cycle) and warp both examples onto B's timeline
    through the prepared A'→A alignments."""
    config, layout = examples.config, examples.layout
    fb = features_of(b, layout, config.align)
    n_b = b.n_frames
    out = OnB()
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
