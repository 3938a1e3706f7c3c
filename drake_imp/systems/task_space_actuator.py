"""Task-space actuator: commanded task acceleration u -> joint torques (with null space).

tau = J^T Lambda (u - J'q') + C(q,q') q' + g(q) + N^T tau_0,
tau_0 = A (-Kp sat(q - q_post) - Kd q') - d_hat_q,   sat: clip to +-pi,

every model term from the controller's model (the ``task_dynamics`` input). The posture PD is in
acceleration units (mass-weighted by A), so its discrete-time stability does not depend on the
smallest eigenvalue of A. ``d_hat_q`` is an optional joint-space disturbance observer,
d_hat_q = Q(s) (A q'' + C q' + g - tau), applied only through N^T so that (with an exact model,
J A^-1 N^T = 0) it leaves the task-space response to the task-space DOB and ISMC.
"""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from ..control_math import DiscreteQFilter, operational_space_torque
from .task_state import TaskDynamics


#: The posture error is saturated at this magnitude [rad] (see posture_error).
POSTURE_ERROR_LIMIT = np.pi


def posture_error(q: np.ndarray, q_post: np.ndarray) -> np.ndarray:
    """q - q_post saturated at +-pi: continuous (no flip, unlike wrapping to (-pi, pi], which
    reverses the restoring torque of a joint pushed past pi and makes it spin a full turn), and
    a link that has been spun k turns by a disturbance is not pulled back with k turns' force."""
    return np.clip(q - q_post, -POSTURE_ERROR_LIMIT, POSTURE_ERROR_LIMIT)


class TaskSpaceActuator(LeafSystem):
    """Inputs ``task_dynamics`` (abstract TaskDynamics) and ``u_command`` (m) [m/s^2];
    output ``joint_torque`` (n) [N m]. Direct feedthrough: the torque at a controller tick uses
    the state sampled at that tick (zero-order hold comes from the plant / a ZeroOrderHold).

    With a joint DOB the discrete state holds [xi (r n), v_prev (n), p_prev (n), A_prev (n^2)],
    p_prev = bias_prev - tau_prev, updated every ``period``; the disturbance measured over the
    last period is A_prev (v - v_prev)/T + p_prev (exact for Drake's discrete plant).
    """

    def __init__(self, n: int, m: int, *, posture: Optional[Sequence[float]],
                 stiffness: float = 0.0, damping: float = 0.0, period: float = 0.001,
                 dob_time_constant: Optional[float] = None, dob_order: int = 2):
        super().__init__()
        self.n, self.m, self.T = n, m, float(period)
        self._posture = None if posture is None else np.asarray(posture, dtype=float)
        self._kp, self._kd = float(stiffness), float(damping)
        self._dyn = self.DeclareAbstractInputPort("task_dynamics",
                                                  AbstractValue.Make(TaskDynamics()))
        self._u = self.DeclareVectorInputPort("u_command", m)
        self._q: Optional[DiscreteQFilter] = None
        prereq = {self._dyn.ticket(), self._u.ticket()}
        if dob_time_constant is not None:
            self._q = DiscreteQFilter.design(dob_time_constant, dob_order, period)
            r = self._q.order
            self._nx = r * n
            self._state = self.DeclareDiscreteState(self._nx + 2 * n + n * n)
            self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
            prereq.add(self.xd_ticket())
        self._out = self.DeclareVectorOutputPort("joint_torque", n, self._calc,
                                                 prerequisites_of_calc=prereq)
        if self._q is not None:
            self._dhat = self.DeclareVectorOutputPort(
                "joint_disturbance_estimate", n, self._calc_dhat,
                prerequisites_of_calc={self._dyn.ticket(), self.xd_ticket()})

    # ---- joint DOB
    def _split(self, x: np.ndarray):
        n, nx = self.n, self._nx
        xi = x[:nx].reshape(self._q.order, n)
        return xi, x[nx:nx + n], x[nx + n:nx + 2 * n], x[nx + 2 * n:].reshape(n, n)

    def _filter(self, context: Context, d: TaskDynamics) -> np.ndarray:
        xi, v_prev, p_prev, A_prev = self._split(context.get_discrete_state(0).get_value())
        w = A_prev @ (d.v - v_prev) / self.T + p_prev
        return self._q.step(xi, w)

    def _calc_dhat(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._filter(context, self._dyn.Eval(context))[-1])

    def _initialize(self, context: Context, discrete_state: DiscreteValues) -> None:
        d: TaskDynamics = self._dyn.Eval(context)
        x = np.zeros(self._nx + 2 * self.n + self.n * self.n)
        x[self._nx:self._nx + self.n] = d.v
        x[self._nx + 2 * self.n:] = d.M.ravel()
        discrete_state.set_value(0, x)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        d: TaskDynamics = self._dyn.Eval(context)
        tau = self._out.Eval(context)
        xi = self._filter(context, d)
        discrete_state.set_value(0, np.concatenate(
            [xi.ravel(), d.v, d.bias - tau, d.M.ravel()]))

    # ---- torque
    def _calc(self, context: Context, output: BasicVector) -> None:
        d: TaskDynamics = self._dyn.Eval(context)
        u = self._u.Eval(context)
        tau0 = None
        if self._posture is not None:
            tau0 = d.M @ (-self._kp * posture_error(d.q, self._posture) - self._kd * d.v)
            if self._q is not None:
                tau0 = tau0 - self._filter(context, d)[-1]
        output.SetFromVector(operational_space_torque(d.J, d.terms, u, d.Jdot_v, d.bias, tau0))
