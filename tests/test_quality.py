"""Held-out cases of the quality benchmark (bench/quality.py): mana's defaults must keep what they reach.

Run on purpose: ``pytest -m quality`` (skipped in the default run, and skipped cleanly where the
developer set ``../shared/data_samples_src`` is absent). The cases are a fixed sample of the
benchmark's held-out half, so nothing here was tuned on; the thresholds sit a little under
what the defaults reached there (bench/RESULTS.md, "Quality benchmark").
"""

from __future__ import annotations

import numpy as np
import pytest
import quality

from engine.analogy import analogize
from engine.config import AnalogyConfig
from engine.metrics import gain

pytestmark = pytest.mark.quality

if not quality.DATA.is_dir():
    pytest.skip(f"the developer set is not at {quality.DATA}", allow_module_level=True)

# Reached by the defaults on this sample (measured 2026-12-15): median 1.05, worst 0.52, at least
# the offset's gain on 44% (8 of 18); with the cleanup's root glide (ENGINE_VERSION 3) median
# 1.04, worst 0.49, at least the offset's on 61% (11 of 18). The held-out targets
# (1.25, 0.9, 80%) are not reached: bench/RESULTS.md, "Quality benchmark", "Cleanup that keeps
# the poses".
MEDIAN_AT_LEAST = 1.0
WORST_AT_LEAST = 0.45
OFFSET_SHARE_AT_LEAST = 0.5

HELD = [c for c in quality.cases() if c.half == "held"]
# Three evenly spread held-out cases of each kind (neutral, style-to-style) and group: 18.
SAMPLE = [
    c
    for kind in ("neutral", "style")
    for group in ("direction", "locomotion", "in-place")
    for cs in [[c for c in HELD if c.kind == kind and c.group == group]]
    for c in cs[:: len(cs) // 3][:3]
]


def _gains(config: AnalogyConfig) -> np.ndarray:
    out = []
    for c in SAMPLE:
        a, ap, b, truth = (quality.clip(x) for x in (c.a, c.a_prime, c.b, c.truth))
        out.append(gain(b, analogize(a, ap, b, config).motion, truth))
    return np.array(out)


@pytest.fixture(scope="module")
def gains():
    return {
        "defaults": _gains(AnalogyConfig()),
        "offset": _gains(AnalogyConfig(**quality.VARIANTS["offset"])),
    }


def test_the_sample_covers_every_group():
    assert {c.group for c in SAMPLE} == {"direction", "locomotion", "in-place"}
    assert {c.kind for c in SAMPLE} == {"neutral", "style"}


def test_defaults_keep_their_held_out_gains(gains):
    g = gains["defaults"]
    print("\n" + "\n".join(f"{c.b} -> {c.truth} ({c.a_prime}): {x:.3f}" for c, x in zip(SAMPLE, g, strict=True)))
    assert np.median(g) >= MEDIAN_AT_LEAST
    assert g.min() >= WORST_AT_LEAST


def test_defaults_are_not_worse_than_the_offset(gains):
    share = np.mean(gains["defaults"] >= gains["offset"] - 1e-9)
    print(f"\ndefaults >= offset on {share:.0%}; offset median {np.median(gains['offset']):.3f}")
    assert share >= OFFSET_SHARE_AT_LEAST


def test_the_examples_change_points_where_a_turning_walks_does_not_where_a_waves_does():
    rows = {r["group"]: r for r in quality.agreement(HELD)}
    print("\n" + quality.agreement_table(list(rows.values())))
    assert rows["direction"]["cos"] > 0.9
    assert rows["in-place"]["cos"] < 0.5
    assert 0 < rows["in-place"]["opposed"] < 0.5


def test_every_walk_take_of_the_half_is_given_as_examples():
    case = next(c for c in HELD if c.kind == "style")
    a, a_prime = quality.examples_of(case, "all-takes")
    s1, s2 = case.a.split("_")[1], case.a_prime.split("_")[1]
    assert [m.name for m in a] == [f"dataset-2_walk_{s1}_{t:03d}.bvh" for t in (2, 4)]
    assert [m.name for m in a_prime] == [f"dataset-2_walk_{s2}_{t:03d}.bvh" for t in (2, 4)]
    b, truth = quality.examples_of(case, "oracle")
    assert (b.name, truth.name) == (f"dataset-2_{case.b}.bvh", f"dataset-2_{case.truth}.bvh")
