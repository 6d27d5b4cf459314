"""One error family per layer: the engine's errors are EngineErrors, the catalog's (recipes'
included) CatalogErrors, so callers catch what describes bad input and nothing else."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from pathlib import Path

import numpy as np
import pytest

import catalog
import engine
from catalog import CatalogError
from catalog.recipe_parse import load_recipe, parse_recipe
from catalog.recipes import RecipeError
from engine.align import dtw
from engine.bvh import read_bvh
from engine.bvh_write import write_bvh
from engine.config import AnalogyConfig
from engine.errors import EngineError
from engine.motion import Motion

ROOT = Path(__file__).resolve().parents[1]


def _exceptions(package) -> list[type]:
    out = []
    for info in pkgutil.iter_modules(package.__path__):
        module = importlib.import_module(f"{package.__name__}.{info.name}")
        out += [
            c
            for _, c in inspect.getmembers(module, inspect.isclass)
            if c.__module__ == module.__name__ and issubclass(c, BaseException)
        ]
    return out


@pytest.mark.parametrize(("package", "base"), [(engine, EngineError), (catalog, CatalogError)])
def test_every_error_class_of_a_layer_is_of_its_family(package, base):
    found = _exceptions(package)
    assert base in found  # the scan sees the family's own module
    # A fault of the machine is an OSError with its errno, as the kernel's own (a full disk).
    machine = {"DiskFull"}
    assert [c.__name__ for c in found if not issubclass(c, base) and c.__name__ not in machine] == []
    assert all(issubclass(c, OSError) for c in found if c.__name__ in machine)


def test_bad_input_to_the_engine_is_an_engine_error(tmp_path, clip):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n")
    with pytest.raises(EngineError, match="bad.bvh"):
        read_bvh(bad)
    with pytest.raises(EngineError, match="NaN"):
        dtw(np.array([0.0, np.nan, 1.0]), np.zeros(3))
    with pytest.raises(EngineError, match="slope must be a whole number in"):
        AnalogyConfig(slope=99)
    m = clip("walk_normal_001")
    values = m.channels.copy()
    values[0, 0] = np.inf
    with pytest.raises(EngineError, match="cannot be written to BVH"):
        write_bvh(Motion(m.skeleton, values, m.frame_time, name="inf"), tmp_path / "inf.bvh")
    with pytest.raises(EngineError, match="range"):
        m.trim(5, 5)


def test_a_bad_recipe_is_a_recipe_error_and_a_catalog_error(tmp_path):
    assert issubclass(RecipeError, CatalogError)
    path = tmp_path / "r.toml"
    path.write_text('name = "x"\n[examples\n')
    with pytest.raises(RecipeError, match=r"^recipe .*r\.toml: not valid TOML"):
        load_recipe(path)
    with pytest.raises(RecipeError, match="^recipe nowhere.toml: cannot read"):
        load_recipe("nowhere.toml")
    base = {"name": "x", "examples": {"pairs": [["a", "b"]]}, "targets": {"tags": ["k:v"]}}
    with pytest.raises(RecipeError, match=r"^recipe r: engine.slope: must be a whole number in \[3, 10\], got 1$"):
        parse_recipe({**base, "engine": {"slope": 1}}, "r")
    with pytest.raises(CatalogError, match="engine.colour: unknown key"):
        parse_recipe({**base, "engine": {"colour": 1}}, "r")
