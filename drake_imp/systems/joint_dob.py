"""Joint-space disturbance observer for the null space (PAPER.md, "Null space").

d_hat_q = Q(s) (A q'' + C q' + g - tau) [N m], Q(s) = 1/(tau_Q s + 1)^r discretised exactly
(ZOH) at the controller period T. The disturbance measured over the last period is
    w[k] = A[k-1] (q'[k] - q'[k-1]) / T + (C q' + g)[k-1] - tau[k-1]
         = (A[k-1] / T) q'[k] - c[k-1],   c[k-1] = A[k-1] q'[k-1] / T - (C q' + g - tau)[k-1],
which is exact for Drake's discrete plant (semi-implicit Euler, dynamics at the step start).
The actuator applies -N^T d_hat_q, i.e. only in the null space of the task.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from ..control_math import DiscreteQFilter
from .task_state import TaskDynamics


class JointDisturbanceObserver(LeafSystem):
    """Inputs ``task_dynamics`` (abstract TaskDynamics: A, C q' + g, q') and ``joint_torque``
    (n) [N m, the commanded torque]; output ``joint_disturbance_estimate`` (n) [N m].

    Discrete state [xi (r n), A_prev / T (n^2), c (n)] with c = A_prev q'_prev / T - (C q' + g -
    tau)[k-1], so that w[k] = (A_prev / T) q'[k] - c; updated every ``period``. The output
    depends on the state and the current task_dynamics only, not on joint_torque (no algebraic
    loop through tau).
    """

    def __init__(self, n: int, time_constant: float, order: int = 2, period: float = 0.001):
        super().__init__()
        self.n, self.T = n, float(period)
        self.q_filter = DiscreteQFilter.design(time_constant, order, period)
        self._nx = order * n
        self._dyn = self.DeclareAbstractInputPort("task_dynamics",
                                                  AbstractValue.Make(TaskDynamics()))
        self._tau = self.DeclareVectorInputPort("joint_torque", n)
        self.DeclareDiscreteState(self._nx + n * n + n)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("joint_disturbance_estimate", n, self._calc,
                                     prerequisites_of_calc={self._dyn.ticket(),
                                                            self.xd_ticket()})

    def _measure(self, x: np.ndarray, d: TaskDynamics):
        """(xi, w): the filter state and the disturbance torque measured over the last step."""
        n, nx = self.n, self._nx
        w = x[nx:nx + n * n].reshape(n, n) @ d.v - x[nx + n * n:]
        return x[:nx].reshape(self.q_filter.order, n), w

    def _calc(self, context: Context, output: BasicVector) -> None:
        xi, w = self._measure(context.get_discrete_state(0).get_value(), self._dyn.Eval(context))
        q = self.q_filter
        output.SetFromVector(q.Phi[-1] @ xi + q.Gamma[-1] * w)     # last row of the step

    def _memory(self, d: TaskDynamics, tau: np.ndarray) -> np.ndarray:
        A_over_T = d.M / self.T
        return np.concatenate([A_over_T.ravel(), A_over_T @ d.v - (d.bias - tau)])

    def _initialize(self, context: Context, discrete_state: DiscreteValues) -> None:
        d: TaskDynamics = self._dyn.Eval(context)
        # c = A v0 / T makes w[0] = 0: no acceleration seen yet.
        discrete_state.set_value(0, np.concatenate(
            [np.zeros(self._nx), (d.M / self.T).ravel(), d.M @ d.v / self.T]))

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        d: TaskDynamics = self._dyn.Eval(context)
        xi, w = self._measure(context.get_discrete_state(0).get_value(), d)
        discrete_state.set_value(0, np.concatenate(
            [self.q_filter.step(xi, w).ravel(), self._memory(d, self._tau.Eval(context))]))
