"""Joint-space disturbance observer for the null space (PAPER.md, "Null space").

d_hat_q = Q(s) (A q'' + C q' + g - tau) [N m], Q(s) = 1/(tau_Q s + 1)^r discretised exactly
(ZOH) at the controller period T. The disturbance measured over the last period is
    w[k] = A[k-1] (q'[k] - q'[k-1]) / T + (C q' + g)[k-1] - tau[k-1],
which is exact for Drake's discrete plant (semi-implicit Euler, dynamics at the step start).
The actuator applies -N^T d_hat_q, i.e. only in the null space of the task.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (BasicVector, Context, DiscreteValues, LeafSystem,
                                       ValueProducer)

from ..control_math import DiscreteQFilter
from .task_state import TaskDynamics


class JointDisturbanceObserver(LeafSystem):
    """Inputs ``task_dynamics`` (abstract TaskDynamics: A, C q' + g, q') and ``joint_torque``
    (n) [N m, the commanded torque]; output ``joint_disturbance_estimate`` (n) [N m].

    Discrete state [xi (r n), v_prev (n), p_prev (n), A_prev (n^2)] with p_prev = (C q' + g -
    tau)[k-1], updated every ``period``. The output depends on the state and the current
    task_dynamics only, not on joint_torque (no algebraic loop through tau).
    """

    def __init__(self, n: int, time_constant: float, order: int = 2, period: float = 0.001):
        super().__init__()
        self.n, self.T = n, float(period)
        self.q_filter = DiscreteQFilter.design(time_constant, order, period)
        self._nx = order * n
        self._dyn = self.DeclareAbstractInputPort("task_dynamics",
                                                  AbstractValue.Make(TaskDynamics()))
        self._tau = self.DeclareVectorInputPort("joint_torque", n)
        self.DeclareDiscreteState(self._nx + 2 * n + n * n)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        # xi after this tick's measurement: used by the output and by the update, computed once.
        self._xi = self.DeclareCacheEntry(
            description="filter_state_after_measurement",
            value_producer=ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(0)),
                                         calc=self._calc_xi),
            prerequisites_of_calc={self._dyn.ticket(), self.xd_ticket()})
        self.DeclareVectorOutputPort("joint_disturbance_estimate", n, self._calc,
                                     prerequisites_of_calc={self._xi.ticket()})

    def _calc_xi(self, context: Context, value: AbstractValue) -> None:
        value.set_value(self._filtered(context, self._dyn.Eval(context)))

    def _filtered(self, context: Context, d: TaskDynamics) -> np.ndarray:
        x = context.get_discrete_state(0).get_value()
        n, nx = self.n, self._nx
        A_prev = x[nx + 2 * n:].reshape(n, n)
        w = A_prev @ ((d.v - x[nx:nx + n]) / self.T) + x[nx + n:nx + 2 * n]
        return self.q_filter.step(x[:nx].reshape(self.q_filter.order, n), w)

    def _calc(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._xi.Eval(context)[-1])

    def _initialize(self, context: Context, discrete_state: DiscreteValues) -> None:
        d: TaskDynamics = self._dyn.Eval(context)
        n, nx = self.n, self._nx
        x = np.zeros(nx + 2 * n + n * n)
        x[nx:nx + n] = d.v                      # no acceleration seen yet: w[0] = 0
        x[nx + 2 * n:] = d.M.ravel()
        discrete_state.set_value(0, x)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        d: TaskDynamics = self._dyn.Eval(context)
        xi = self._xi.Eval(context)
        discrete_state.set_value(0, np.concatenate(
            [xi.ravel(), d.v, d.bias - self._tau.Eval(context), d.M.ravel()]))
