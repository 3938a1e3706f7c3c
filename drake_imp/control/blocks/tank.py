"""An energy tank between the impedance gains asked for and the ones the law uses
(Ferraguti, Secchi and Fantuzzi, ICRA 2013; docs/variable_impedance.md).

Storage of the decoupled law (unit mass, per task axis): V = 1/2 e'^T e' + 1/2 e^T K e.
At tick k, with e_k, e'_k and the gains asked for K*_k, B_k:
    dE = 1/2 e^T (K*_k - K_k-1) e                        the energy the change adds
    K_k = K_k-1 + a (K*_k - K_k-1),  a = 1, or (level - min) / dE when dE > level - min
    level_k+1 = min(max, level_k - a dE + r T e'^T B_k e')  (a softer K gives energy back;
                                                 a fraction r of the dissipation refills)
so that the energy a schedule injects never exceeds what the tank held plus what the damping
dissipated: V + level is non-increasing but for the discretisation, and V stays below V(0) +
the tank's initial energy.
"""
from __future__ import annotations

from typing import Tuple

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from drake_imp.control import stages as st


def tank_step(level: float, K_prev: np.ndarray, K_req: np.ndarray, B: np.ndarray,
              e: np.ndarray, edot: np.ndarray, period: float, lo: float, hi: float,
              refill: float = 1.0) -> Tuple[np.ndarray, float, float]:
    """(K_k, the energy the change added a dE [J/kg], the next level) of one tick (above;
    stages.tank_step)."""
    return st.tank_step(float(level), K_prev, K_req, B, e, edot, float(period), float(lo),
                        float(hi), float(refill))


def storage(K: np.ndarray, e: np.ndarray, edot: np.ndarray) -> float:
    """V = 1/2 e'^T e' + 1/2 e^T K e [J/kg] (stages.storage)."""
    return st.storage(K, e, edot)


class EnergyTank(LeafSystem):
    """Inputs ``requested_gains`` (2m: [K*; B]) and ``error_state`` (2m: [e; e']); outputs
    ``impedance_gains`` (2m: [K; B], what the law and the ISMC use this tick) and ``tank``
    (3: the level before this tick's change, the energy it added, the storage V with the new
    K) [J/kg]. Discrete state [level; K_k-1 (m)]; K_-1 is the stiffness asked for at t = 0
    (no change at the first tick)."""

    def __init__(self, m: int, period: float, initial: float, maximum: float,
                 minimum: float = 0.0, refill: float = 1.0, frame=None):
        super().__init__()
        self.m, self.T, self.refill = m, float(period), float(refill)
        # Gains per axis of ``frame`` V (None: the task axes): the energies take V^T e.
        self.frame = None if frame is None else np.asarray(frame, dtype=float)
        self.lo, self.hi = float(minimum), float(maximum)
        self._req = self.DeclareVectorInputPort("requested_gains", 2 * m)
        self._e = self.DeclareVectorInputPort("error_state", 2 * m)
        self._state = self.DeclareDiscreteState(np.concatenate([[float(initial)],
                                                                np.zeros(m)]))
        self._started = self.DeclareDiscreteState(1)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(self.T, 0.0, self._update)
        deps = {self._req.ticket(), self._e.ticket(), self.xd_ticket()}
        self.DeclareVectorOutputPort("impedance_gains", 2 * m, self._calc_gains,
                                     prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("tank", 3, self._calc_tank, prerequisites_of_calc=deps)

    def _step(self, context: Context):
        m = self.m
        x = context.get_discrete_state(self._state).get_value()
        req = self._req.Eval(context)
        ez = self._e.Eval(context)
        if self.frame is not None:
            ez = np.concatenate([st.mat_t_vec(self.frame, ez[:m]),
                                 st.mat_t_vec(self.frame, ez[m:])])
        K_prev = x[1:] if context.get_discrete_state(self._started).get_value()[0] > 0.5 \
            else req[:m]
        K, added, nxt = tank_step(x[0], K_prev, req[:m], req[m:], ez[:m], ez[m:], self.T,
                                  self.lo, self.hi, self.refill)
        return x[0], K, req[m:], added, nxt, storage(K, ez[:m], ez[m:])

    def _calc_gains(self, context: Context, output: BasicVector) -> None:
        _, K, B, _, _, _ = self._step(context)
        output.SetFromVector(np.concatenate([K, B]))

    def _calc_tank(self, context: Context, output: BasicVector) -> None:
        level, _, _, added, _, V = self._step(context)
        output.SetFromVector([level, added, V])

    def _initialize(self, context: Context, out: DiscreteValues) -> None:
        x = context.get_discrete_state(self._state).get_value().copy()
        x[1:] = self._req.Eval(context)[:self.m]
        out.set_value(self._state, x)
        out.set_value(self._started, [1.0])

    def _update(self, context: Context, out: DiscreteValues) -> None:
        _, K, _, _, nxt, _ = self._step(context)
        out.set_value(self._state, np.concatenate([[nxt], K]))
