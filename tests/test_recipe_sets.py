"""Example sets in recipes: ``pair_by`` over several tag keys, ``[examples] exclude``, the
clips left unpaired, targets that are an example A themselves (a captured counterpart), and
the pair weights a run keeps (catalog/examplesets.py, catalog/recipe_parse.py,
catalog/recipes.py), on real catalogs of the sample clips."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from catalog import Catalog
from catalog.examplesets import pair_rows, pair_weights, weighted_pairs, weights_text
from catalog.ingest import ingest
from catalog.recipe_parse import load_recipe, parse_recipe
from catalog.recipes import RecipeError, resolve

ROOT = Path(__file__).resolve().parents[1]
BANDAI = ROOT / "data_samples" / "bandai"

SET = {
    "name": "set-elderly",
    "examples": {"a": ["style:normal"], "a_prime": ["style:elderly"], "pair_by": ["content", "take"]},
    "targets": {"tags": ["style:normal"]},
    "output": {"set_tags": ["style:elderly"]},
}


@pytest.fixture(scope="module")
def cat(tmp_path_factory) -> Catalog:
    """Every sample clip (22 Bandai clips) in one catalog; the tests only read it."""
    c = Catalog.create(tmp_path_factory.mktemp("sets") / "cat")
    assert ingest(c, [BANDAI], workers=1).ok
    return c


def _names(rows) -> list[str]:
    return [r["name"].removeprefix("dataset-2_") for r in rows]


def _recipe(**examples) -> dict:
    return {**SET, "examples": {**SET["examples"], **examples}}


def test_a_style_set_pairs_every_kind_held_in_both_styles(cat):
    r = resolve(cat, parse_recipe(SET, "set.toml"))
    assert [(a, ap) for a, ap in zip(_names(p[0] for p in r.pairs), _names(p[1] for p in r.pairs), strict=True)] == [
        ("raise-up-left-hand_normal_001", "raise-up-left-hand_elderly_001"),
        ("raise-up-right-hand_normal_001", "raise-up-right-hand_elderly_001"),
        ("run_normal_001", "run_elderly_001"),
        ("walk_normal_001", "walk_elderly_001"),
    ]
    # The normal clips with no elderly take of the same kind and take are listed by name.
    assert sorted((u.side, u.row["name"].removeprefix("dataset-2_"), u.why) for u in r.unpaired) == [
        ("a", "walk-turn-left_normal_001", "no A' with content:walk-turn-left, take:001"),
        ("a", "walk_normal_002", "no A' with content:walk, take:002"),
        ("a", "wave-right-hand_normal_001", "no A' with content:wave-right-hand, take:001"),
    ]
    # Of the 7 normal targets, the 4 that are an example A have their A' as counterpart.
    assert sorted(_names(r.targets)) == ["walk-turn-left_normal_001", "walk_normal_002", "wave-right-hand_normal_001"]
    assert sorted(zip(_names(t for t, _ in r.counterparts), _names(ap for _, ap in r.counterparts), strict=True)) == [
        ("raise-up-left-hand_normal_001", "raise-up-left-hand_elderly_001"),
        ("raise-up-right-hand_normal_001", "raise-up-right-hand_elderly_001"),
        ("run_normal_001", "run_elderly_001"),
        ("walk_normal_001", "walk_elderly_001"),
    ]
    pairs = r.example_pairs()
    assert [p["pair"] for p in pairs] == [0, 1, 2, 3] and pairs[2]["a_name"] == "dataset-2_run_normal_001"
    assert pairs[2]["a"] == r.pairs[2][0]["clip_id"] and pairs[2]["a_prime"] == r.pairs[2][1]["clip_id"]


def test_one_key_pairs_across_kinds_as_it_always_did(cat):
    """pair_by = "take" alone pairs each normal clip of take 001 with the first elderly clip of
    take 001, whatever its kind: the list of keys is what keeps walks with walks."""
    r = resolve(cat, parse_recipe(_recipe(pair_by="take"), "set.toml"))
    kinds = {ap["name"] for _, ap in r.pairs}
    assert len(r.pairs) == 6 and len(kinds) == 1  # six normal takes 001, one A' for all of them


def test_examples_exclude_leaves_clips_out_of_the_set(cat):
    r = resolve(cat, parse_recipe(_recipe(exclude=["content:run"]), "set.toml"))
    assert _names(p[0] for p in r.pairs) == [
        "raise-up-left-hand_normal_001", "raise-up-right-hand_normal_001", "walk_normal_001"]  # fmt: skip
    # The run is no example now: it is a target like any other, with no counterpart.
    assert "run_normal_001" in _names(r.targets)
    assert "run_normal_001" not in _names(t for t, _ in r.counterparts)
    with pytest.raises(RecipeError, match=r"examples.a_prime: query .* matches no clip \(less examples.exclude"):
        resolve(cat, parse_recipe(_recipe(exclude=["style:elderly"]), "set.toml"))


def test_the_derivation_key_holds_every_pair(cat):
    full = resolve(cat, parse_recipe(SET, "set.toml"))
    fewer = resolve(cat, parse_recipe(_recipe(exclude=["content:run"]), "set.toml"))
    target = next(t for t in full.targets if t["name"].endswith("wave-right-hand_normal_001"))
    assert full.derivation_key(target) != fewer.derivation_key(target)
    assert len(full.example_digests) == 4 and len(fewer.example_digests) == 3
    # A one-key recipe's pairs found by tags key the same as the same pairs named by id: its
    # keys are what they were (a list pair_by only adds pairs).
    elderly = load_recipe(ROOT / "recipes" / "style-elderly.toml")
    by_tags = resolve(cat, elderly)
    (a, ap), = by_tags.pairs
    named = {"name": elderly.name, "examples": {"pairs": [[a["clip_id"], ap["clip_id"]]]},
             "targets": {"tags": ["style:normal"], "exclude": ["content:walk"]}, "engine": elderly.engine}  # fmt: skip
    by_ids = resolve(cat, parse_recipe(named, "named.toml"))
    assert [by_tags.derivation_key(t) for t in by_tags.targets] == [by_ids.derivation_key(t) for t in by_ids.targets]
    assert elderly.pair_by == ("take",) and _names([a, ap]) == ["walk_normal_001", "walk_elderly_001"]


def test_a_second_a_prime_of_the_same_values_is_unpaired(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for label in ("walk_normal_001", "walk_elderly_001", "run_normal_001"):
        shutil.copy(BANDAI / f"dataset-2_{label}.bvh", src)
    cat = Catalog.create(tmp_path / "cat")
    assert ingest(cat, [src], workers=1).ok
    # The CMU walk tagged by hand as another elderly walk of take 001: the first A' is paired.
    assert ingest(cat, [ROOT / "data_samples" / "cmu"], tags=["content:walk", "style:elderly", "take:001"],
                  workers=1).ok  # fmt: skip
    recipe = _recipe(a=["content:walk", "style:normal"], a_prime=["content:walk", "style:elderly"])
    r = resolve(cat, parse_recipe(recipe, "r.toml"))
    assert _names(r.pairs[0]) == ["walk_normal_001", "walk_elderly_001"] and len(r.pairs) == 1
    assert [(u.side, u.row["name"], u.why) for u in r.unpaired] == [
        ("a_prime", "131_01", "another A' (dataset-2_walk_elderly_001) has the same content:walk, take:001")
    ]


def test_clips_without_a_key_agree_with_each_other():
    """A clip with no tag of a key agrees with another without it, as with one key always: a
    catalog without takes still pairs its single A with its single A'."""
    def row(cid, *tags):
        return {"clip_id": cid, "name": cid, "tags": list(tags)}

    a = [row("a1", "content:walk"), row("a2", "content:run", "take:002")]
    ap = [row("b1", "content:walk"), row("b2", "content:run", "take:001")]
    pairs, unpaired = pair_rows(a, ap, ("content", "take"))
    assert [(x["clip_id"], y["clip_id"]) for x, y in pairs] == [("a1", "b1")]
    assert sorted((u.row["clip_id"], u.why) for u in unpaired) == [
        ("a2", "no A' with content:run, take:002"), ("b2", "no A with content:run, take:001")]  # fmt: skip


@pytest.mark.parametrize(
    ("pair_by", "field"),
    [
        ([], "examples.pair_by: must be a tag key"),
        ("", "examples.pair_by: must be a tag key"),
        (["content", 3], "examples.pair_by: must be a tag key"),
        (["content", "take", "content"], "examples.pair_by: 'content' is given twice"),
        (["style:normal"], "examples.pair_by: 'style:normal' is not a tag key"),
        ({"content": True}, "examples.pair_by: must be a tag key"),
    ],
)
def test_broken_pair_by_names_the_field(pair_by, field):
    with pytest.raises(RecipeError, match="recipe bad.toml: " + field):
        parse_recipe(_recipe(pair_by=pair_by), "bad.toml")


def test_examples_exclude_is_checked():
    with pytest.raises(RecipeError, match="examples.exclude: tag 'run' is not KEY:VALUE"):
        parse_recipe(_recipe(exclude=["run"]), "bad.toml")
    pairs = {**SET, "examples": {"pairs": [["c1", "c2"]], "exclude": ["take:002"]}}
    with pytest.raises(RecipeError, match="examples.exclude: filters the a/a_prime queries"):
        parse_recipe(pairs, "bad.toml")
    assert parse_recipe(SET, "ok.toml").pair_by == ("content", "take")


def test_pair_weights_fall_back_to_equal_over_the_pairs_kept():
    assert pair_weights({"pair_weights": [0.5, 0.0, 0.25, 0.25]}, 4) == [0.5, 0.0, 0.25, 0.25]
    assert pair_weights({"excluded_pairs": [1]}, 4) == pytest.approx([1 / 3, 0.0, 1 / 3, 1 / 3])
    assert pair_weights({"pair_weights": [1.0]}, 4) == [0.25] * 4  # not one per pair: not the engine's
    assert pair_weights({"excluded_pairs": [0]}, 1) is None
    pairs = [{"pair": k, "a_name": f"a{k}", "a_prime_name": f"b{k}"} for k in range(3)]
    ranked = weighted_pairs(pairs, [0.2, 0.0, 0.8])
    assert [(p["pair"], p["weight"]) for p in ranked] == [(2, 0.8), (0, 0.2), (1, 0.0)]
    assert weights_text(ranked) == "a2 : b2 0.80, a0 : b0 0.20 (1 left out)"
    assert weights_text(ranked, limit=1) == "a2 : b2 0.80, 1 more (1 left out)"
