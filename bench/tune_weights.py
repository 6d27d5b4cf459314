"""Choose the default fit weights and shrinkage by measurement (NOTES 17), on the tuning half only.

Runs the quality benchmark's fit grid (bench/quality.py: ``fit-w*-mu*-s*`` variants, without
retiming and cleanup so that only the pose model differs) on the tuning half of the Bandai
developer set and prints the table; the held-out half is never looked at here. The rule the
defaults follow (bench/RESULTS.md, "Quality benchmark"): the highest median gain over the tuning
half's cases, ties within 0.005 going to the better worst case. Run by hand:

    .venv/bin/python bench/tune_weights.py
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import quality  # noqa: E402


def main() -> int:
    grid = ["offset", *(v for v in quality.VARIANTS if v.startswith("fit-"))]
    return quality.main(["--half", "tune", "--no-write", "--variants", ",".join(grid)])


if __name__ == "__main__":
    sys.exit(main())
