"""Put RobustImpedanceController into a diagram of your own.

Your MultibodyPlant (here the paper's 8-link arm, parsed by hand), the controller with a
config written in Python, a Drake PiecewisePolynomial as the task-space reference (through a
TrajectorySource, which outputs [x_d; x_d'; x_d'']), Drake's own VectorLogSink, and a joint
disturbance on the plant's applied_generalized_force that the controller never sees.

    .venv/bin/python examples/embed_in_your_diagram.py
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, System
from pydrake.systems.primitives import LogVectorOutput, Sine
from pydrake.trajectories import PiecewisePolynomial

from drake_imp import (
    ControllerConfig,
    DobConfig,
    IsmcConfig,
    NullspaceConfig,
    RobustImpedanceController,
    trajectory_reference,
)

URDF = Path(__file__).resolve().parent.parent / "models" / "planar_8link.urdf"
#: The paper's initial configuration: a regular octagon below the base (end effector at 0, 0).
Q0 = np.array([-7 * np.pi / 8] + [np.pi / 4] * 7)


def python_config() -> ControllerConfig:
    """The proposed controller (DOB + boundary-layer ISMC + null-space joint DOB)."""
    return ControllerConfig(
        period=0.001, task_axes=["x", "y"],
        nullspace=NullspaceConfig(stiffness=100.0, damping=20.0, dob_time_constant=0.005),
        dob=DobConfig(time_constant=0.005), ismc=IsmcConfig(d_max=92.0, boundary_layer=0.1))


def spline_reference(duration: float = 3.0) -> System:
    """A smooth move of the hand: (0, 0) -> (0.3, -0.2) m, cubic with zero end velocities."""
    times = [0.0, 0.5, 0.5 + duration / 2, duration]
    knots = np.array([[0.0, 0.0, 0.15, 0.3], [0.0, 0.0, -0.1, -0.2]])
    traj = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        times, knots, np.zeros(2), np.zeros(2))
    return trajectory_reference(traj)


def build(reference: Optional[System] = None, config: Optional[ControllerConfig] = None,
          disturbance_amplitude: float = 200.0):
    """The closed loop: returns (diagram, plant, controller, logs by name)."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.001,
                                                      use_sampled_output_ports=False), builder)
    Parser(plant).AddModels(str(URDF))
    plant.mutable_gravity_field().set_gravity_vector([0.0, -9.81, 0.0])   # the arm's plane
    plant.Finalize()
    config = config or python_config()
    # The controller's model: here the same (finalized) plant; the controller only reads its
    # default parameters through a context of its own.
    controller = builder.AddSystem(RobustImpedanceController(
        plant, config, end_effector_frame="ee", initial_positions=Q0))
    reference = builder.AddSystem(reference or spline_reference())
    builder.Connect(plant.get_state_output_port(), controller.GetInputPort("estimated_state"))
    builder.Connect(reference.get_output_port(), controller.GetInputPort("reference"))
    # A discrete plant stepping at the controller period holds the torque (zero-order hold).
    # "actuation" is in the plant's actuator order (u = B^+ tau); "generalized_force" is the
    # same torque in velocity order, for velocity-indexed inputs and for logging.
    builder.Connect(controller.GetOutputPort("actuation"), plant.get_actuation_input_port())
    n = plant.num_velocities()
    disturbance = builder.AddSystem(Sine(np.full(n, disturbance_amplitude), np.ones(n),
                                         np.zeros(n)))
    builder.Connect(disturbance.get_output_port(0),
                    plant.get_applied_generalized_force_input_port())
    logs = {name: LogVectorOutput(port, builder, publish_period=config.period) for name, port in (
        ("task_state", controller.GetOutputPort("task_state")),
        ("reference", reference.get_output_port()),
        ("disturbance_estimate", controller.GetOutputPort("disturbance_estimate")),
        ("generalized_force", controller.GetOutputPort("generalized_force")))}
    return builder.Build(), plant, controller, logs


def simulate(duration: float = 3.0, **kw):
    """Run the loop; returns (t, x, x_d, logs' data by name)."""
    diagram, plant, controller, logs = build(**kw)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), Q0)
    simulator.AdvanceTo(duration)
    data = {name: log.FindLog(context).data().T for name, log in logs.items()}
    t = logs["task_state"].FindLog(context).sample_times()
    m = controller.m
    return t, data["task_state"][:, :m], data["reference"][:, :m], data


def main() -> None:
    t, x, xd, data = simulate()
    err = np.linalg.norm(x - xd, axis=1)
    print(f"{len(t)} samples over {t[-1]:.2f} s; 200 sin t N m at every joint")
    print(f"max tracking error {err.max() * 1e3:.3f} mm, final {err[-1] * 1e3:.4f} mm")
    print(f"max |d_hat| {np.abs(data['disturbance_estimate']).max():.1f} m/s^2")


if __name__ == "__main__":
    main()
