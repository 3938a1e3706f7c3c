"""The robot's driver as the plant sees it: what happens to a torque command on its way to
the motors, and to the joint state on its way back (libfranka under drake-franka-driver, at
the controller period T).

Torque path: ``DriverTorque`` (control/blocks/driver_model.py, where the controller's own
model of the driver uses it too): libfranka's low-pass, then its rate limit, then the
transport delay, from the zero torque before the first command (the robot's own gravity
compensation, when it has one, is added on the plant side, unfiltered, as libfranka's is).

Measurement path (``DriverSensors``), m_k from the true state at t_k:
    q_m = round((q + n_q) / res) res,   n_q ~ N(0, position_noise^2)     (encoders)
    v_m = v + n_v,                      n_v ~ N(0, velocity_noise^2)     (the driver's estimate)
     or v_m,k = a (q_m,k - q_m,k-1) / T + (1 - a) v_m,k-1                (differentiate: f_c)
    delay       the controller reads m_{k-d_m}; before t = 0 the robot was at rest at x_0.
Before the initialization event has run, the output is m_0 of a robot at rest (a system whose
own initialization event reads it, e.g. the ISMC seating s(0) = 0, sees what it will see at
t = 0, not the default state's zeros: Drake evaluates every initialization event on the
context as it was before any of them).
Noise is drawn per tick from (seed, k): the same seed gives a bitwise equal run.
"""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from drake_imp.control.blocks.driver_model import (  # noqa: F401 - DriverTorque re-exported
    DriverTorque,
    lowpass_coefficient,
)


# --------------------------------------------------------------------------- the math
def quantize(q: np.ndarray, resolution: Optional[float]) -> np.ndarray:
    """Encoder reading: round(q / res) res (q itself without a resolution)."""
    return q if resolution is None else np.round(q / resolution) * resolution


def tick_noise(seed: int, tick: int, n: int, which: int) -> np.ndarray:
    """n standard normal samples for one tick (``which``: 0 position, 1 velocity)."""
    return np.random.default_rng((int(seed), int(tick), int(which))).standard_normal(n)


# --------------------------------------------------------------------------- the system
class DriverSensors(LeafSystem):
    """Input ``plant_state`` [q; v] (2n); output ``measured_state`` [q_m; v_m] (2n), what the
    controller reads. Discrete state [q_m,k-1; v_m,k-1; m_{k-1} ... m_{k-d_m}] and a second
    group [initialized] (0 until the initialization event)."""

    def __init__(self, n: int, period: float, delay: int = 0,
                 encoder_resolution: Optional[float] = None,
                 position_noise: Sequence[float] = (0.0,),
                 velocity_noise: Sequence[float] = (0.0,),
                 differentiate_hz: Optional[float] = None, seed: int = 0):
        super().__init__()
        self.n, self.T, self.d = n, float(period), int(delay)
        self.res = encoder_resolution
        self.sq = np.broadcast_to(np.asarray(position_noise, dtype=float), (n,)).copy()
        self.sv = np.broadcast_to(np.asarray(velocity_noise, dtype=float), (n,)).copy()
        self.a = lowpass_coefficient(self.T, differentiate_hz) if differentiate_hz else None
        self.seed = int(seed)
        self._in = self.DeclareVectorInputPort("plant_state", 2 * n)
        self._state = self.DeclareDiscreteState(2 * n + self.d * 2 * n)
        self._initialized = self.DeclareDiscreteState(1)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(self.T, 0.0, self._update)
        # Before initialization the output reads the input (m_0 at rest), whatever the delay.
        deps = {self._in.ticket(), self.xd_ticket(), self.time_ticket()}
        self.DeclareVectorOutputPort("measured_state", 2 * n, self._calc,
                                     prerequisites_of_calc=deps)

    def _measure(self, context: Context, previous: Optional[np.ndarray]) -> np.ndarray:
        """m_k = [q_m; v_m] from the true state now; ``previous`` [q_m; v_m] of the last tick
        (None at initialization: at rest before t = 0)."""
        n = self.n
        x = self._in.Eval(context)
        k = int(round(context.get_time() / self.T))
        q = x[:n] + self.sq * tick_noise(self.seed, k, n, 0) if self.sq.any() else x[:n]
        qm = quantize(q, self.res)
        if self.a is not None:
            if previous is None:
                vm = np.zeros(n)
            else:
                vm = self.a * (qm - previous[:n]) / self.T + (1.0 - self.a) * previous[n:]
        else:
            v = x[n:]
            vm = v + self.sv * tick_noise(self.seed, k, n, 1) if self.sv.any() else v
        return np.concatenate([qm, vm])

    def _initialize(self, context: Context, out: DiscreteValues) -> None:
        m0 = self._measure(context, None)
        out.set_value(self._state, np.tile(m0, 1 + self.d))
        out.set_value(self._initialized, [1.0])

    def _update(self, context: Context, out: DiscreteValues) -> None:
        x = context.get_discrete_state(self._state).get_value()
        n2 = 2 * self.n
        m = self._measure(context, x[:n2])
        new = np.empty_like(x)
        new[:n2] = m
        if self.d:
            new[n2:2 * n2] = m
            new[2 * n2:] = x[n2:n2 + (self.d - 1) * n2]
        out.set_value(self._state, new)

    def _calc(self, context: Context, output: BasicVector) -> None:
        if context.get_discrete_state(self._initialized).get_value()[0] < 0.5:
            output.SetFromVector(self._measure(context, None))    # m_0, at rest
            return
        x = context.get_discrete_state(self._state).get_value()
        if self.d == 0:
            output.SetFromVector(self._measure(context, x[:2 * self.n]))
        else:
            output.SetFromVector(x[2 * self.n + (self.d - 1) * 2 * self.n:])   # m_{k-d}
