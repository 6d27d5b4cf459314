"""One source of engine settings (``engine.params``): every AnalogyConfig field is a setting,
part of the derivation key, settable in a recipe and on the command line."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import subprocess
import sys
import typing
from pathlib import Path

import pytest

from catalog.recipes import RecipeError, Resolved, parse_recipe
from engine import ENGINE_VERSION
from engine.analogy import AnalogyConfig
from engine.params import BY_NAME, PARAMS, Param, get, values
from mana.cli import _parser
from mana.engine_options import engine_config, engine_settings

ROOT = Path(__file__).resolve().parents[1]
BANDAI = ROOT / "data_samples" / "bandai"
BASE = {"name": "k", "examples": {"pairs": [["a", "b"]]}, "targets": {"tags": ["x:y"]}}


def _other(p: Param, value: object) -> object:
    """A valid value of ``p`` other than ``value``."""
    if p.kind == "choice":
        return next(c for c in p.choices if c != value)
    if p.kind == "bool":
        return not value
    if p.kind == "feet":
        return (("Foot_L", "Toes_L"), ("Foot_R",))
    if p.kind == "str":
        return "Hips.Xrotation" if value != "Hips.Xrotation" else "auto"
    if p.kind == "int":
        return p.lo + 1 if value != p.lo + 1 else p.lo
    return (p.lo + 0.25 if value != p.lo + 0.25 else p.lo + 0.5) if p.hi - p.lo < 10 else 7.25


def _key(config: AnalogyConfig) -> str:
    """The derivation key of one target under ``config``, through a recipe that says it."""
    engine = {k: v for k, v in values(config).items() if v is not None}  # TOML has no null
    recipe = parse_recipe({**BASE, "engine": engine})
    assert recipe.config() == config  # the recipe says all of it
    resolved = Resolved(recipe=recipe, pairs=(({"digest": "d1"}, {"digest": "d2"}),), targets=())
    return resolved.derivation_key({"digest": "t"})


def _fields(cls: type, prefix: str = "") -> set[str]:
    out = set()
    for f in dataclasses.fields(cls):
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if dataclasses.is_dataclass(default):
            out |= _fields(type(default), f"{prefix}{f.name}.")
        else:
            out.add(prefix + f.name)
    return out


def test_every_config_field_is_one_setting():
    assert sorted(p.attr for p in PARAMS) == sorted(_fields(AnalogyConfig))
    assert len(BY_NAME) == len(PARAMS)
    for p in PARAMS:
        p.check(get(AnalogyConfig(), p))  # the defaults are in range
        assert p.help and p.flag.startswith("--") and "\n" not in p.help


def test_the_config_annotations_say_the_same_choices():
    """A field's ``Literal[...]`` (what a type checker sees) and its Param's choices (what is
    checked) are one list."""
    hints = typing.get_type_hints(AnalogyConfig)
    for p in PARAMS:
        if p.choices:
            assert typing.get_origin(hints[p.attr]) is typing.Literal, p.name
            assert typing.get_args(hints[p.attr]) == p.choices, p.name


@pytest.mark.parametrize("field", [f.name for f in dataclasses.fields(AnalogyConfig)])
def test_every_config_field_changes_the_derivation_key(field):
    """Fails for a field left out of the key (or of the recipe's settings): its change would
    reuse B' made with the old value."""
    default = AnalogyConfig()
    settings = [p for p in PARAMS if p.attr.split(".")[0] == field]
    assert settings, f"AnalogyConfig.{field} is no setting of engine.params"
    for p in settings:
        head, _, tail = p.attr.partition(".")
        value = _other(p, get(default, p))
        if tail:
            changed = dataclasses.replace(
                default, **{head: dataclasses.replace(getattr(default, head), **{tail: value})}
            )
        else:
            changed = dataclasses.replace(default, **{head: value})
        assert _key(changed) != _key(default), p.name


def test_keys_made_before_the_new_settings_stay():
    """A catalog enriched before cleanup, feet, cycles_per_pair and the pair limits joined the
    key does not recompute: at their old values the key is the one made then."""
    recipe = parse_recipe({**BASE, "engine": {"root": "keep", "w_a": 3, "cleanup": True, "max_align_cost": 450}})
    old_params = {
        "align": "auto",
        "w_a": 3.0,
        "w_b": 8.0,
        "mu": 0.1,
        "root": "keep",
        "root_mode": "local",
        "model": "full",
        "shrink": 0.0,
        "retime": True,
        "slope": 3,
        "band": None,
        "cycles": "off",
    }
    payload = {
        "recipe": "k",
        "params": old_params,
        "engine_version": ENGINE_VERSION,
        "examples": [["d1", "d2"]],
        "target": "t",
    }
    old = hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()
    resolved = Resolved(recipe=recipe, pairs=(({"digest": "d1"}, {"digest": "d2"}),), targets=())
    assert resolved.derivation_key({"digest": "t"}) == old
    no_cleanup = parse_recipe({**BASE, "engine": {"root": "keep", "w_a": 3, "cleanup": False}})
    assert Resolved(no_cleanup, resolved.pairs, ()).derivation_key({"digest": "t"}) != old


def test_cleanup_and_feet_in_a_recipe():
    engine = {"cleanup": False, "feet": [["LeftAnkle", "LeftToe"], ["RightAnkle"]], "cycles_per_pair": 2}
    recipe = parse_recipe({**BASE, "engine": engine}, "feet.toml")
    c = recipe.config()
    assert c.cleanup is False and c.feet == (("LeftAnkle", "LeftToe"), ("RightAnkle",)) and c.cycles_per_pair == 2
    assert recipe.params()["feet"] == [["LeftAnkle", "LeftToe"], ["RightAnkle"]]
    bad = {
        "feet": "LeftAnkle",
        "cleanup": "no",
        "max_length_ratio": 0.5,
    }
    expected = {
        "feet": "engine.feet: must be a list of legs",
        "cleanup": "engine.cleanup: must be bool",
        "max_length_ratio": "engine.max_length_ratio: must be a finite number in [1, 1e+06]",
    }
    for k, v in bad.items():
        with pytest.raises(RecipeError, match="^" + re.escape(f"recipe feet.toml: {expected[k]}")):
            parse_recipe({**BASE, "engine": {k: v}}, "feet.toml")
    with pytest.raises(RecipeError, match=r"engine.feet: must be a list of legs.*\[\['A', 'B', 'C'\]\]"):
        parse_recipe({**BASE, "engine": {"feet": [["A", "B", "C"]]}}, "feet.toml")


def test_huge_settings_are_refused_in_one_short_line():
    """A recipe may hold anything TOML can: thousands of legs, a name of megabytes, not a table."""
    for feet in ([["LeftAnkle"]] * 100_000, [["L" * 100_000]]):
        with pytest.raises(RecipeError, match=r"^recipe big.toml: engine.feet: must be a list of legs") as err:
            parse_recipe({**BASE, "engine": {"feet": feet}}, "big.toml")
        assert len(str(err.value)) < 300 and "\n" not in str(err.value)
    for data in (5, [BASE], None):
        with pytest.raises(RecipeError, match="must be a table of settings"):
            parse_recipe(data, "odd.toml")


def _flags(p: Param, value: object) -> list[str]:
    """Command-line options that set ``p`` to ``value`` (the others of its flag at defaults)."""
    if p.kind == "bool":
        return [p.flag if value else "--no-" + p.flag[2:]]
    if p.kind == "feet":
        return [x for leg in value for x in (p.flag, ",".join(leg))]
    group = [q for q in PARAMS if q.flag == p.flag]
    if len(group) > 1:
        default = AnalogyConfig()
        return [p.flag, ",".join(str(value if q is p else get(default, q)) for q in group)]
    return [p.flag, str(value)]


@pytest.mark.parametrize("p", PARAMS, ids=lambda p: p.name)
def test_every_setting_is_an_option_of_each_command(p):
    default = AnalogyConfig()
    value = _other(p, get(default, p))
    commands = {
        "analogize": ["analogize", "a.bvh", "ap.bvh", "b.bvh", "-o", "out.bvh"],
        "plot-dof": ["plot-dof", "A", "AP", "B", "--dof", "Hips.Xrotation", "-o", "x.png"],
        "report-files": ["report-files", "a.bvh", "ap.bvh", "b.bvh", "-o", "r"],
        "enrich": ["enrich", "--catalog", "cat", "--name", "n", "--a", "x", "--a-prime", "y"],
    }
    for name, argv in commands.items():
        args = _parser().parse_args([*argv, *_flags(p, value)])
        assert get(engine_config(engine_settings(args)), p) == value, name


def test_figures_keep_their_own_defaults():
    args = _parser().parse_args(["plot-dof", "A", "AP", "B", "--dof", "Hips.Xrotation", "-o", "x.png"])
    c = engine_config(engine_settings(args))
    assert (c.root, c.retime) == ("transfer", True)
    args = _parser().parse_args(["plot-dof", "A", "AP", "B", "--dof", "D", "-o", "x.png", "--no-retime"])
    assert engine_config(engine_settings(args)).retime is False
    args = _parser().parse_args(["analogize", "a", "b", "c", "-o", "o"])
    assert engine_config(engine_settings(args)) == AnalogyConfig()


def _mana(*argv: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mana.cli", *argv], capture_output=True, text=True, cwd=cwd, timeout=600
    )


def test_analogize_takes_the_settings_and_names_bad_feet(tmp_path):
    a, ap, b = (str(BANDAI / f"dataset-2_{n}_001.bvh") for n in ("walk_normal", "walk_elderly", "run_normal"))
    out = tmp_path / "out.bvh"
    r = _mana(
        "analogize", a, ap, b, "-o", str(out), "--format", "json", "--no-cleanup", "--slope", "4",
        "--feet", "Foot_L,Toes_L", "--feet", "Foot_R,Toes_R", "--max-length-ratio", "6", cwd=tmp_path,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    config = json.loads(r.stdout)["config"]
    assert config["cleanup"] is False and config["slope"] == 4 and config["max_length_ratio"] == 6.0
    assert config["feet"] == [["Foot_L", "Toes_L"], ["Foot_R", "Toes_R"]] and config["root_frame"] == "local"
    r = _mana("analogize", a, ap, b, "-o", str(out), "--feet", "Heel_L,Toes_L", cwd=tmp_path)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == [
        "mana analogize: error: dataset-2_run_normal_001.bvh: foot joints: no joint named 'Heel_L'"
    ]
    r = _mana("analogize", a, ap, b, "-o", str(out), "--slope", "11", cwd=tmp_path)
    assert r.returncode == 1 and r.stderr.strip() == (
        "mana analogize: error: --slope: slope must be a whole number in [3, 10], got 11"
    )


def test_enrich_takes_the_settings_in_its_ad_hoc_form_only(tmp_path):
    adhoc = ["enrich", "--catalog", str(tmp_path / "none"), "--name", "n", "--a", "x", "--a-prime", "y"]
    r = _mana(*adhoc, "--target-tag", "k:v", "--slope", "11", cwd=tmp_path)
    assert r.returncode == 1 and r.stderr.strip() == (
        "mana enrich: error: --slope: slope must be a whole number in [3, 10], got 11"
    )
    r = _mana(*adhoc, "--target-tag", "k:v", "--feet", "A,B,C", cwd=tmp_path)
    assert r.returncode == 1 and r.stderr.strip().startswith("mana enrich: error: --feet: feet must be a list of legs")
    recipe = tmp_path / "r.toml"
    recipe.write_text('name = "r"\n')
    r = _mana("enrich", "--catalog", str(tmp_path), "--recipe", str(recipe), "--no-cleanup", cwd=tmp_path)
    assert r.returncode == 1 and "with --recipe, set them in its [engine] table" in r.stderr
