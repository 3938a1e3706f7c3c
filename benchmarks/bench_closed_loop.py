"""Closed loop vs its floor vs the plant alone: wall time per simulated second and ratios.

    python benchmarks/bench_closed_loop.py [--duration 2] [--repeats 5] [--links 4 8 16 32]
                                           [--panda | --no-panda] [--contact | --no-contact]

In one process: for each arm (the paper's 8-link arm, generated planar arms of 4, 16 and 32
links, the Panda with its 6-D task of scenarios/panda_circle.yaml, and the paper's arm in
contact with the wall of scenarios/contact_wall.yaml), time
  (a) the proposed controller (DOB + ISMC + null-space DOB, 500 sin t at every joint, 1 ms
      discrete plant, 1 kHz control, loggers as in a normal run),
  (b) the floor (benchmarks/floor.py, level d: one Python LeafSystem evaluating the model
      quantities, Lambda and an operational-space torque, nothing else) on the same plant,
  (c) the same plant stepped alone with zero torque,
for the same simulated duration, interleaved; repeat and quote medians. ``loop/floor`` is the
ratio the speed issue targets. Writes benchmarks/results.json (not committed).
"""
from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from floor import time_floor  # noqa: E402

from drake_imp.sim.diagram import build_diagram, contact_setup  # noqa: E402
from drake_imp.sim.models import octagon_configuration, planar_arm_urdf  # noqa: E402
from drake_imp.sim.robot import (
    add_simulated_plant,  # noqa: E402
    example_robot_data_root,  # noqa: E402
)
from drake_imp.sim.scenario import load_experiment  # noqa: E402
from drake_imp.sim.schema import robot_description  # noqa: E402


def panda_scenario():
    return load_experiment(REPO / "scenarios/panda_circle.yaml").cases["proposed"]


def contact_scenario():
    """The force-aware proposed case on the wall (tool in contact from ~1 s on)."""
    return load_experiment(REPO / "scenarios/contact_wall.yaml").cases["proposed_aware_dist"]


def scenario_for(links: int, tmp: Path):
    exp = load_experiment(REPO / "scenarios/paper_fig2_3.yaml")
    s = exp.cases["proposed"]
    if links != 8:
        urdf = tmp / f"planar_{links}link.urdf"
        # Same total reach (8 m) and mass (8 kg) as the paper's arm.
        urdf.write_text(planar_arm_urdf([8.0 / links] * links, [8.0 / links] * links))
        s.robot.urdf = str(urdf)
        s.robot.initial_positions = [float(v) for v in octagon_configuration(links)]
        s.controller.nullspace.posture = None
        # Link inertia scales as m L^2 ~ (8/n)^3: scale the disturbance (same per-link angular
        # acceleration as 500 N m on the 1 m, 1 kg links) and the joint-torque posture gains
        # (same Kd T / A_min, the stability criterion of docs/paper.md).
        scale = (8.0 / links) ** 3
        s.disturbance[0].amplitude = [500.0 * scale]
        s.controller.nullspace.stiffness = [v * scale for v in s.controller.nullspace.stiffness]
        s.controller.nullspace.damping = [v * scale for v in s.controller.nullspace.damping]
    return s


def started_loop(s, implementation: str = "fast"):
    """The scenario's closed loop in a Simulator, at q0, initialized (no simulator config:
    the default integrator, as the floor's)."""
    loop = build_diagram(s, implementation=implementation)
    sim = Simulator(loop.diagram)
    ctx = sim.get_mutable_context()
    loop.plant.SetPositions(loop.plant.GetMyMutableContextFromRoot(ctx),
                            np.asarray(s.robot.initial_positions))
    sim.Initialize()
    return sim


def time_closed_loop(s, duration: float, implementation: str = "fast") -> float:
    sim = started_loop(s, implementation)
    t0 = time.perf_counter()
    sim.AdvanceTo(duration)
    return (time.perf_counter() - t0) / duration


def time_plant_alone(s, duration: float) -> float:
    b = DiagramBuilder()
    plant, _, _ = add_simulated_plant(b, robot_description(s.robot), s.plant_config,
                                      before_finalize=contact_setup(s))   # same contact
    zero = b.AddSystem(ConstantVectorSource(np.zeros(plant.num_actuators())))
    b.Connect(zero.get_output_port(), plant.get_actuation_input_port())
    sim = Simulator(b.Build())
    ctx = sim.get_mutable_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx),
                       np.asarray(s.robot.initial_positions))
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(duration)
    return (time.perf_counter() - t0) / duration


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=2.0, help="simulated seconds per run")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--links", type=int, nargs="+", default=[8, 4, 16, 32])
    p.add_argument("--panda", action=argparse.BooleanOptionalAction, default=True,
                   help="add the Panda 6-D row (needs example-robot-data)")
    p.add_argument("--contact", action=argparse.BooleanOptionalAction, default=True,
                   help="add the contact row (paper arm pushing on the wall of "
                        "scenarios/contact_wall.yaml; plant alone with the same contact)")
    p.add_argument("--json", default=str(REPO / "benchmarks" / "results.json"))
    a = p.parse_args(argv)
    rows = []
    print(f"closed loop (proposed, 500 sin t) vs plant alone, {a.duration:g} s simulated, "
          f"median of {a.repeats}")
    print(f"{'arm':>9} {'plant [s/s]':>12} {'floor [s/s]':>12} {'loop [s/s]':>11} "
          f"{'loop/floor':>11} {'loop/plant':>11} {'floor/plant':>12} {'ctrl [us/tick]':>15} "
          f"{'realtime x':>11} {'fused/floor':>12}")
    with tempfile.TemporaryDirectory() as tmp:
        arms = [(f"{k} links", k) for k in a.links]
        if a.panda and example_robot_data_root() is not None:
            arms.append(("panda 6-D", "panda"))
        if a.contact:
            arms.append(("8 contact", "contact"))
        for label, links in arms:
            s = {"panda": panda_scenario, "contact": contact_scenario}.get(
                links, lambda: scenario_for(links, Path(tmp)))()
            ticks = a.duration / s.controller.period
            time_closed_loop(s, 0.05)                    # warm up (imports, first calls)
            time_floor(s, 2, 0.05)
            from drake_imp.control.fused import scenario_unsupported
            fusable = not scenario_unsupported(s)
            plant, floor, closed, fused = [], [], [], []
            for _ in range(a.repeats):                   # interleaved: same machine state
                plant.append(time_plant_alone(s, a.duration))
                floor.append(time_floor(s, 2, a.duration))
                closed.append(time_closed_loop(s, a.duration))
                if fusable:
                    fused.append(time_closed_loop(s, a.duration, "fused"))
            mp, mf, mc = (statistics.median(v) for v in (plant, floor, closed))
            mu = statistics.median(fused) if fused else None
            row = {"arm": label, "plant_s_per_s": mp, "floor_s_per_s": mf, "closed_s_per_s": mc,
                   "loop_over_floor": mc / mf, "ratio": mc / mp, "floor_over_plant": mf / mp,
                   "controller_us_per_tick": (mc - mp) * a.duration / ticks * 1e6,
                   "realtime_factor": 1.0 / mc,
                   "fused_s_per_s": mu, "fused_over_floor": None if mu is None else mu / mf,
                   "plant_runs": plant, "floor_runs": floor, "closed_runs": closed,
                   "fused_runs": fused}
            rows.append(row)
            print(f"{label:>9} {mp:12.4f} {mf:12.4f} {mc:11.4f} {mc / mf:11.2f} {mc / mp:11.2f} "
                  f"{mf / mp:12.2f} {row['controller_us_per_tick']:15.1f} {1.0 / mc:11.1f} "
                  f"{'-' if mu is None else f'{mu / mf:.2f}':>12}")
    out = {"machine": platform.platform(), "python": platform.python_version(),
           "duration_s": a.duration, "repeats": a.repeats, "rows": rows}
    Path(a.json).write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
