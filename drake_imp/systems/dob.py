"""Task-space disturbance observer on the nominal plant x'' = u + d (paper Eqs. 10-13).

d_hat = Q(s) (x'' - u_applied), Q(s) = 1/(tau s + 1)^r, discretised exactly (ZOH) at the
controller period T. The acceleration over the last period comes from the measured task
velocity, a[k] = (x'[k] - x'[k-1]) / T - u[k-1], so only one derivative is taken and it is exact
for a discrete plant. Units: m/s^2.
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from ..control_math import DiscreteQFilter


class DisturbanceObserver(LeafSystem):
    """Inputs ``task_velocity`` (m) [m/s] and ``u_applied`` (m) [m/s^2, the total command,
    -d_hat included]; output ``disturbance_estimate`` (m) [m/s^2].

    Discrete state [xi (r m), v_prev (m), u_prev (m)], updated every ``period``. The output is
    computed from that state and the *current* task velocity, so it uses the acceleration up
    to the present tick; it does not depend on ``u_applied`` (no algebraic loop through
    u = ... - d_hat).
    """

    def __init__(self, m: int, time_constant: float, order: int = 2, period: float = 0.001):
        super().__init__()
        if order < 2:
            raise ValueError("the DOB needs a Q filter of relative degree >= 2")
        self.m, self.T = m, float(period)
        self.q_filter = DiscreteQFilter.design(time_constant, order, period)
        self._nx = order * m
        self._v = self.DeclareVectorInputPort("task_velocity", m)
        self._u = self.DeclareVectorInputPort("u_applied", m)
        self.DeclareDiscreteState(self._nx + 2 * m)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("disturbance_estimate", m, self._calc,
                                     prerequisites_of_calc={self._v.ticket(), self.xd_ticket()})

    def _filtered(self, context: Context) -> np.ndarray:
        x = context.get_discrete_state(0).get_value()
        m, nx = self.m, self._nx
        xi = x[:nx].reshape(self.q_filter.order, m)
        a = (self._v.Eval(context) - x[nx:nx + m]) / self.T - x[nx + m:]
        return self.q_filter.step(xi, a)

    def _calc(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._filtered(context)[-1])

    def _initialize(self, context: Context, discrete_state: DiscreteValues) -> None:
        x = np.zeros(self._nx + 2 * self.m)
        x[self._nx:self._nx + self.m] = self._v.Eval(context)
        discrete_state.set_value(0, x)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        xi = self._filtered(context)
        discrete_state.set_value(0, np.concatenate(
            [xi.ravel(), self._v.Eval(context), self._u.Eval(context)]))
