"""Actuator limits in the controller: clip the torque, tell the robust parts what was applied.

tau = clip(tau_raw, -tau_max, tau_max). For anti-windup the DOBs must compare the measured
motion with what the *applied* torque commands, not with u:
    q''_applied = A^-1 (tau - C q' - g),   u_applied = J q''_applied + J' q'
(with tau = tau_raw these equal q''_cmd and u exactly, up to round-off).
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from drake_imp.control import stages as st
from drake_imp.control.blocks.task_state import TaskDynamics


class TorqueLimiter(LeafSystem):
    """Input ``joint_torque_raw`` (n) [N m]. Outputs ``joint_torque`` (n, clipped to
    +-``limits``), ``saturation`` (n: 1 where clipped, else 0) and ``saturated`` (1: 1 when any
    joint is clipped). Stateless, direct feedthrough."""

    def __init__(self, limits):
        super().__init__()
        self.limits = np.asarray(limits, dtype=float)
        n = len(self.limits)
        self._raw = self.DeclareVectorInputPort("joint_torque_raw", n)
        self.DeclareVectorOutputPort("joint_torque", n, self._calc_tau)
        self.DeclareVectorOutputPort("saturation", n, self._calc_flags)
        self.DeclareVectorOutputPort("saturated", 1, self._calc_any)

    def _calc_tau(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(np.clip(self._raw.Eval(context), -self.limits, self.limits))

    def _flags(self, context: Context) -> np.ndarray:
        return (np.abs(self._raw.Eval(context)) > self.limits).astype(float)

    def _calc_flags(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._flags(context))

    def _calc_any(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector([float(self._flags(context).any())])


class AppliedAcceleration(LeafSystem):
    """Inputs ``task_dynamics`` (abstract) and ``joint_torque`` (n, the applied torque).
    Outputs ``joint_acceleration_applied`` (n) [rad/s^2] = A^-1 (tau - C q' - g) and
    ``task_acceleration_applied`` (m) [m/s^2 or rad/s^2] = J q''_applied + J' q' (the DOBs'
    command inputs under anti-windup)."""

    def __init__(self, n: int, m: int):
        super().__init__()
        self._dyn = self.DeclareAbstractInputPort("task_dynamics",
                                                  AbstractValue.Make(TaskDynamics()))
        self._tau = self.DeclareVectorInputPort("joint_torque", n)
        self._qdd = self.DeclareVectorOutputPort("joint_acceleration_applied", n,
                                                 self._calc_qdd)
        self.DeclareVectorOutputPort("task_acceleration_applied", m, self._calc_u)

    def _calc_qdd(self, context: Context, output: BasicVector) -> None:
        d: TaskDynamics = self._dyn.Eval(context)
        output.SetFromVector(d.solve_mass(self._tau.Eval(context) - d.bias))

    def _calc_u(self, context: Context, output: BasicVector) -> None:
        d: TaskDynamics = self._dyn.Eval(context)
        output.SetFromVector(st.mat_vec(d.J, self._qdd.Eval(context)) + d.Jdot_v)
