"""Where the floor is: the cost of the model quantities alone, from Python, per control tick.

    python benchmarks/floor.py [scenario.yaml [case]]     (default: the paper's 8-link arm)

Times the scenario's simulated plant (same plant config and contact geometry, zero
disturbance) stepped
  (a) alone with zero torque,
  (b) with one Python LeafSystem that only copies zero torque (one Python callback per tick),
  (c) with one Python LeafSystem that evaluates the controller model's A(q), C(q,v)v + g(q), J,
      J'v and x -- the inputs any task-space controller needs -- and outputs gravity
      compensation,
  (d) as (c) plus Lambda/Jbar and an operational-space torque: a task PD with the scenario's
      K, B, and the posture PD projected into the null space.
No observers, no loggers, nothing of drake_imp's controller: written here with direct pydrake
calls and the leanest numpy (C v - g from one inverse dynamics with the force elements,
pydrake.math.inv, ndarray.dot, row slices), so that the floor does not move
when the code under test gets faster or slower. A lower bound for any Python implementation
of the paper's controller on pydrake; ``benchmarks/bench_closed_loop.py`` times the loop
against level (d) in the same run.
"""
from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.math import inv
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces_
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from drake_imp.control.config import nullspace_gains, per_item  # noqa: E402
from drake_imp.sim.diagram import contact_setup  # noqa: E402
from drake_imp.sim.robot import add_simulated_plant, make_model_plant  # noqa: E402
from drake_imp.sim.scenario import load_experiment  # noqa: E402
from drake_imp.sim.schema import robot_description  # noqa: E402

LEVELS = {None: "plant alone", 0: "+ 1 Python callback", 1: "+ model quantities",
          2: "+ Lambda, OSC torque"}
#: Rows of the task axes in a spatial vector [w; v] and in a position 3-vector.
SPATIAL = {"rx": 0, "ry": 1, "rz": 2, "x": 3, "y": 4, "z": 5}
LINEAR = {"x": 0, "y": 1, "z": 2}


class FloorController(LeafSystem):
    """The floor's one LeafSystem: input ``plant_state`` [q; v], output ``joint_torque``."""

    def __init__(self, s, level: int):
        super().__init__()
        self.level = level
        self.plant = p = make_model_plant(robot_description(s.robot))
        self.ctx = p.CreateDefaultContext()
        n = self.n = p.num_velocities()
        axes = s.controller.task_axes
        self.spatial = any(a in ("rx", "ry", "rz") for a in axes)
        rows = [(SPATIAL if self.spatial else LINEAR)[a] for a in axes]
        # A slice when contiguous: fancy indexing costs microseconds per call.
        self.rows = slice(rows[0], rows[-1] + 1) if rows == list(
            range(rows[0], rows[-1] + 1)) else np.array(rows)
        self.rot = [i for i, a in enumerate(axes) if a in ("rx", "ry", "rz")]
        self.frame = p.GetFrameByName(s.robot.end_effector_frame)
        self.W, self.o, self.kV = p.world_frame(), np.zeros(3), JacobianWrtVariable.kV
        q0 = np.asarray(s.robot.initial_positions, dtype=float)
        p.SetPositions(self.ctx, q0)
        X0 = p.CalcRelativeTransform(self.ctx, self.W, self.frame)
        self.p0 = np.concatenate([np.zeros(3), X0.translation()]) if self.spatial else \
            X0.translation()
        self.R0T = X0.rotation().matrix().T
        m = len(axes)
        self.K = per_item(s.controller.impedance.stiffness, m)
        self.B = per_item(s.controller.impedance.damping, m)
        ns = s.controller.nullspace
        self.kp, self.kd = (np.zeros(n), np.zeros(n)) if ns is None else \
            nullspace_gains(ns, p.CalcMassMatrix(self.ctx))
        self.q0 = q0
        self.state = self.DeclareVectorInputPort("plant_state", 2 * n)
        self.DeclareVectorOutputPort("joint_torque", n, self.calc,
                                     prerequisites_of_calc={self.state.ticket()})
        self.zero = np.zeros(n)
        self.forces = MultibodyForces_[float](p)
        for i in p.GetJointIndices():                               # C v - g only
            j = p.get_joint(i)
            if j.num_velocities() > 0:
                j.SetDampingVector(self.ctx, np.zeros(j.num_velocities()))

    def calc(self, context, out):
        s = self.state.Eval(context)
        if self.level == 0:
            out.SetFromVector(self.zero)
            return
        p, c, f, W, o, kV = self.plant, self.ctx, self.frame, self.W, self.o, self.kV
        p.SetPositionsAndVelocities(c, s)
        M = p.CalcMassMatrix(c)
        p.CalcForceElementsContribution(c, self.forces)            # gravity (no damping here)
        bias = p.CalcInverseDynamics(c, self.zero, self.forces)    # C v - g
        if self.spatial:
            X = p.CalcRelativeTransform(c, W, f)
            J = p.CalcJacobianSpatialVelocity(c, kV, f, o, W, W)[self.rows]
            a = p.CalcBiasSpatialAcceleration(c, kV, f, o, W, W)
            Jdv = np.concatenate((a.rotational(), a.translational()))[self.rows]
            pose = np.concatenate((self.o, X.translation())) - self.p0
            E = X.rotation().matrix().dot(self.R0T)            # small-angle orientation error
            pose[:3] = 0.5 * (E[2, 1] - E[1, 2]), 0.5 * (E[0, 2] - E[2, 0]), \
                0.5 * (E[1, 0] - E[0, 1])
            e = pose[self.rows]
        else:
            x = p.CalcPointsPositions(c, f, o, W)[:, 0]
            J = p.CalcJacobianTranslationalVelocity(c, kV, f, o, W, W)[self.rows]
            Jdv = p.CalcBiasTranslationalAcceleration(c, kV, f, o, W, W)[self.rows, 0]
            e = (x - self.p0)[self.rows]
        if self.level == 1:
            out.SetFromVector(bias)
            return
        n = self.n
        q, v = s[:n], s[n:]
        X = inv(M).dot(J.T)                                   # A^-1 J^T
        Lam = inv(J.dot(X))                                   # (J A^-1 J^T)^-1
        u = -self.K * e - self.B * J.dot(v)                   # task PD toward x(q0)
        tau0 = -self.kp * (q - self.q0) - self.kd * v         # posture PD
        # tau = J^T Lambda (u - J'v) + C v + g + N^T tau0, N^T tau0 = tau0 - J^T Lambda X^T tau0
        out.SetFromVector(J.T.dot(Lam.dot(u - Jdv - X.T.dot(tau0))) + bias + tau0)


def floor_diagram(s, level):
    """The scenario's plant (its config and contact geometry) driven by level ``level``."""
    b = DiagramBuilder()
    plant, _, _ = add_simulated_plant(b, robot_description(s.robot), s.plant_config,
                                      before_finalize=contact_setup(s))
    if level is None:
        src = b.AddSystem(ConstantVectorSource(np.zeros(plant.num_actuators())))
    else:
        src = b.AddSystem(FloorController(s, level))
        b.Connect(plant.get_state_output_port(), src.get_input_port())
    b.Connect(src.get_output_port(), plant.get_actuation_input_port())
    return b.Build(), plant


def time_floor(s, level, duration: float = 2.0) -> float:
    """Wall seconds per simulated second of ``floor_diagram(s, level)``."""
    diagram, plant = floor_diagram(s, level)
    sim = Simulator(diagram)
    plant.SetPositions(plant.GetMyMutableContextFromRoot(sim.get_mutable_context()),
                       np.asarray(s.robot.initial_positions))
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(duration)
    return (time.perf_counter() - t0) / duration


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    path = Path(argv[0]) if argv else REPO / "scenarios/paper_fig2_3.yaml"
    exp = load_experiment(path)
    s = exp.cases[argv[1]] if len(argv) > 1 else next(iter(exp.cases.values()))
    ticks = 1.0 / s.controller.period
    time_floor(s, 2, 0.1)
    base = None
    print(f"floor of {path.name} ({s.name}), median of 5 runs of 2 s")
    for level, label in LEVELS.items():
        t = statistics.median(time_floor(s, level) for _ in range(5))
        base = base or t
        print(f"{label:<24} {t / ticks * 1e6:7.1f} us/tick   {t / base:5.2f}x plant")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
