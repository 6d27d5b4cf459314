"""What ``analogize`` does: :class:`AnalogyConfig`, every setting of an analogy with its
default; the ranges and the names recipes and reports use are ``params.py``'s."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from . import params
from .errors import ConfigError
from .model import Weights
from .pairs import PairLimits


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
