"""Task-space reference x_d(t), x_d'(t), x_d''(t): Lissajous curve or fixed setpoint."""
from __future__ import annotations

from typing import Tuple

import numpy as np
from pydrake.systems.framework import BasicVector, Context, LeafSystem


def lissajous(t: float, amplitude: np.ndarray, omega: np.ndarray, phase: np.ndarray,
              center: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x_d = c + A sin(w t + phi), with its first and second time derivatives [m, m/s, m/s^2]."""
    arg = omega * t + phase
    s, c = np.sin(arg), np.cos(arg)
    return center + amplitude * s, amplitude * omega * c, -amplitude * omega ** 2 * s


class ReferenceTrajectory(LeafSystem):
    """Output ``reference`` (3m) = [x_d; x_d'; x_d''] at the context time.

    A setpoint is a Lissajous curve with zero amplitude centred at the setpoint.
    """

    def __init__(self, amplitude, angular_frequency, phase, center):
        super().__init__()
        self._A = np.asarray(amplitude, dtype=float)
        self._w = np.asarray(angular_frequency, dtype=float)
        self._phi = np.asarray(phase, dtype=float)
        self._c = np.asarray(center, dtype=float)
        self.m = len(self._c)
        self.DeclareVectorOutputPort("reference", 3 * self.m, self._calc,
                                     prerequisites_of_calc={self.time_ticket()})

    @classmethod
    def setpoint(cls, position) -> "ReferenceTrajectory":
        p = np.asarray(position, dtype=float)
        z = np.zeros_like(p)
        return cls(z, z, z, p)

    def _calc(self, context: Context, output: BasicVector) -> None:
        xd, vd, ad = lissajous(context.get_time(), self._A, self._w, self._phi, self._c)
        output.SetFromVector(np.concatenate([xd, vd, ad]))
