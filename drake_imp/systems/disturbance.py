"""Joint-torque disturbance source (enters the plant at ``applied_generalized_force``)."""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, LeafSystem


def sinusoid_torque(t: float, amplitude: np.ndarray, omega: float, phase: float) -> np.ndarray:
    """tau_d = A sin(w t + phi) [N m] at every joint."""
    return amplitude * np.sin(omega * t + phase)


def step_torque(t: float, value: np.ndarray, start: float) -> np.ndarray:
    """tau_d = value for t >= start, else 0 [N m]."""
    return value if t >= start else np.zeros_like(value)


class DisturbanceSource(LeafSystem):
    """Output ``joint_torque`` (n): a sinusoid or a step at every joint."""

    def __init__(self, n: int, kind: str, *, amplitude=0.0, angular_frequency: float = 1.0,
                 phase: float = 0.0, value=0.0, start: float = 0.0):
        super().__init__()
        if kind not in ("sinusoid", "step"):
            raise ValueError(f"unknown disturbance type {kind!r}")
        self._kind = kind
        self._amp = np.broadcast_to(np.asarray(amplitude, dtype=float), (n,)).copy()
        self._w, self._phi = float(angular_frequency), float(phase)
        self._value = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
        self._start = float(start)
        self.DeclareVectorOutputPort("joint_torque", n, self._calc,
                                     prerequisites_of_calc={self.time_ticket()})

    def torque(self, t: float) -> np.ndarray:
        if self._kind == "sinusoid":
            return sinusoid_torque(t, self._amp, self._w, self._phi)
        return step_torque(t, self._value, self._start)

    def _calc(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.torque(context.get_time()))


def make_sine_disturbance(n: int, amplitude, angular_frequency: float, phase: float):
    """A sin(w t + phi) at every joint from Drake's C++ ``Sine`` (output port 0)."""
    from pydrake.systems.primitives import Sine
    amp = np.broadcast_to(np.asarray(amplitude, dtype=float), (n,)).copy()
    return Sine(amp, np.full(n, float(angular_frequency)), np.full(n, float(phase)))
