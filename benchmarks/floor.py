"""Where the floor is: the cost of the model quantities alone, from Python, per 1 ms tick.

    python benchmarks/floor.py

Times the 8-link plant (1 ms, discrete) stepped (a) alone with zero torque, (b) with one Python
LeafSystem that only copies zero torque (the cost of one Python callback per tick), (c) with one
Python LeafSystem that evaluates the controller model's M(q), C(q,v)v + g(q), J, J'v and x --
the inputs any task-space controller needs -- and outputs gravity compensation, (d) as (c) plus
Lambda/Jbar and the operational-space torque. No observers, no loggers: a lower bound for any
Python implementation of the paper's controller on pydrake.
"""
from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from drake_imp.control_math import operational_space_acceleration  # noqa: E402
from drake_imp.robot import add_simulated_plant, make_controller_model  # noqa: E402
from drake_imp.systems.task_state import compute_task_dynamics  # noqa: E402

URDF = REPO / "models/planar_8link.urdf"
Q0 = np.array([-7 * np.pi / 8] + [np.pi / 4] * 7)


class Probe(LeafSystem):
    def __init__(self, level: int):
        super().__init__()
        self.level = level
        self.plant, self.ctx = make_controller_model(URDF, [0, -9.81, 0])
        self.frame = self.plant.GetFrameByName("ee")
        self.inp = self.DeclareVectorInputPort("plant_state", 16)
        self.DeclareVectorOutputPort("joint_torque", 8, self.calc)
        self.zero = np.zeros(8)

    def calc(self, context, out):
        x = self.inp.Eval(context)
        if self.level == 0:
            out.SetFromVector(self.zero)
            return
        d = compute_task_dynamics(self.plant, self.ctx, self.frame, [0, 1], x)
        if self.level == 1:
            out.SetFromVector(d.bias)
            return
        qdd = operational_space_acceleration(d.terms, np.zeros(2), d.Jdot_v,
                                             -400.0 * (d.q - Q0) - 40.0 * d.v)
        out.SetFromVector(d.M @ qdd + d.bias)


def run(level, duration=2.0) -> float:
    b = DiagramBuilder()
    cfg = MultibodyPlantConfig(time_step=0.001, use_sampled_output_ports=False)
    plant, _, _ = add_simulated_plant(b, URDF, cfg, gravity=[0, -9.81, 0])
    if level is None:
        src = b.AddSystem(ConstantVectorSource(np.zeros(8)))
    else:
        src = b.AddSystem(Probe(level))
        b.Connect(plant.get_state_output_port(), src.get_input_port())
    b.Connect(src.get_output_port(), plant.get_actuation_input_port())
    sim = Simulator(b.Build())
    plant.SetPositions(plant.GetMyMutableContextFromRoot(sim.get_mutable_context()), Q0)
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(duration)
    return (time.perf_counter() - t0) / duration * 1e3   # us per 1 ms step


def main() -> int:
    labels = {None: "plant alone", 0: "+ 1 Python callback", 1: "+ model quantities",
              2: "+ Lambda, OSC torque"}
    run(2, 0.1)
    base = None
    for level, label in labels.items():
        us = statistics.median(run(level) for _ in range(5))
        base = base or us
        print(f"{label:<24} {us:7.1f} us/step   {us / base:5.2f}x plant")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
