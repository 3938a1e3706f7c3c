"""What the collision monitor costs per tick: the same closed loop with and without it.

    python benchmarks/bench_collision.py [--duration 2] [--repeats 5]

In one process, interleaved, on the paper's 8-link arm (proposed, 500 sin t, no contact, so
no detection) and on the Panda's 6-D circle (scenarios/panda_circle.yaml, proposed), time
  (a) the case as it is,
  (b) with the monitor detecting only (reaction none),
  (c) with the monitor and its default reaction (yield_nullspace: the gates are in the loop),
and quote medians and ratios to (a). The monitor adds Python LeafSystems per tick (its
update; the reaction's update and output; with yield, the joint DOB's gate and the posture
scale), so its cost is a fixed number of callbacks plus one n x n product.
"""
from __future__ import annotations

import argparse
import copy
import statistics
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from bench_closed_loop import time_closed_loop as wall_per_second  # noqa: E402

from drake_imp.sim.robot import example_robot_data_root  # noqa: E402
from drake_imp.sim.scenario import load_experiment  # noqa: E402
from drake_imp.sim.schema import CollisionConfig  # noqa: E402


def variants(s):
    out = {"without": s}
    for name, reaction in (("detect only", "none"), ("yield", "yield_nullspace")):
        v = copy.deepcopy(s)
        v.controller.collision = CollisionConfig(thresholds=[1e9], reaction=reaction)
        out[name] = v
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=2.0)
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args(argv)
    arms = [("8 links", REPO / "scenarios/paper_fig2_3.yaml", "proposed_bl")]
    if example_robot_data_root() is not None:
        arms.append(("panda 6-D", REPO / "scenarios/panda_circle.yaml", "proposed"))
    print(f"closed loop with / without the collision monitor, {a.duration:g} s simulated, "
          f"median of {a.repeats} (wall s per simulated s; ratio to without)")
    for label, path, case in arms:
        runs = variants(load_experiment(path).cases[case])
        for s in runs.values():
            wall_per_second(s, 0.05)                      # warm up
        times = {k: [] for k in runs}
        for _ in range(a.repeats):                        # interleaved: same machine state
            for k, s in runs.items():
                times[k].append(wall_per_second(s, a.duration))
        base = statistics.median(times["without"])
        ticks = 1.0 / runs["without"].controller.period
        cells = []
        for k, v in times.items():
            med = statistics.median(v)
            cells.append(f"{k}: {med:.4f} ({med / base:.3f}x, +{(med - base) * 1e6 / ticks:.0f}"
                         f" us/tick)")
        print(f"{label:>9}  " + ";  ".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
