"""Task-space PD impedance law (paper Eq. 6): u_nom = x_d'' - B e' - K e."""
from __future__ import annotations

from typing import Optional

import numpy as np
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from drake_imp.control.control_math import impedance_command


class ImpedanceLaw(LeafSystem):
    """Inputs ``task_state`` (2m: x, x') and ``reference`` (3m: x_d, x_d', x_d'');
    output ``u_nominal`` (m) [m/s^2]. K [1/s^2] and B [1/s] are per-axis vectors, along the
    columns of ``frame`` V (m x m orthonormal; None: the task axes)."""

    def __init__(self, stiffness, damping, gains_input: bool = False, frame=None):
        super().__init__()
        self.K = np.asarray(stiffness, dtype=float)
        self.B = np.asarray(damping, dtype=float)
        self.frame = None if frame is None else np.asarray(frame, dtype=float)
        m = self.m = len(self.K)
        self._state = self.DeclareVectorInputPort("task_state", 2 * m)
        self._ref = self.DeclareVectorInputPort("reference", 3 * m)
        # Live gains: input ``impedance_gains`` (2m: [K; B]) replaces the fixed ones.
        self._gains = (self.DeclareVectorInputPort("impedance_gains", 2 * m) if gains_input
                       else None)
        self.DeclareVectorOutputPort("u_nominal", m, self._calc)

    def _calc(self, context: Context, output: BasicVector) -> None:
        m = self.m
        xs = self._state.Eval(context)
        r = self._ref.Eval(context)
        K, B = self.K, self.B
        if self._gains is not None:
            g = self._gains.Eval(context)
            K, B = g[:m], g[m:]
        output.SetFromVector(impedance_command(xs[:m], xs[m:], r[:m], r[m:2 * m], r[2 * m:],
                                               K, B, self.frame))


def gains_problem(gains: np.ndarray, m: int) -> Optional[str]:
    """Why [K; B] (2m) cannot be used (non-finite, negative), or None."""
    if not np.all(np.isfinite(gains)):
        return "not finite"
    if np.any(gains[:m] < 0.0):
        return f"negative stiffness K = {gains[:m].tolist()}"
    if np.any(gains[m:] < 0.0):
        return f"negative damping B = {gains[m:].tolist()}"
    return None


class GainGuard(LeafSystem):
    """Input ``impedance_gains`` (2m: [K; B], from a schedule, a policy, a panel); output
    ``gains`` (2m): the input when it can be used, else the last gains that could (a gain
    that is not finite or negative), said once on stderr. Discrete state: the last good
    gains (2m), the configured ones before the first tick."""

    def __init__(self, stiffness, damping, period: float):
        super().__init__()
        K = np.asarray(stiffness, dtype=float)
        m = self.m = len(K)
        self._in = self.DeclareVectorInputPort("impedance_gains", 2 * m)
        self._state = self.DeclareDiscreteState(np.concatenate(
            [K, np.broadcast_to(np.asarray(damping, dtype=float), (m,))]))
        self.DeclarePeriodicDiscreteUpdateEvent(float(period), 0.0, self._update)
        self.DeclareVectorOutputPort("gains", 2 * m, self._calc,
                                     prerequisites_of_calc={self._in.ticket(),
                                                            self.xd_ticket()})
        self._said = False

    def _choose(self, context: Context):
        g = self._in.Eval(context)
        x = context.get_discrete_state(self._state).get_value()
        why = gains_problem(g, self.m)
        return (g, x, None) if why is None else (x, x, why)

    def _calc(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._choose(context)[0])

    def _update(self, context: Context, out) -> None:
        g, x, why = self._choose(context)
        if why is not None and not self._said:
            import sys
            self._said = True
            print(f"drake-imp: warning: impedance_gains at t = {context.get_time():.3f} s "
                  f"refused ({why}); the last good gains are kept (said once)",
                  file=sys.stderr)
        out.set_value(self._state, g)
