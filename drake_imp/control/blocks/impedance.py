"""Task-space PD impedance law (paper Eq. 6): u_nom = x_d'' - B e' - K e."""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from drake_imp.control.control_math import impedance_command


class ImpedanceLaw(LeafSystem):
    """Inputs ``task_state`` (2m: x, x') and ``reference`` (3m: x_d, x_d', x_d'');
    output ``u_nominal`` (m) [m/s^2]. K [1/s^2] and B [1/s] are per-axis vectors."""

    def __init__(self, stiffness, damping, gains_input: bool = False):
        super().__init__()
        self.K = np.asarray(stiffness, dtype=float)
        self.B = np.asarray(damping, dtype=float)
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
                                               K, B))
