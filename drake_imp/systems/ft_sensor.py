"""Force/torque sensor at the tool: the external wrench the robot feels, held per period.

At each controller tick t_(k-1) the sensor reads the plant's contact results (the discrete
step from t_(k-1) to t_k, given the torque applied over it) and any *measured* wrench (a push
on the handle, behind the sensor) and holds them as its output over [t_(k-1), t_k]'s end: the
value seen at t_k is the force applied over the last period. Being state, the output has no
feedthrough, which breaks the loop actuation -> contact -> controller.

Convention: F_ext is the wrench the environment applies *to the robot*, in world axes, about
the end-effector point, [moment; force] (N m, N); ``external_wrench`` picks the task axes
(rx, ry, rz -> moment rows, x, y, z -> force rows). Optional Gaussian noise (reproducible:
sample k is a function of (seed, k)) and a first-order low-pass (time constant tau).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

#: Rows of the task axes in a [moment; force] 6-vector.
WRENCH_ROW = {"rx": 0, "ry": 1, "rz": 2, "x": 3, "y": 4, "z": 5}


def contact_wrench_on_robot(contact_results: ContactResults, tool_body, p_WE: np.ndarray):
    """(wrench [moment; force] on the tool body about p_WE in world axes, max penetration)."""
    w = np.zeros(6)
    depth = 0.0
    for i in range(contact_results.num_point_pair_contacts()):
        info = contact_results.point_pair_contact_info(i)
        f_on_B = np.asarray(info.contact_force())          # force on body B
        if info.bodyB_index() == tool_body:
            f = f_on_B
        elif info.bodyA_index() == tool_body:
            f = -f_on_B
        else:
            continue
        r = np.asarray(info.contact_point()) - p_WE
        w[:3] += np.cross(r, f)
        w[3:] += f
        depth = max(depth, info.point_pair().depth)
    return w, depth


class ForceTorqueSensor(LeafSystem):
    """Inputs ``contact_results`` (abstract, the plant's), ``body_poses`` (abstract, the
    plant's) and, optionally, ``measured_wrench`` (6). Outputs ``external_wrench`` (m, task
    axes), ``wrench`` (6, [moment; force] world, about the end-effector point, before noise
    and filter) and ``penetration`` (1, m)."""

    def __init__(self, plant, end_effector_frame: str, task_axes: Sequence[str],
                 period: float = 0.001, measured_wrench: bool = False, noise_std=0.0,
                 seed: int = 0, time_constant: float = 0.0):
        super().__init__()
        frame = plant.GetFrameByName(end_effector_frame)
        self._body = frame.body().index()
        self._X_BE = frame.GetFixedPoseInBodyFrame()
        self._rows = [WRENCH_ROW[a] for a in task_axes]
        m = self.m = len(task_axes)
        self.T = float(period)
        self._std = np.broadcast_to(np.asarray(noise_std, dtype=float), (m,)).copy()
        self._seed = int(seed)
        self._alpha = 1.0 if time_constant <= 0 else 1.0 - math.exp(-period / time_constant)
        self._contacts = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults()))
        from pydrake.math import RigidTransform
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()]))
        self._measured = (self.DeclareVectorInputPort("measured_wrench", 6) if measured_wrench
                          else None)
        # State: [filtered task wrench (m); raw wrench (6); penetration (1); tick count (1)].
        self.DeclareDiscreteState(m + 8)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        deps = {self.xd_ticket()}
        self.DeclareVectorOutputPort("external_wrench", m, self._calc_task,
                                     prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("wrench", 6, self._calc_wrench, prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("penetration", 1, self._calc_depth,
                                     prerequisites_of_calc=deps)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        x = context.get_discrete_state(0).get_value()
        m = self.m
        X_WB = self._poses.Eval(context)[int(self._body)]
        p_WE = (X_WB @ self._X_BE).translation()
        w, depth = contact_wrench_on_robot(self._contacts.Eval(context), self._body, p_WE)
        if self._measured is not None:
            w = w + self._measured.Eval(context)
        k = int(x[m + 7])
        reading = w[self._rows]
        if np.any(self._std):
            reading = reading + self._std * np.random.default_rng(
                [self._seed, k]).standard_normal(m)
        filtered = reading if self._alpha == 1.0 else x[:m] + self._alpha * (reading - x[:m])
        discrete_state.set_value(0, np.concatenate([filtered, w, [depth, k + 1]]))

    def _calc_task(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(0).get_value()[:self.m])

    def _calc_wrench(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(0).get_value()[self.m:self.m + 6])

    def _calc_depth(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(0).get_value()[self.m + 6:self.m + 7])
