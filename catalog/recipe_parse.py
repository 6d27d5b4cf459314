"""A recipe read and checked: one enrichment job as a TOML file (or the same as a dict),
validated before any work is done; the :class:`~catalog.recipes.Recipe` it makes is resolved
against a catalog by ``recipes.resolve``.

```toml
name = "elderly"                       # required; the recipe tag on every B'
description = "an elderly version of every run"

[examples]                             # one or several (A, A') pairs
a = ["content:walk", "style:normal"]   # a tag query …
a_prime = ["content:walk", "style:elderly"]
pair_by = "take"                       # … paired by this tag's value (default "take"),
# or by several: pair_by = ["content", "take"] (an A and an A' pair when they agree on every
# key: with a = ["style:normal"], a_prime = ["style:elderly"], every kind of motion held in both)
exclude = ["take:002"]                 # example clips with any of these tags are left out
# or explicit pairs by clip id:
# pairs = [["c0123…", "c4567…"], ["c89ab…", "ccdef…"]]

[targets]
tags = ["content:run", "style:normal"] # every tag required
any_tags = []                          # at least one of these, if given
exclude = ["take:002"]                 # none of these
kind = "captured"                      # default: captured clips only

[output]
set_tags = ["style:elderly"]           # replace B's tag with the same key

[engine]                               # AnalogyConfig settings (all optional; engine/params.py)
align = "auto"
w_a = 8.0
w_b = 8.0
mu = 0.1
root = "auto"                          # or "transfer", "keep"
root_mode = "local"                    # or "world"
model = "full"                         # or "offset"
shrink = 0.5                           # pull toward the offset, 0..1
retime = true
slope = 3                              # DTW slope limit, 3..10
band = 40                              # DTW band half-width in frames, 0..100000 (default: none)
cycles = "off"                         # or "auto": align locomotion step to step (engine/cycles.py)
cycles_per_pair = 4                    # with cycles: at most this many A cycles (default: all)
cleanup = true                         # §3.7 footskate cleanup (false: B' as the analogy makes it)
feet = [["LeftAnkle", "LeftToe"], ["RightAnkle", "RightToe"]]  # default: found by name
max_length_ratio = 5.0                 # example pairs beyond these are left out (engine/pairs.py)
max_align_cost = 450.0
max_fit_residual = 1.0                 # default: no limit
cleanup_glide = 1.0                    # the transferred path follows the planted feet, 0..1
cleanup_root_height = false            # let the cleanup lower the root to reach a foot
gate = 4.0                             # per-joint share of the change (engine/gate.py; default: off)
```

Weights are finite numbers in [0, 1e6]; the engine's ranges are checked when the recipe is
read (``AnalogyConfig``), so a bad value fails the recipe at once, not each target. Foot joint
names are checked against each target's skeleton (``engine.contacts.find_feet``): a target
without them fails, named.

A recipe file is a regular file (a FIFO, a device or a directory is refused before it is read)
of at most ``MAX_RECIPE_BYTES``, UTF-8 text, with tables and arrays nested at most
``MAX_RECIPE_DEPTH`` deep; names and tags hold no control characters. Anything else is a
:class:`RecipeError`, one line naming the file.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from engine import params as engine_params
from engine.errors import ConfigError, control_char, printable, shown
from engine.files import FileRefused, read_regular

from .recipes import Recipe, RecipeError, recipe_error

_TOP = {"name", "description", "examples", "targets", "output", "engine"}
_EXAMPLES = {"a", "a_prime", "pair_by", "pairs", "exclude"}
_TARGETS = {"tags", "any_tags", "exclude", "kind"}
_OUTPUT = {"set_tags"}
# The [engine] table: AnalogyConfig's settings by name, each of the TOML type its Param says
# (a whole number is a float too), ranges checked by AnalogyConfig itself.
_ENGINE = {p.name: p for p in engine_params.PARAMS}

# A recipe is a few hundred bytes nested three deep ([engine] feet = [[..], [..]]); past these a
# file is not a recipe, and reading or walking it must not run out of memory or of stack.
MAX_RECIPE_BYTES = 2**20
MAX_RECIPE_DEPTH = 16


# Recipe names become file names (CAT/reports/<name>-<run>.html) and tags (recipe:<name>), so
# they are identifiers: nothing that could name a folder, climb out of one or split a tag.
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
NAME_RULE = "1 to 64 letters, digits, '.', '_' or '-', starting with a letter or digit, no '..'"


def is_name(name: object) -> bool:
    """Whether ``name`` is a valid recipe name (see ``NAME_RULE``)."""
    return isinstance(name, str) and _NAME.fullmatch(name) is not None and ".." not in name


def _tags(source: str, where: str, value) -> tuple[str, ...]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(t, str) for t in value):
        raise recipe_error(source, where, "must be a list of KEY:VALUE strings")
    for t in value:
        key, sep, val = t.partition(":")
        if not (sep and key and val):
            raise recipe_error(source, where, f"tag {shown(t)} is not KEY:VALUE")
        if control_char(t) is not None:  # tags are stored in the catalog and printed in tables
            raise recipe_error(source, where, f"tag {shown(t)} has a control character")
    return tuple(value)


def _pair_by(source: str, value) -> tuple[str, ...]:
    """``pair_by``: one tag key or a non-empty list of distinct ones."""
    keys = [value] if isinstance(value, str) else value
    rule = "must be a tag key such as 'take', or a list of them such as ['content', 'take']"
    if not isinstance(keys, list) or not keys or not all(isinstance(k, str) and k for k in keys):
        raise recipe_error(source, "examples.pair_by", rule)
    for k in keys:
        if ":" in k or control_char(k) is not None or k != k.strip():
            what = f"{shown(k)} is not a tag key (no ':', space or control character)"
            raise recipe_error(source, "examples.pair_by", what)
    if len(set(keys)) != len(keys):
        twice = next(k for k in keys if keys.count(k) > 1)
        raise recipe_error(source, "examples.pair_by", f"{shown(twice)} is given twice")
    return tuple(keys)


def _unknown(source: str, where: str, table: dict, allowed: set) -> None:
    extra = sorted(set(table) - allowed)
    if extra:
        raise recipe_error(source, f"{where}{extra[0]}", f"unknown key (allowed: {', '.join(sorted(allowed))})")


def parse_recipe(data: dict, source: str = "<recipe>") -> Recipe:
    """Validate a recipe's contents (the parsed TOML) and build a Recipe."""
    if not isinstance(data, dict):
        raise RecipeError(f"recipe {printable(source)}: must be a table of settings, not {type(data).__name__}")
    _check_depth(source, data)
    _unknown(source, "", data, _TOP)
    name = data.get("name")
    if name is None:
        raise recipe_error(source, "name", f"required: {NAME_RULE}")
    if not is_name(name):
        raise recipe_error(source, "name", f"{shown(name)} is not a recipe name: {NAME_RULE}")
    ex = data.get("examples")
    if not isinstance(ex, dict):
        raise recipe_error(source, "examples", "required table ([examples] with a/a_prime or pairs)")
    _unknown(source, "examples.", ex, _EXAMPLES)
    pairs: tuple[tuple[str, str], ...] = ()
    if "pairs" in ex:
        raw = ex["pairs"]
        if (
            not isinstance(raw, list)
            or not raw
            or not all(isinstance(p, list) and len(p) == 2 and all(isinstance(x, str) for x in p) for p in raw)
        ):
            raise recipe_error(source, "examples.pairs", "must be a non-empty list of [A, A'] clip id pairs")
        pairs = tuple((p[0], p[1]) for p in raw)
        if "a" in ex or "a_prime" in ex:
            raise recipe_error(source, "examples", "give either pairs or a/a_prime, not both")
    else:
        for k in ("a", "a_prime"):
            if k not in ex:
                raise recipe_error(source, f"examples.{k}", "required (a tag query), or give examples.pairs")
    a = _tags(source, "examples.a", ex["a"]) if "a" in ex else ()
    ap = _tags(source, "examples.a_prime", ex["a_prime"]) if "a_prime" in ex else ()
    if "pairs" not in ex and (not a or not ap):
        raise recipe_error(source, "examples", "empty query")
    pair_by = _pair_by(source, ex.get("pair_by", "take"))
    ex_exclude = _tags(source, "examples.exclude", ex.get("exclude", []))
    if ex_exclude and "pairs" in ex:
        what = "filters the a/a_prime queries; explicit pairs are given as they are"
        raise recipe_error(source, "examples.exclude", what)

    tg = data.get("targets")
    if not isinstance(tg, dict):
        raise recipe_error(source, "targets", "required table ([targets] with tags)")
    _unknown(source, "targets.", tg, _TARGETS)
    t_tags = _tags(source, "targets.tags", tg.get("tags", []))
    t_any = _tags(source, "targets.any_tags", tg.get("any_tags", []))
    if not t_tags and not t_any:
        raise recipe_error(source, "targets", "empty query: give tags or any_tags")
    kind = tg.get("kind", "captured")
    if kind not in ("captured", "derived", "any"):
        raise recipe_error(source, "targets.kind", "must be 'captured', 'derived' or 'any'")

    out = data.get("output", {})
    if not isinstance(out, dict):
        raise recipe_error(source, "output", "must be a table")
    _unknown(source, "output.", out, _OUTPUT)
    set_tags = _tags(source, "output.set_tags", out.get("set_tags", []))

    eng = data.get("engine", {})
    if not isinstance(eng, dict):
        raise recipe_error(source, "engine", "must be a table")
    _unknown(source, "engine.", eng, set(_ENGINE))
    for k, v in eng.items():
        _check_type(source, _ENGINE[k], v)
    recipe = Recipe(
        name=name,
        description=str(data.get("description", "")),
        a=a,
        a_prime=ap,
        pair_by=pair_by,
        pairs=pairs,
        example_exclude=ex_exclude,
        target_tags=t_tags,
        target_any=t_any,
        exclude=_tags(source, "targets.exclude", tg.get("exclude", [])),
        target_kind=None if kind == "any" else kind,
        set_tags=set_tags,
        engine=dict(eng),
        source=source,
    )
    try:  # the engine checks its own ranges (finite, bounded), once, before any target
        recipe.config()
    except ConfigError as e:
        raise recipe_error(source, f"engine.{e.field}", e.what) from None
    return recipe


def _check_type(source: str, p: engine_params.Param, v: object) -> None:
    """A TOML value of the type ``p`` takes (its range is the engine's to check)."""
    if p.kind == "feet":
        legs = isinstance(v, list) and v and all(isinstance(leg, list) and 1 <= len(leg) <= 2 for leg in v)
        if not (legs and all(isinstance(n, str) and n for leg in v for n in leg)):
            raise recipe_error(source, f"engine.{p.name}", f"must be {p.rule}, not {shown(v)}")
        return
    typ = p.type
    ok = isinstance(v, typ) and not (typ is int and isinstance(v, bool))
    if typ is float and isinstance(v, int) and not isinstance(v, bool):
        ok = True
    if not ok:
        raise recipe_error(source, f"engine.{p.name}", f"must be {typ.__name__}, not {shown(v)}")


def recipe_of(recipe: str | dict) -> Recipe:
    """A recipe from its TOML file's path, or from the recipe as a dict (an ad-hoc one, named
    by its ``name``)."""
    if isinstance(recipe, str):
        return load_recipe(recipe)
    if not isinstance(recipe, dict):
        return parse_recipe(recipe, "<recipe>")
    name = recipe.get("name")
    # Named by its name when it is one; else by the value cut short (it may be anything).
    return parse_recipe(recipe, name if is_name(name) else "<ad hoc>" if not name else shown(name))


def _check_depth(source: str, data: dict) -> None:
    """Refuse tables and arrays nested deeper than MAX_RECIPE_DEPTH (walked without recursion:
    anything recursive on such a value, ``repr`` or ``json.dumps``, would exhaust the stack)."""
    stack: list[tuple[object, int]] = [(data, 1)]
    while stack:
        value, depth = stack.pop()
        if depth > MAX_RECIPE_DEPTH:
            raise RecipeError(f"recipe {printable(source)}: tables or arrays nested more than {MAX_RECIPE_DEPTH} deep")
        children = value.values() if isinstance(value, dict) else value if isinstance(value, list) else ()
        stack.extend((c, depth + 1) for c in children if isinstance(c, dict | list))


def _read_text(path: Path) -> str:
    """The UTF-8 text of a regular file of at most MAX_RECIPE_BYTES, else a RecipeError.

    Opened non-blocking, so a FIFO does not wait for a writer, and checked on the open
    descriptor (no race with a swapped file) before anything is read: /dev/zero never ends.
    """
    where = f"recipe {printable(str(path))}"
    try:
        raw = read_regular(path, MAX_RECIPE_BYTES, "a recipe")
    except FileRefused as e:
        raise RecipeError(f"{where}: {e.reason}") from None
    except OSError as e:
        raise RecipeError(f"{where}: cannot read ({e.strerror or e})") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise RecipeError(f"{where}: not UTF-8 text (byte {e.start} is {raw[e.start]:#04x})") from None


def load_recipe(path: str | Path) -> Recipe:
    """Read, parse and check a recipe file.

    Raises
    ------
    RecipeError
        One line naming the file: it cannot be read, is not a regular file, is too large, is not
        UTF-8 TOML, is nested too deep, or its contents are not a recipe (``parse_recipe``).
    """
    path = Path(path)
    text = _read_text(path)
    where = f"recipe {printable(str(path))}"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise RecipeError(f"{where}: not valid TOML ({e})") from None
    except RecursionError:  # tomllib parses nested arrays and inline tables by recursion
        raise RecipeError(f"{where}: tables or arrays nested more than {MAX_RECIPE_DEPTH} deep") from None
    return parse_recipe(data, str(path))
