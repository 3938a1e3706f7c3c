"""A scenario's parts, for use outside the runner (e.g. against another simulator):

    exp = drake_imp.load_experiment("scenarios/panda_circle.yaml")
    s = exp.cases["proposed"]
    plant = drake_imp.load_robot(s)          # the model plant: locked joints, welded base
    controller = drake_imp.make_controller(s)
    reference = drake_imp.make_reference(s)

Each is a Drake object built exactly as ``drake-imp run`` builds it.
"""
from __future__ import annotations

from typing import Optional

import numpy as np
from pydrake.math import RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import System

from drake_imp.control.blocks.task_state import ROTATION_AXES
from drake_imp.control.controller import RobustImpedanceController
from drake_imp.sim.reference import MinimumJerkReference, lissajous_reference, setpoint_reference
from drake_imp.sim.robot import make_model_plant
from drake_imp.sim.schema import Scenario, broadcast, robot_description


def load_robot(s: Scenario) -> MultibodyPlant:
    """The scenario's robot as a finalized continuous MultibodyPlant (no geometry): the URDF
    as published, its floating root welded at ``base_pose``, ``locked_joints`` welded,
    actuators added, URDF effort limits removed. Its default parameters are the *true* robot
    (no model errors, no plant-only payload)."""
    return make_model_plant(robot_description(s.robot))


def make_reference(s: Scenario, m: int = None, fast: bool = True) -> System:
    """The scenario's reference source (output [x_d; x_d'; x_d''], 3m). Linear axes take the
    position reference (lists one per linear axis); rotation axes the orientation reference
    as rotation vectors r_d = axis amplitude sin(w t) (R_d = exp(r_d) R(rpy))."""
    r = s.reference
    axes = s.controller.task_axes
    m = len(axes) if m is None else m
    linear = [a for a in axes if a not in ROTATION_AXES]
    if r.type == "minimum_jerk":
        if len(linear) != m:
            raise ValueError("reference.type minimum_jerk: position axes only")
        return MinimumJerkReference(broadcast(r.start, m), broadcast(r.goal, m), r.start_time,
                                    r.end_time)
    if len(linear) == m:                    # position-only: as before
        if r.type == "setpoint":
            return setpoint_reference(broadcast(r.position, m), fast)
        return lissajous_reference(broadcast(r.amplitude, m),
                                   broadcast(r.angular_frequency, m),
                                   broadcast(r.phase, m), broadcast(r.center, m), fast,
                                   start_from_rest=r.start_from_rest)
    k = len(linear)
    if r.type == "setpoint":
        lin = (np.zeros(k), np.zeros(k), np.zeros(k), broadcast(r.position, k))
    else:
        lin = (broadcast(r.amplitude, k), broadcast(r.angular_frequency, k),
               broadcast(r.phase, k), broadcast(r.center, k))
    o = r.orientation
    unit = np.asarray(o.axis, dtype=float) / np.linalg.norm(o.axis)
    params = np.zeros((4, m))               # amplitude, angular frequency, phase, center
    for i, a in enumerate(axes):
        if a in ROTATION_AXES:
            params[:, i] = [o.amplitude * unit[ROTATION_AXES.index(a)], o.angular_frequency,
                            0.0, 0.0]
        else:
            j = linear.index(a)
            params[:, i] = [lin[0][j], lin[1][j], lin[2][j], lin[3][j]]
    return lissajous_reference(*params, fast=fast,
                               start_from_rest=getattr(r, "start_from_rest", 0.0))


def make_controller(s: Scenario, implementation: Optional[str] = None,
                    live: bool = False) -> RobustImpedanceController:
    """The scenario's controller, on its own model plant parsed from the robot's URDF
    (``implementation`` None: the scenario's ``controller.implementation``, else "fast")."""
    model = make_model_plant(robot_description(s.robot))
    rpy = s.reference.orientation.rpy
    return RobustImpedanceController(
        model, s.controller, end_effector_frame=s.robot.end_effector_frame,
        initial_positions=s.robot.initial_positions,
        initial_velocities=s.robot.initial_velocities,
        orientation_base=None if rpy is None else RollPitchYaw(rpy).ToRotationMatrix(),
        implementation=implementation, live=live)


def make_gain_source(s: Scenario) -> Optional[System]:
    """The source of the controller's ``impedance_gains`` input [K; B] (2m) for a variable
    impedance: the schedule's (GainScheduleSource), or the fixed gains for ``gains_input``
    alone; None when the gains are fixed."""
    from pydrake.systems.primitives import ConstantVectorSource

    from drake_imp.sim.systems.gain_schedule import GainScheduleSource
    imp, m = s.controller.impedance, len(s.controller.task_axes)
    if not imp.variable:
        return None
    from drake_imp.control.config import impedance_axes
    axes = impedance_axes(imp, s.controller.task_axes)      # per axis of the frame
    K, B = axes.K, axes.B
    if imp.schedule is not None:
        return GainScheduleSource(imp.schedule, m, s.controller.period, B)
    return ConstantVectorSource(np.concatenate([K, B]))
