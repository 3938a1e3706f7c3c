"""Where the closed loop's time goes: the 8-link proposed loop with its Python parts stubbed out
one after the other (not a physics run: a stubbed loop computes nonsense, only its cost counts).

    python benchmarks/anatomy.py [--repeats 3] [--implementation fast|fused]

Rows, each including the stubs above it:
  full loop                    as in bench_closed_loop.py (loggers of a normal run)
  actuator -> zero torque      TaskSpaceActuator outputs zeros, reads no input port
  model -> frozen              compute_task_dynamics copies one precomputed TaskDynamics
  task_state -> constant       the task model's outputs no longer read task_dynamics
  ISMC law -> constant         SlidingModeLaw outputs zeros (no Python left per tick but the
                               two constant callbacks)
  no loggers                   the eleven VectorLogSinks are not added
The last rows are the cost of the block diagram itself (C++ systems, events, caching).

With ``--implementation fused`` (the controller as one LeafSystem, one callback per tick):
  full loop                    the fused loop (its one logger on the tick, two on the plant)
  model -> frozen              compute_task_dynamics copies one precomputed TaskDynamics
  tick -> constant             FusedController's tick is a copy of its first value (the one
                               Python callback per tick is all that is left)
  no loggers                   the three VectorLogSinks are not added
and, in the same run for reference: the plant alone, the plant with one Python callback that
copies zeros, and the floor (benchmarks/floor.py levels a, b and d).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.primitives import VectorLogSink

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import drake_imp.sim.diagram as diagram  # noqa: E402
from drake_imp.control.blocks import ismc, task_space_actuator, task_state  # noqa: E402
from drake_imp.sim.scenario import load_experiment  # noqa: E402


def time_loop(s, duration: float, implementation: str = "fast") -> float:
    loop = diagram.build_diagram(s, implementation=implementation)
    sim = Simulator(loop.diagram)
    loop.plant.SetPositions(loop.plant.GetMyMutableContextFromRoot(sim.get_mutable_context()),
                            np.asarray(s.robot.initial_positions))
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(duration)
    return (time.perf_counter() - t0) / duration * 1e3      # us per 1 ms tick


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--duration", type=float, default=2.0)
    p.add_argument("--implementation", choices=("fast", "fused"), default="fast")
    a = p.parse_args(argv)
    s = load_experiment(REPO / "scenarios/paper_fig2_3.yaml").cases["proposed"]
    real = task_state.compute_task_dynamics
    frozen = {}

    def frozen_dynamics(plant, context, frame, rows, state, *args, out=None, **kw):
        if "d" not in frozen:
            frozen["d"] = real(plant, context, frame, rows, state, *args, **kw)
        for name in task_state.TaskDynamics.__slots__:
            setattr(out, name, getattr(frozen["d"], name))
        return out

    zero8, zero4 = np.zeros(16), np.zeros(4)
    stubs = [
        ("actuator -> zero torque", task_space_actuator.TaskSpaceActuator, "_calc_actuation",
         lambda self, c, o: o.SetFromVector(zero8)),
        ("model -> frozen", task_state, "compute_task_dynamics", frozen_dynamics),
        ("task_state -> constant", task_state.TaskSpaceModel, "_calc_task_state",
         lambda self, c, o: o.SetFromVector(zero4)),
        ("ISMC law -> constant", ismc.SlidingModeLaw, "_calc",
         lambda self, c, o: o.SetFromVector(zero4)),
        ("no loggers", diagram, "LogVectorOutput",
         lambda port, builder, publish_period: VectorLogSink(port.size(), publish_period)),
    ]
    if a.implementation == "fused":
        from drake_imp.control.fused import FusedController
        first = {}

        def constant_tick(self, c, o):
            if "tick" not in first:
                real_tick(self, c, o)
                first["tick"] = o.get_value().copy()
            o.SetFromVector(first["tick"])
        real_tick = FusedController._calc
        stubs = [stubs[1], ("tick -> constant", FusedController, "_calc", constant_tick),
                 stubs[-1]]
        sys.path.insert(0, str(REPO / "benchmarks"))
        from floor import time_floor
        for level, label in ((None, "plant alone"), (0, "plant + 1 callback"),
                             (2, "floor (level d)")):
            time_floor(s, level, 0.05)
            us = statistics.median(time_floor(s, level, a.duration)
                                   for _ in range(a.repeats)) * 1e3
            print(f"{label:<26} {us:7.1f} us/tick")
    time_loop(s, 0.05, a.implementation)
    rows = [("full loop", statistics.median(time_loop(s, a.duration, a.implementation)
                                            for _ in range(a.repeats)))]
    print(f"{rows[0][0]:<26} {rows[0][1]:7.1f} us/tick")
    saved = []
    try:
        for label, owner, name, stub in stubs:
            saved.append((owner, name, getattr(owner, name)))
            setattr(owner, name, stub)
            us = statistics.median(time_loop(s, a.duration, a.implementation)
                                   for _ in range(a.repeats))
            print(f"{label:<26} {us:7.1f} us/tick   ({rows[-1][1] - us:+6.1f} us saved)")
            rows.append((label, us))
    finally:
        for owner, name, value in reversed(saved):
            setattr(owner, name, value)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
