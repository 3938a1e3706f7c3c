"""Drive RobustImpedanceController by hand, the way a robot driver's loop would.

The controller lives in a diagram of its own (controller + reference source) with its
``estimated_state`` input exported; the robot is "elsewhere" (here a separately simulated
3-link arm standing in for the hardware). Every period T:

    1. read the robot's state  [q; v]  at t_k and feed it to the controller;
    2. evaluate actuation (actuator order) and send it to the robot, which holds it for T;
    3. advance the controller's Simulator to t_k + T (its DOB / ISMC states update at t_k).

    .venv/bin/python examples/hardware_loop.py
"""
from __future__ import annotations

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from drake_imp import (
    ControllerConfig,
    DobConfig,
    IsmcConfig,
    RobustImpedanceController,
    setpoint_reference,
)
from drake_imp.sim.models import octagon_configuration, planar_arm_urdf

LENGTHS, MASSES = [0.5, 0.4, 0.3], [2.0, 1.5, 1.0]


def arm_plant(time_step: float, builder=None):
    """The generated 3-link arm (a discrete plant for the 'hardware', continuous for the
    controller's model)."""
    urdf = planar_arm_urdf(LENGTHS, MASSES, name="arm3")
    if builder is None:
        plant = MultibodyPlant(time_step)
    else:
        plant, _ = AddMultibodyPlant(MultibodyPlantConfig(
            time_step=time_step, use_sampled_output_ports=False), builder)
    Parser(plant).AddModelsFromString(urdf, "urdf")
    plant.mutable_gravity_field().set_gravity_vector([0.0, -9.81, 0.0])
    plant.Finalize()
    return plant


class FakeRobot:
    """Stands in for the hardware: a discrete plant that holds the last torque for T."""

    def __init__(self, q0: np.ndarray, period: float, disturbance: float):
        builder = DiagramBuilder()
        self.plant = arm_plant(period, builder)
        builder.ExportInput(self.plant.get_actuation_input_port(), "torque")
        diagram = builder.Build()
        self.simulator = Simulator(diagram)
        self.context = self.simulator.get_mutable_context()
        self.plant_context = self.plant.GetMyMutableContextFromRoot(self.context)
        self.plant.SetPositions(self.plant_context, q0)
        self.disturbance = disturbance
        self._torque = diagram.get_input_port(0)

    def state(self) -> np.ndarray:
        return self.plant.GetPositionsAndVelocities(self.plant_context).copy()

    def send(self, tau: np.ndarray, t_next: float) -> None:
        self._torque.FixValue(self.context, tau)
        n = self.plant.num_velocities()
        tau_d = self.disturbance * np.sin(self.context.get_time()) * np.ones(n)
        self.plant.get_applied_generalized_force_input_port().FixValue(self.plant_context,
                                                                        tau_d)
        self.simulator.AdvanceTo(t_next)


def run(duration: float = 2.0, goal=(0.3, -0.6), disturbance: float = 5.0,
        config: ControllerConfig | None = None):
    """Returns (t, x, robot states) of the hand-stepped loop."""
    config = config or ControllerConfig(dob=DobConfig(0.005), ismc=IsmcConfig(20.0, 0.05))
    q0 = octagon_configuration(len(LENGTHS))
    T = config.period
    builder = DiagramBuilder()
    controller = builder.AddSystem(RobustImpedanceController(
        arm_plant(0.0), config, end_effector_frame="ee", initial_positions=q0))
    reference = builder.AddSystem(setpoint_reference(goal))
    builder.Connect(reference.get_output_port(), controller.GetInputPort("reference"))
    builder.ExportInput(controller.GetInputPort("estimated_state"), "estimated_state")
    builder.ExportOutput(controller.GetOutputPort("actuation"), "actuation")
    builder.ExportOutput(controller.GetOutputPort("task_state"), "task_state")
    brain = builder.Build()

    robot = FakeRobot(q0, T, disturbance)
    sim = Simulator(brain)
    ctx = sim.get_mutable_context()
    state_in = brain.GetInputPort("estimated_state")
    state_in.FixValue(ctx, robot.state())
    sim.Initialize()                  # ISMC: z(0) = -e_z(0) from the state just read
    steps = int(round(duration / T))
    t, x, states = [], [], []
    for k in range(steps + 1):
        state = robot.state()
        state_in.FixValue(ctx, state)                       # 1. measure
        tau = brain.GetOutputPort("actuation").Eval(ctx)     # 2. command
        t.append(ctx.get_time())
        x.append(brain.GetOutputPort("task_state").Eval(ctx)[:controller.m].copy())
        states.append(state)
        if k == steps:
            break
        robot.send(tau, (k + 1) * T)
        sim.AdvanceTo((k + 1) * T)                          # 3. controller state update
    return np.array(t), np.array(x), np.array(states)


def main() -> None:
    t, x, _ = run()
    err = np.linalg.norm(x - np.array([0.3, -0.6]), axis=1)
    print(f"hand-stepped loop, {len(t)} ticks of 1 ms: error {err[0] * 1e3:.1f} mm at t = 0, "
          f"{err[-1] * 1e3:.4f} mm at t = {t[-1]:.1f} s (5 sin t N m at every joint)")


if __name__ == "__main__":
    main()
