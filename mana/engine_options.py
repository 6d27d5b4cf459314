"""The engine's settings as command-line options, made from ``engine.params.PARAMS``.

``mana analogize``, ``mana plot-dof``, ``mana report-files`` and the ad-hoc form of
``mana enrich`` take the same options with the same meaning; a setting added to the engine is
an option of each at once. Settings that share a flag are given together, comma-separated
(``--weights WA,WB``).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from engine.errors import ConfigError
from engine.params import BY_NAME, PARAMS, Param, make_config, plain

from .errors import UsageError


def _dest(flag: str) -> str:
    return "engine_" + flag.lstrip("-").replace("-", "_")


def _groups() -> dict[str, list[Param]]:
    out: dict[str, list[Param]] = {}
    for p in PARAMS:
        if p.flag:
            out.setdefault(p.flag, []).append(p)
    return out


def _numbers(group: list[Param]) -> Callable[[str], tuple[float, ...]]:
    # Only the form is checked here; the values' range is the engine's (AnalogyConfig).
    metavar = group[0].metavar

    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(v) for v in text.split(","))
        except ValueError:
            values = ()
        if len(values) != len(group):
            count = {2: "two", 3: "three"}.get(len(group), str(len(group)))
            raise argparse.ArgumentTypeError(f"{group[0].flag[2:]} {text!r} are not {metavar} ({count} numbers)")
        return values

    return parse


def _leg(text: str) -> tuple[str, ...]:
    return tuple(n.strip() for n in text.split(","))


def _shown(value: object) -> str:
    return {True: "on", False: "off"}.get(value, str(value)) if isinstance(value, bool) else str(value)


def add_engine_options(p: argparse.ArgumentParser, defaults: dict | None = None, brief: str | None = None) -> None:
    """Add an option for every engine setting.

    Parameters
    ----------
    defaults : dict, optional
        This command's own defaults, by setting name, where they are not the engine's.
    brief : str, optional
        Instead of each setting's help, this one (``"as for `mana analogize`"``), with the
        command's own default where it has one.
    """
    defaults = defaults or {}
    for flag, group in _groups().items():
        first = group[0]
        help_text = first.help
        if brief is not None:
            own = [_shown(plain(q, defaults[q.name])) for q in group if q.name in defaults]
            help_text = brief + (f" (default here: {', '.join(own)})" if own else "")
        kw: dict = {"dest": _dest(flag), "help": help_text}
        if len(group) > 1:
            kw |= {"type": _numbers(group), "metavar": first.metavar}
        elif first.kind == "bool":
            kw["action"] = argparse.BooleanOptionalAction
        elif first.kind == "feet":
            kw |= {"action": "append", "type": _leg, "metavar": first.metavar}
        elif first.kind == "choice":
            kw["choices"] = first.choices
        else:
            kw |= {"type": {"int": int, "float": float, "str": str}[first.kind], "metavar": first.metavar}
        p.add_argument(flag, **kw)
    p.set_defaults(engine_defaults=defaults)


def engine_settings(args: argparse.Namespace) -> dict:
    """The settings given on the command line, with the command's own defaults for the rest
    it has (``add_engine_options``); by setting name."""
    settings = dict(getattr(args, "engine_defaults", {}))
    for flag, group in _groups().items():
        value = getattr(args, _dest(flag))
        if value is None:
            continue
        if len(group) > 1:
            settings.update({q.name: v for q, v in zip(group, value, strict=True)})
        elif group[0].kind == "feet":
            settings[group[0].name] = tuple(value)
        else:
            settings[group[0].name] = value
    return settings


def engine_table(args: argparse.Namespace) -> dict:
    """The settings given, as a recipe's ``[engine]`` table holds them (feet as lists)."""
    return {k: plain(BY_NAME[k], v) for k, v in engine_settings(args).items()}


def given(args: argparse.Namespace) -> bool:
    """Whether any engine option was given."""
    return any(getattr(args, _dest(flag)) is not None for flag in _groups())


def engine_config(settings: dict):
    """An AnalogyConfig from settings by name; a value out of range is a UsageError naming its
    option (the engine checks the ranges, once, for the command line and recipes alike)."""
    try:
        return make_config(settings)
    except ConfigError as e:
        p = BY_NAME.get(e.field)
        flag = p.flag if p is not None and p.flag else "--" + e.field.replace("_", "-")
        raise UsageError(f"{flag}: {e}") from None
