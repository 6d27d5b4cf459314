"""What ``analogize`` can be told: every setting of :class:`~engine.config.AnalogyConfig`,
declared once.

Each :class:`Param` says a setting's name (the key recipes and reports use), where it lives in
the config, its type, its choices or range and a one-line help; recipe validation, the
derivation key, the command-line options and the report's parameter table are made from
``PARAMS``, and :class:`AnalogyConfig` checks its values against it. A new config field is one
more entry here (``tests/test_params.py`` fails until it has one). Its default stays with the
field, in ``engine/config.py``.

This module imports nothing heavy: the command line builds its options from it at start-up,
before (and usually without) loading numpy, scipy and numba.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

from .errors import ConfigError, shown

# Ranges of the numeric settings. The weights act on normalised DOFs, where the defaults are ~10
# (bench/RESULTS.md); past 1e6 the banded solve loses every digit of the data term, and
# non-finite values poison every frame. The slope limit is a minimum: pairs whose lengths
# differ more get a wider one on their own (NOTES 19), so below 3 (the paper's value) it means
# nothing and beyond 10 it only buys memory and compile time (each limit is its own kernel).
# A band wider than a clip is no band: 100 000 frames is about an hour at 30 fps.
MAX_WEIGHT = 1e6
SLOPE_RANGE = (3, 10)
MAX_BAND = 100_000
# An A/A' length ratio is at least 1; an alignment cost per step is a sum of squared z-scores
# over ~60 features (good pairs: ~100 to ~300, ``pairs.PairLimits``).
MAX_LIMIT = 1e6


# ``Param.keyed`` of the settings that were part of derivation keys from the start. The cleanup's
# glide and root height and the gate came with ENGINE_VERSION 3, at their defaults: left out of
# the key there, like the settings that joined it later, so the key of a recipe that sets none
# of them reads as before.
ALWAYS = "always"


@dataclass(frozen=True)
class Param:
    """One setting.

    Attributes
    ----------
    name : str
        Its name in recipes (``[engine]``), reports and derivation keys.
    attr : str
        Where it lives in ``AnalogyConfig``: ``"shrink"``, ``"weights.w_a"``.
    type : type or "feet"
        ``bool``, ``int``, ``float``, ``str``, or ``"feet"``: a list of legs, each
        ``(ankle,)`` or ``(ankle, toe)`` joint names.
    help : str
        One line, as ``mana analogize --help`` shows it.
    choices : tuple of str
        The allowed values of a ``str`` setting (empty: any non-empty string).
    lo, hi : float
        The closed range of a number.
    optional : bool
        None is allowed (no band, every cycle, no limit, feet found by name).
    flag, metavar : str
        Its command-line option. Settings sharing a flag are given together, comma-separated
        (``--weights WA,WB``).
    rule : str
        What is allowed, where the type alone does not say it ("'auto' or JOINT.CHANNEL"); for
        a whole number, its unit (" of frames").
    keyed : object
        ``ALWAYS``, or the value every derivation key made before the setting was part of keys
        stood for: at that value it is left out of the key, so a catalog enriched before does
        not recompute (``key_values``).
    """

    name: str
    attr: str
    type: Any
    help: str
    choices: tuple[str, ...] = ()
    lo: float | None = None
    hi: float | None = None
    optional: bool = False
    flag: str = ""
    metavar: str | None = None
    rule: str = ""
    keyed: object = ALWAYS

    @property
    def kind(self) -> str:
        """``"bool"``, ``"int"``, ``"float"``, ``"str"``, ``"choice"`` or ``"feet"``."""
        if self.choices:
            return "choice"
        return self.type if isinstance(self.type, str) else self.type.__name__

    def check(self, value: object) -> None:
        """Raise ConfigError unless ``value`` is allowed (values as AnalogyConfig holds them)."""
        if value is None and self.optional:
            return
        kind = self.kind
        if kind == "float":
            ok = _is_number(value) and math.isfinite(value) and self.lo <= value <= self.hi
            if not ok:
                raise ConfigError(
                    self.name, f"must be a finite number in [{self.lo:g}, {self.hi:g}], got {shown(value)}"
                )
        elif kind == "int":
            if not (_is_whole(value) and self.lo <= value <= self.hi):
                raise ConfigError(
                    self.name, f"must be a whole number{self.rule} in [{self.lo}, {self.hi}], got {shown(value)}"
                )
        elif kind == "choice":
            if not (isinstance(value, str) and value in self.choices):
                raise ConfigError(self.name, f"must be one of {', '.join(self.choices)}, got {shown(value)}")
        elif kind == "bool":
            if not _is_bool(value):
                raise ConfigError(self.name, f"must be true or false, got {shown(value)}")
        elif kind == "str":
            if not isinstance(value, str) or not value:
                raise ConfigError(self.name, f"must be {self.rule}, got {shown(value)}")
        elif not _is_feet(value):
            raise ConfigError(self.name, f"must be {self.rule}, got {shown(value)}")


def _is_bool(value: object) -> bool:
    return isinstance(value, bool) or type(value).__name__ == "bool_"  # numpy's, without numpy


def _is_number(value: object) -> bool:
    # numpy's scalars are numbers.Real too; bools are not numbers here.
    return isinstance(value, numbers.Real) and not _is_bool(value)


def _is_whole(value: object) -> bool:
    return isinstance(value, numbers.Integral) and not _is_bool(value)


# A skeleton has a few legs; a name longer than this is no joint's (the BVH reader's joints have
# short names), and a recipe or flag holding thousands of either is refused where it enters.
MAX_LEGS = 16
MAX_JOINT_NAME = 256


def _is_feet(value: object) -> bool:
    return (
        isinstance(value, tuple)
        and 0 < len(value) <= MAX_LEGS
        and all(
            isinstance(leg, tuple)
            and 1 <= len(leg) <= 2
            and all(isinstance(n, str) and 0 < len(n) <= MAX_JOINT_NAME for n in leg)
            for leg in value
        )
    )


_ROOT_HELP = (
    "transfer the root path from the examples, keep B's path, or transfer it only when B travels"
    " (auto; default: AnalogyConfig's)"
)

PARAMS: tuple[Param, ...] = (
    Param(
        "align",
        "align",
        str,
        "align on z-normalised joint positions (auto, default) or on one channel, e.g. Hips.Xrotation",
        flag="--align",
        metavar="auto|JOINT.CHANNEL",
        rule="'auto' or JOINT.CHANNEL",
    ),
    Param(
        "w_a",
        "weights.w_a",
        float,
        "smoothness weights of a(t) and b(t)",
        lo=0,
        hi=MAX_WEIGHT,
        flag="--weights",
        metavar="WA,WB",
    ),
    Param("w_b", "weights.w_b", float, "smoothness weights of a(t) and b(t)", lo=0, hi=MAX_WEIGHT, flag="--weights"),
    Param(
        "mu", "weights.mu", float, "pull of a(t) toward 1 (NOTES 4)", lo=0, hi=MAX_WEIGHT, flag="--prior", metavar="MU"
    ),
    Param("root", "root", str, _ROOT_HELP, choices=("transfer", "keep", "auto"), flag="--root"),
    Param(
        "root_mode",
        "root_mode",
        str,
        "root DOFs in the character's own frame (default) or the paper's world deltas",
        choices=("local", "world"),
        flag="--root-frame",
    ),
    Param("model", "model", str, "a(t)·x+b(t) or a constant offset", choices=("full", "offset"), flag="--model"),
    Param(
        "cycles",
        "cycles",
        str,
        "auto: align locomotion foot strike to foot strike against every cycle of A (else DTW)",
        choices=("off", "auto"),
        flag="--cycles",
    ),
    Param(
        "shrink",
        "shrink",
        float,
        "pull the full model toward the offset, 0..1 (default: the engine's)",
        lo=0,
        hi=1,
        flag="--shrink",
        metavar="S",
    ),
    Param("retime", "retime", bool, "§3.6: give B' its own timing (--no-retime: B's)", flag="--retime"),
    Param(
        "relevance",
        "relevance",
        str,
        "match: each example pair counts, and the examples are trusted, by how well its A matches B;"
        " equal: every pair the same, fully trusted (the paper)",
        choices=("match", "equal"),
        flag="--relevance",
        keyed="match",
    ),
    Param(
        "relevance_width",
        "relevance_width",
        float,
        "how fast a pair's weight falls with its A's pose mismatch to B, body heights (engine/relevance.py)",
        lo=1e-3,
        hi=10,
        flag="--relevance-width",
        metavar="SIGMA",
        keyed=0.1,
    ),
    Param(
        "spread_width",
        "spread_width",
        float,
        "how fast a pair's weight falls as its A's movement differs from B's (engine/relevance.py)",
        lo=1e-3,
        hi=100,
        flag="--spread-width",
        metavar="ZETA",
        keyed=1.5,
    ),
    Param(
        "trust_width",
        "trust_width",
        float,
        "how fast the trust in the examples falls as their movement differs from B's (engine/relevance.py)",
        lo=1e-3,
        hi=100,
        flag="--trust-width",
        metavar="TAU",
        keyed=0.6,
    ),
    Param(
        "cleanup",
        "cleanup",
        bool,
        "§3.7 footskate cleanup (--no-cleanup skips it; foot sliding is still reported)",
        flag="--cleanup",
        keyed=True,
    ),
    Param(
        "feet",
        "feet",
        "feet",
        "a leg's foot joints, for skeletons whose names are not recognised (repeat per leg)",
        optional=True,
        flag="--feet",
        metavar="ANKLE[,TOE]",
        rule=f"a list of legs (1 to {MAX_LEGS}), each [ankle] or [ankle, toe] joint names",
        keyed=None,
    ),
    Param(
        "cleanup_glide",
        "cleanup_glide",
        float,
        "how far B''s transferred path follows its planted feet before they are pinned, 0..1",
        lo=0,
        hi=1,
        flag="--cleanup-glide",
        metavar="G",
        keyed=1.0,
    ),
    Param(
        "cleanup_root_height",
        "cleanup_root_height",
        bool,
        "let the cleanup lower or raise the root for a foot out of reach (default: no)",
        flag="--cleanup-root-height",
        keyed=False,
    ),
    Param(
        "gate",
        "gate",
        float,
        "σ of each joint's share of the change by its likeness to A's range of motion (default: off)",
        lo=1e-3,
        hi=1000,
        optional=True,
        flag="--gate",
        metavar="SIGMA",
        keyed=None,
    ),
    Param(
        "slope",
        "slope",
        int,
        "DTW slope limit, 3..10 (default: the paper's 3; unequal pairs get a wider one)",
        lo=SLOPE_RANGE[0],
        hi=SLOPE_RANGE[1],
        flag="--slope",
        metavar="N",
    ),
    Param(
        "band",
        "band",
        int,
        "Sakoe-Chiba half-width of the DTW in frames (default: no band)",
        lo=0,
        hi=MAX_BAND,
        optional=True,
        flag="--band",
        metavar="FRAMES",
        rule=" of frames",
    ),
    Param(
        "cycles_per_pair",
        "cycles_per_pair",
        int,
        "with --cycles auto, at most N cycles of each A, those nearest its middle (default: all)",
        lo=1,
        hi=1000,
        optional=True,
        flag="--cycles-per-pair",
        metavar="N",
        keyed=None,
    ),
    Param(
        "max_length_ratio",
        "pair_limits.length_ratio",
        float,
        "leave out example pairs whose A/A' lengths differ by more than this ratio (default: 5)",
        lo=1,
        hi=MAX_LIMIT,
        optional=True,
        flag="--max-length-ratio",
        metavar="R",
        keyed=5.0,
    ),
    Param(
        "max_align_cost",
        "pair_limits.align_cost",
        float,
        "leave out example pairs whose A'->A alignment costs more per step (default: 450)",
        lo=0,
        hi=MAX_LIMIT,
        optional=True,
        flag="--max-align-cost",
        metavar="C",
        keyed=450.0,
    ),
    Param(
        "max_fit_residual",
        "pair_limits.fit_residual",
        float,
        "leave out example pairs whose own fit residual is larger (default: no limit)",
        lo=0,
        hi=MAX_LIMIT,
        optional=True,
        flag="--max-fit-residual",
        metavar="E",
        keyed=None,
    ),
)

BY_NAME: dict[str, Param] = {p.name: p for p in PARAMS}


def get(config: object, p: Param) -> object:
    """The value of ``p`` in ``config`` (None where its group is: ``pair_limits=None``)."""
    value = config
    for part in p.attr.split("."):
        if value is None:
            return None
        value = getattr(value, part)
    return value


def check(config: object) -> None:
    """Check every setting of an AnalogyConfig against ``PARAMS`` (raises ConfigError)."""
    for p in PARAMS:
        p.check(get(config, p))


def plain(p: Param, value: object) -> object:
    """``value`` as JSON and TOML hold it: feet as lists, numbers as Python numbers."""
    if value is None:
        return None
    kind = p.kind
    if kind == "feet":
        return [list(leg) for leg in value]
    if kind == "float":
        return float(value)
    if kind == "int":
        return int(value)
    if kind == "bool":
        return bool(value)
    return value


def values(config: object) -> dict[str, object]:
    """Every setting of ``config`` by name, in ``PARAMS`` order, JSON-ready (defaults included)."""
    return {p.name: plain(p, get(config, p)) for p in PARAMS}


def key_values(config: object) -> dict[str, object]:
    """The settings a derivation key is made of: all of them, except those at the value keys
    made before they joined stood for (``Param.keyed``), so those keys stay valid."""
    return {k: v for k, v in values(config).items() if BY_NAME[k].keyed == ALWAYS or v != BY_NAME[k].keyed}


def from_plain(p: Param, value: object) -> object:
    """A value as it comes from a recipe or the command line, made what AnalogyConfig holds:
    whole numbers for a float setting become floats, feet lists become tuples. The value is
    only converted; ``make_config`` checks it."""
    if p.kind == "float" and _is_number(value):
        return float(value)
    if p.kind == "feet" and isinstance(value, list | tuple):
        return tuple(tuple(leg) if isinstance(leg, list | tuple) else leg for leg in value)
    return value


def make_config(settings: dict[str, object]):
    """An AnalogyConfig from settings by name (any subset; the rest keep their defaults).

    Raises
    ------
    ConfigError
        An unknown name, or a value out of its range (named as in ``PARAMS``).
    """
    from dataclasses import replace

    from .config import AnalogyConfig

    for name in settings:
        if name not in BY_NAME:
            raise ConfigError(name, f"is not a setting (known: {', '.join(BY_NAME)})")
    default = AnalogyConfig()
    top: dict[str, object] = {}
    groups: dict[str, dict[str, object]] = {}
    for name, value in settings.items():
        p = BY_NAME[name]
        head, _, tail = p.attr.partition(".")
        if tail:
            groups.setdefault(head, {})[tail] = from_plain(p, value)
        else:
            top[head] = from_plain(p, value)
    for head, fields in groups.items():
        top[head] = replace(getattr(default, head), **fields)
    return AnalogyConfig(**top)
