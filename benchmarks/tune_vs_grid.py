"""drake-imp tune's TPE search against a fine exhaustive grid over the same space.

For each scenario and case: the TPE search with its default budget, then a grid over the
same dimensions (each log range at --points values, the ISMC off or on, every driver-model
option), both measured against the same baseline (the nominal under the same limits) on the
same engine. Prints each best feasible max deviation, their ratio, the runs and wall time
of each, and whether every chosen command stays within the rate limit.

    python benchmarks/tune_vs_grid.py [--scenario S.yaml --case C ...] [--duration 2]
        [--points 4] [--trials 40] [--workers 2]
"""
from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
DEFAULT = [("scenarios/panda_circle_franka.yaml", "proposed"),
           ("scenarios/panda_circle_rate_limit.yaml", "proposed")]


def fine_grid(dims, points: int):
    """The TPE's space as a grid: log ranges at ``points`` values, ISMC off or each on-pair."""
    from drake_imp.studies.tune import Dimension  # noqa: F401 - the type of dims
    axes, ismc = {}, {}
    for d in dims:
        if d.path == "ismc":
            continue
        if d.choices is not None:
            axes[d.path] = list(d.choices.values())
        else:
            lo, hi = math.log(d.low), math.log(d.high)
            values = [float(f"{math.exp(lo + i * (hi - lo) / (points - 1)):.3g}")
                      for i in range(points)]
            (ismc if d.path.startswith("controller.ismc.") else axes)[d.path] = values
    grid = dict(axes)
    if ismc:     # one grid axis of (d_max, boundary_layer) pairs is not expressible: both full
        grid["controller.ismc.d_max"] = [0.0] + ismc["controller.ismc.d_max"]
        grid["controller.ismc.boundary_layer"] = ismc["controller.ismc.boundary_layer"]
    return grid


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", action="append")
    p.add_argument("--case", action="append")
    p.add_argument("--duration", type=float, default=2.0)
    p.add_argument("--points", type=int, default=4)
    p.add_argument("--trials", type=int, default=40)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    pairs = list(zip(args.scenario, args.case)) if args.scenario else DEFAULT
    from drake_imp.sim.scenario import load_experiment
    from drake_imp.studies.engine import make_engine
    from drake_imp.studies.tune import search_space, tune
    with make_engine(args.workers) as engine, tempfile.TemporaryDirectory() as tmp:
        for scenario, case in pairs:
            path = REPO / scenario
            s = load_experiment(path, duration=args.duration).cases[case]
            grid = fine_grid(search_space(s), args.points)
            n = math.prod(len(v) for v in grid.values())
            out = {}
            for kind, kwargs in (("tpe", {"trials": args.trials}), ("grid", {"grid": grid})):
                t0 = time.perf_counter()
                r = tune(path, case, Path(tmp) / f"{path.stem}_{kind}", engine,
                         duration=args.duration, **kwargs)
                wall = time.perf_counter() - t0
                out[kind] = r
                c = r.chosen
                print(f"{path.stem} {case} {kind}: {len(r.candidates)} candidates, {r.ran} "
                      f"runs, {wall:.0f} s: best {c.max_dev_m * 1e3:.4g} mm at "
                      f"{c.peak_rate:.4g} N m/s ({r.summary()}); baseline {r.baseline}"
                      if c else f"{path.stem} {case} {kind}: no feasible candidate")
                if c:
                    print(f"  chosen: {c.params}")
            if out["tpe"].chosen and out["grid"].chosen:
                ratio = out["tpe"].chosen.max_dev_m / out["grid"].chosen.max_dev_m
                print(f"{path.stem} {case}: TPE / grid = {ratio:.3f} (grid of {n} points)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
