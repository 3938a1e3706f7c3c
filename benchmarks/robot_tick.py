"""The robot loop's controller tick in one process: ``RobotControl.handle`` (status in,
command out, then the DOB / ISMC update and the log) fed a recorded status stream, for either
form of the controller. What ``bench_robot_io.py`` reports per form.

    python benchmarks/robot_tick.py [--implementation fast|fused] [--ticks 1000]
                                    [--states FILE.npz] [--record FILE.npz]

``--record`` writes the statuses (utime, q, v) of a lockstep run of panda_circle (proposed)
over memq://; ``--states`` replays them: every form then sees the same robot. Without
``--states`` it records them first, in the same process. Prints the latency (status receipt
to command publish) and the whole handle per tick, p50 / p99. Under callgrind the difference
between two tick counts is the controller's instructions per tick (bench_robot_io.py).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from drake_imp.sim.scenario import load_experiment  # noqa: E402

SCENARIO, CASE = REPO / "scenarios" / "panda_circle.yaml", "proposed"


def scenario():
    return load_experiment(SCENARIO).cases[CASE]


def record(ticks: int):
    """(utime [us], q, v) of ``ticks`` statuses of a lockstep run over memq://."""
    from drake_imp.apps.robot_io import lockstep_in_process
    s = scenario()
    _, station = lockstep_in_process(s, duration=ticks * s.controller.period)
    utime = np.round(station.t * 1e6).astype(np.int64)
    return utime, station["q"], station["v"]


def replay(implementation: str, utime, q, v, ticks: int):
    """Feed ``ticks`` statuses to a fresh RobotControl; (latency, handle) seconds per tick."""
    from pydrake.lcm import DrakeLcm

    from drake_imp.apps.robot_io import RobotControl
    control = RobotControl(scenario(), "panda", DrakeLcm("memq://"),
                           implementation=implementation, warn=lambda *_: None)
    handle = np.zeros(ticks)
    for k in range(ticks):
        t0 = time.perf_counter()
        control.handle(t0, int(utime[k]), q[k], v[k])
        handle[k] = time.perf_counter() - t0
    return control.result()["latency"][:, 0], handle


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--implementation", choices=("fast", "fused"), default="fused")
    p.add_argument("--ticks", type=int, default=1000)
    p.add_argument("--states", help="statuses to replay (from --record)")
    p.add_argument("--record", help="write the statuses of a lockstep run here and stop")
    a = p.parse_args(argv)
    if a.record:
        utime, q, v = record(a.ticks)
        np.savez(a.record, utime=utime, q=q, v=v)
        return 0
    if a.states:
        with np.load(a.states) as z:
            utime, q, v = z["utime"], z["q"], z["v"]
    else:
        utime, q, v = record(a.ticks)
    latency, handle = replay(a.implementation, utime, q, v, min(a.ticks, len(utime)))
    ms = lambda x, pct: np.percentile(x, pct) * 1e3  # noqa: E731
    print(f"{a.implementation}: {len(handle)} ticks, latency p50 {ms(latency, 50):.3f} ms, "
          f"p99 {ms(latency, 99):.3f} ms; whole handle p50 {ms(handle, 50):.3f} ms, p99 "
          f"{ms(handle, 99):.3f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
