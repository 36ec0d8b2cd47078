"""Start-up time of the command line, side by side with the interpreter and JAX.

Each of ``python -c pass`` (the floor), ``python -c "import jax"`` (what every
command paid before the package became lazy), ``gridjax --help`` and every
``gridjax COMMAND --help`` is run as a fresh subprocess ``--repeat`` times; the
median wall time of each is printed, with the ratio of ``--help`` to
``import jax``.  Target (issue "A newcomer's first hour"): every ``--help``
under 1 s, i.e. without importing JAX.

Run: ``python benchmarks/bench_cli.py [--quick] [--json PATH]``.
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from benchmarks.common import Recorder, machine_info, print_machine  # noqa: E402

COMMANDS = ("demo", "domains", "info", "smooth", "untangle", "adapt", "quality")


def wall(argv, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        p = subprocess.run(argv, capture_output=True, text=True, timeout=300)
        times.append(time.perf_counter() - t0)
        if p.returncode != 0:
            raise RuntimeError(f"{argv}: exit {p.returncode}: {p.stderr[-500:]}")
    return statistics.median(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="one repetition each")
    ap.add_argument("--repeat", type=int, default=None, help="runs per command (default 5)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    repeat = a.repeat or (1 if a.quick else 5)
    rec = Recorder("bench_cli", "quick" if a.quick else "full")
    py = sys.executable
    floor = wall([py, "-c", "pass"], repeat)
    jax = wall([py, "-c", "import jax"], repeat)
    rec.add("python -c pass", "-", "wall", floor, "s")
    rec.add("import jax", "-", "wall", jax, "s")
    helps = {"--help": wall([py, "-m", "gridjax.cli", "--help"], repeat)}
    for c in COMMANDS:
        helps[f"{c} --help"] = wall([py, "-m", "gridjax.cli", c, "--help"], repeat)
    for k, v in helps.items():
        rec.add(f"gridjax {k}", "-", "wall", v, "s")
    slowest = max(helps.values())
    print_machine(machine_info(), "bench_cli")
    rec.print_records()
    rec.ratio("slowest --help / import jax", slowest / jax, better="lower", target=0.5)
    rec.ratio("slowest --help / python -c pass", slowest / floor, better="lower")
    rec.print_ratios()
    rec.check("every --help under 1 s", "-", slowest, 1.0, slowest < 1.0)
    if a.json:
        rec.write(a.json, machine_info())
    return 0


if __name__ == "__main__":
    sys.exit(main())
