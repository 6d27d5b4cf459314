"""Recipes: one enrichment job as a TOML file, checked before any work is done.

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

import hashlib
import json
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from engine import ENGINE_VERSION
from engine import params as engine_params
from engine.config import AnalogyConfig
from engine.errors import ConfigError, control_char, printable, shown
from engine.files import FileRefused, read_regular

from .errors import CatalogError
from .examplesets import Unpaired, clip_name, counterparts, pair_rows
from .query import select
from .store import Catalog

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


class RecipeError(CatalogError):
    """A broken recipe: one line naming the recipe and the field."""


@dataclass(frozen=True)
class Recipe:
    name: str
    description: str = ""
    a: tuple[str, ...] = ()
    a_prime: tuple[str, ...] = ()
    pair_by: tuple[str, ...] = ("take",)
    pairs: tuple[tuple[str, str], ...] = ()
    example_exclude: tuple[str, ...] = ()
    target_tags: tuple[str, ...] = ()
    target_any: tuple[str, ...] = ()
    exclude: tuple[str, ...] = ()
    target_kind: str | None = "captured"
    set_tags: tuple[str, ...] = ()
    engine: dict = field(default_factory=dict)
    source: str = "<recipe>"

    def config(self) -> AnalogyConfig:
        return engine_params.make_config(self.engine)

    def params(self) -> dict:
        """The engine settings in full (defaults filled in), by name: what the run records,
        provenance and reports show."""
        return engine_params.values(self.config())


def _fail(source: str, where: str, what: str) -> RecipeError:
    # The source is a path or an ad-hoc name: escaped, so the error stays on one line.
    return RecipeError(f"recipe {printable(source)}: {where}: {what}")


def _tags(source: str, where: str, value) -> tuple[str, ...]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(t, str) for t in value):
        raise _fail(source, where, "must be a list of KEY:VALUE strings")
    for t in value:
        key, sep, val = t.partition(":")
        if not (sep and key and val):
            raise _fail(source, where, f"tag {shown(t)} is not KEY:VALUE")
        if control_char(t) is not None:  # tags are stored in the catalog and printed in tables
            raise _fail(source, where, f"tag {shown(t)} has a control character")
    return tuple(value)


def _pair_by(source: str, value) -> tuple[str, ...]:
    """``pair_by``: one tag key or a non-empty list of distinct ones."""
    keys = [value] if isinstance(value, str) else value
    rule = "must be a tag key such as 'take', or a list of them such as ['content', 'take']"
    if not isinstance(keys, list) or not keys or not all(isinstance(k, str) and k for k in keys):
        raise _fail(source, "examples.pair_by", rule)
    for k in keys:
        if ":" in k or control_char(k) is not None or k != k.strip():
            raise _fail(source, "examples.pair_by", f"{shown(k)} is not a tag key (no ':', space or control character)")
    if len(set(keys)) != len(keys):
        raise _fail(source, "examples.pair_by", f"{shown(next(k for k in keys if keys.count(k) > 1))} is given twice")
    return tuple(keys)


def _unknown(source: str, where: str, table: dict, allowed: set) -> None:
    extra = sorted(set(table) - allowed)
    if extra:
        raise _fail(source, f"{where}{extra[0]}", f"unknown key (allowed: {', '.join(sorted(allowed))})")


def parse_recipe(data: dict, source: str = "<recipe>") -> Recipe:
    """Validate a recipe's contents (the parsed TOML) and build a Recipe."""
    if not isinstance(data, dict):
        raise RecipeError(f"recipe {printable(source)}: must be a table of settings, not {type(data).__name__}")
    _check_depth(source, data)
    _unknown(source, "", data, _TOP)
    name = data.get("name")
    if name is None:
        raise _fail(source, "name", f"required: {NAME_RULE}")
    if not is_name(name):
        raise _fail(source, "name", f"{shown(name)} is not a recipe name: {NAME_RULE}")
    ex = data.get("examples")
    if not isinstance(ex, dict):
        raise _fail(source, "examples", "required table ([examples] with a/a_prime or pairs)")
    _unknown(source, "examples.", ex, _EXAMPLES)
    pairs: tuple[tuple[str, str], ...] = ()
    if "pairs" in ex:
        raw = ex["pairs"]
        if (
            not isinstance(raw, list)
            or not raw
            or not all(isinstance(p, list) and len(p) == 2 and all(isinstance(x, str) for x in p) for p in raw)
        ):
            raise _fail(source, "examples.pairs", "must be a non-empty list of [A, A'] clip id pairs")
        pairs = tuple((p[0], p[1]) for p in raw)
        if "a" in ex or "a_prime" in ex:
            raise _fail(source, "examples", "give either pairs or a/a_prime, not both")
    else:
        for k in ("a", "a_prime"):
            if k not in ex:
                raise _fail(source, f"examples.{k}", "required (a tag query), or give examples.pairs")
    a = _tags(source, "examples.a", ex["a"]) if "a" in ex else ()
    ap = _tags(source, "examples.a_prime", ex["a_prime"]) if "a_prime" in ex else ()
    if "pairs" not in ex and (not a or not ap):
        raise _fail(source, "examples", "empty query")
    pair_by = _pair_by(source, ex.get("pair_by", "take"))
    ex_exclude = _tags(source, "examples.exclude", ex.get("exclude", []))
    if ex_exclude and "pairs" in ex:
        raise _fail(source, "examples.exclude", "filters the a/a_prime queries; explicit pairs are given as they are")

    tg = data.get("targets")
    if not isinstance(tg, dict):
        raise _fail(source, "targets", "required table ([targets] with tags)")
    _unknown(source, "targets.", tg, _TARGETS)
    t_tags = _tags(source, "targets.tags", tg.get("tags", []))
    t_any = _tags(source, "targets.any_tags", tg.get("any_tags", []))
    if not t_tags and not t_any:
        raise _fail(source, "targets", "empty query: give tags or any_tags")
    kind = tg.get("kind", "captured")
    if kind not in ("captured", "derived", "any"):
        raise _fail(source, "targets.kind", "must be 'captured', 'derived' or 'any'")

    out = data.get("output", {})
    if not isinstance(out, dict):
        raise _fail(source, "output", "must be a table")
    _unknown(source, "output.", out, _OUTPUT)
    set_tags = _tags(source, "output.set_tags", out.get("set_tags", []))

    eng = data.get("engine", {})
    if not isinstance(eng, dict):
        raise _fail(source, "engine", "must be a table")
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
        raise _fail(source, f"engine.{e.field}", e.what) from None
    return recipe


def _check_type(source: str, p: engine_params.Param, v: object) -> None:
    """A TOML value of the type ``p`` takes (its range is the engine's to check)."""
    if p.kind == "feet":
        legs = isinstance(v, list) and v and all(isinstance(leg, list) and 1 <= len(leg) <= 2 for leg in v)
        if not (legs and all(isinstance(n, str) and n for leg in v for n in leg)):
            raise _fail(source, f"engine.{p.name}", f"must be {p.rule}, not {shown(v)}")
        return
    typ = p.type
    ok = isinstance(v, typ) and not (typ is int and isinstance(v, bool))
    if typ is float and isinstance(v, int) and not isinstance(v, bool):
        ok = True
    if not ok:
        raise _fail(source, f"engine.{p.name}", f"must be {typ.__name__}, not {shown(v)}")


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


@dataclass(frozen=True)
class Resolved:
    """A recipe against a catalog: example pairs and targets as index rows.

    ``targets`` are the targets to enrich; ``counterparts`` the targets the recipe selected that
    are an example A themselves, each with its A' (a captured counterpart: not enriched, only
    reported); ``unpaired`` the example clips its queries found no partner for."""

    recipe: Recipe
    pairs: tuple[tuple[dict, dict], ...]
    targets: tuple[dict, ...]
    counterparts: tuple[tuple[dict, dict], ...] = ()
    unpaired: tuple[Unpaired, ...] = ()

    @property
    def example_digests(self) -> list[list[str]]:
        return [[a["digest"], ap["digest"]] for a, ap in self.pairs]

    def example_pairs(self) -> list[dict]:
        """Each pair as provenance and reports name it: ``pair`` (its number), ``a``,
        ``a_prime`` (clip ids) and ``a_name``, ``a_prime_name``."""
        return [
            {"pair": k, "a": a["clip_id"], "a_prime": ap["clip_id"], "a_name": clip_name(a),
             "a_prime_name": clip_name(ap)}
            for k, (a, ap) in enumerate(self.pairs)
        ]

    def derivation_key(self, target: dict) -> str:
        """Content key of one B': recipe name, engine settings (every one of
        ``engine.params``, see ``key_values``) and version, every example pair's digests (in
        pair order: a changed example set is another key) and the target's digest. Same
        inputs → same key, whatever the files are called."""
        payload = {
            "recipe": self.recipe.name,
            "params": engine_params.key_values(self.recipe.config()),
            "engine_version": ENGINE_VERSION,
            "examples": self.example_digests,
            "target": target["digest"],
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def resolve(catalog: Catalog, recipe: Recipe) -> Resolved:
    """Find the recipe's example pairs and targets; refuse empty queries and examples whose
    skeletons differ (targets on another skeleton fail one by one, later). A target that is an
    example A is set apart with its A' (``Resolved.counterparts``)."""
    table = catalog.clips()  # a clip is selected by the tags of all its derivations
    src = recipe.source
    unpaired: list[Unpaired] = []
    if recipe.pairs:
        pairs = []
        for k, (a, ap) in enumerate(recipe.pairs):
            try:
                pairs.append((catalog.row(a), catalog.row(ap)))
            except CatalogError as e:
                raise _fail(src, f"examples.pairs[{k}]", str(e)) from None
    else:
        # Examples found by tags are captures: a B' carries the tags its recipe sets, so a
        # recipe whose targets include takes of its examples' kind would otherwise find its own
        # B' among the A' of its next run, and never be done (a clip named by id may be derived).
        rows_a, rows_ap = (_examples(table, recipe, side) for side in ("a", "a_prime"))
        pairs, unpaired = pair_rows(rows_a, rows_ap, recipe.pair_by)
        if not pairs:
            keys = " and ".join(repr(k) for k in recipe.pair_by)
            raise _fail(src, "examples.pair_by", f"no A and A' clips share a {keys} tag value")
    skeletons = {r["skeleton_id"] for p in pairs for r in p}
    if len(skeletons) > 1:
        raise _fail(src, "examples", f"example clips have {len(skeletons)} different skeletons")
    targets = select(table, recipe.target_tags, recipe.target_any, kind=recipe.target_kind)
    excluded = set(recipe.exclude)
    rows = [r for r in targets.to_pylist() if not excluded & set(r["tags"])]
    if not rows:
        raise _fail(src, "targets", "query matches no clip")
    todo, have = counterparts(rows, pairs)
    return Resolved(
        recipe=recipe, pairs=tuple(pairs), targets=tuple(todo), counterparts=tuple(have), unpaired=tuple(unpaired)
    )


def _examples(table, recipe: Recipe, side: str) -> list[dict]:
    """The captured clips of the recipe's ``a`` or ``a_prime`` query, less ``examples.exclude``."""
    query, left_out = getattr(recipe, side), set(recipe.example_exclude)
    rows = [r for r in select(table, query, kind="captured").to_pylist() if not left_out & set(r["tags"])]
    if not rows:
        less = f" (less examples.exclude {list(recipe.example_exclude)})" if left_out else ""
        raise _fail(recipe.source, f"examples.{side}", f"query {list(query)} matches no clip{less}")
    return rows
