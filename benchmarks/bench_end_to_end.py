"""A whole run through the command line against the floor: what logging, metrics and figures
add on top of the closed loop.

    python benchmarks/bench_end_to_end.py [--repeats 3] [--case proposed]

For each form of the controller (blocks "fast", "fused"): ``drake-imp run
scenarios/paper_fig2_3.yaml --case <case> --implementation <form>`` as a user types it, for
21 s and for 1 s of simulated time; their difference in wall time is what 20 s of the case
cost (start-up, imports and the constant part of the figures cancel). A run of a case also
simulates the experiment's baseline (its deviations are measured against it), so the floor
is counted once per case simulated: benchmarks/floor.py's level d (one Python LeafSystem,
the model quantities and an operational-space torque) stepped for the same 20 s, in the same
run, as the plant alone. Medians of ``--repeats``, interleaved.
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from floor import time_floor  # noqa: E402

from drake_imp.sim.scenario import load_experiment  # noqa: E402

PAPER = REPO / "scenarios" / "paper_fig2_3.yaml"


def run_wall(case: str, form: str, duration: float, out: Path) -> float:
    """Wall seconds of one ``drake-imp run`` (a fresh process, as a user runs it)."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "run", str(PAPER), "--case",
                    case, "--implementation", form, "--duration", str(duration), "--out",
                    str(out), "--quiet"], check=True, cwd=REPO, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--case", default="proposed")
    p.add_argument("--long", type=float, default=21.0, help="the long run [s]")
    p.add_argument("--short", type=float, default=1.0, help="the short run [s]")
    a = p.parse_args(argv)
    exp = load_experiment(PAPER)
    s = exp.cases[a.case]
    simulated = len({a.case, exp.baseline} - {None})      # the cases one run simulates
    span = a.long - a.short
    forms = ("fast", "fused")
    runs = {f: [] for f in forms}
    floor, plant = [], []
    time_floor(s, 2, 0.05)
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(a.repeats):
            for form in forms:
                out = Path(tmp) / f"{form}{k}"
                runs[form].append(run_wall(a.case, form, a.long, out)
                                  - run_wall(a.case, form, a.short, out))
            floor.append(time_floor(s, 2, span) * span * simulated)
            plant.append(time_floor(s, None, span) * span * simulated)
    mf, mp = statistics.median(floor), statistics.median(plant)
    print(f"{a.case} of {PAPER.name} ({simulated} case(s) simulated: with the baseline), "
          f"{span:g} s ({a.long:g} s - {a.short:g} s runs), median of {a.repeats}: plant "
          f"alone {mp:.2f} s, floor {mf:.2f} s ({mf / mp:.2f}x the plant)")
    for form in forms:
        m = statistics.median(runs[form])
        print(f"drake-imp run --implementation {form}: {m:.2f} s = {m / mf:.2f}x the floor, "
              f"{m / mp:.2f}x the plant")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
