#!/usr/bin/env python
"""Compare the ratios of a benchmark JSON with a baseline; exit 1 on a regression.

    python benchmarks/compare.py CURRENT.json BASELINE.json [--threshold 0.2]

Only ratios (quantities measured against each other in one run) are compared,
each in its own direction ("better": "higher" or "lower"); a ratio regressed
when it is worse than the baseline by more than the threshold (relative).
See ``benchmarks/common.py:compare``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.common import DEFAULT_THRESHOLD, compare  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("current")
    ap.add_argument("baseline")
    ap.add_argument("--threshold", type=float, default=DEFAULT_THRESHOLD,
                    help="relative regression threshold (default %(default)s)")
    args = ap.parse_args(argv)
    return compare(args.current, args.baseline, args.threshold)


if __name__ == "__main__":
    sys.exit(main())
