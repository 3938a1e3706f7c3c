"""The robot driver's torque path, the controller side of it too (robot.driver on the plant,
controller.driver_model in the controller): libfranka's order, per joint, at the period T,
c_k the command computed from the state measured at t_k:
    filter      y_k = a c_k + (1 - a) y_{k-1},   a = T / (T + 1 / (2 pi f_c))   (lowpassFilter)
    rate limit  r_k = r_{k-1} + clip(y_k - r_{k-1}, -L T, +L T)                  (limitRate)
    delay       the torque that acts over [t_k, t_{k+1}) is r_{k-d}
Before the first command the driver applied zero torque: y_{-1} = r_{-1} = 0, so what acts
ramps up from zero within the rate limit, and is zero while k < d.
"""
from __future__ import annotations

import math
from typing import Optional, Sequence, Tuple

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem


# --------------------------------------------------------------------------- the math
def lowpass_coefficient(period: float, cutoff_hz: Optional[float]) -> float:
    """a of libfranka's first-order low-pass y = a u + (1 - a) y_prev (1 = no filter)."""
    if cutoff_hz is None:
        return 1.0
    return period / (period + 1.0 / (2.0 * math.pi * cutoff_hz))


def filter_and_limit(command: np.ndarray, y_prev: np.ndarray, r_prev: np.ndarray, a: float,
                     max_step: Optional[np.ndarray]) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(y_k, r_k, limited) of one tick: the filtered command, the rate-limited one, and where
    the rate limit acted (1.0) [N m]. ``max_step`` = L T per joint, None = no limit."""
    y = command if a == 1.0 else a * command + (1.0 - a) * y_prev
    if max_step is None:
        return y, y, np.zeros_like(y)
    step = np.clip(y - r_prev, -max_step, max_step)
    # Flagged where the limit changed the command beyond round-off (a low-pass of a signal
    # already within the limit can exceed L T by an ulp).
    limited = (np.abs(y - r_prev) > max_step * (1.0 + 1e-9)).astype(float)
    return y, r_prev + step, limited


def driver_step(x: np.ndarray, command: np.ndarray, n: int, delay: int, a: float,
                max_step: Optional[np.ndarray]):
    """One tick of the torque path on DriverTorque's state x = [y; r; r_(k-1) ... r_(k-d)]:
    (the torque that acts now, where the rate limit acted, the next state)."""
    y, r, limited = filter_and_limit(command, x[:n], x[n:2 * n], a, max_step)
    new = np.empty_like(x)
    new[:n], new[n:2 * n] = y, r
    if delay:                                            # shift: newest first
        new[2 * n:3 * n] = r
        new[3 * n:] = x[2 * n:(1 + delay) * n]
    return (r if delay == 0 else x[(1 + delay) * n:]), limited, new


class DriverTorque(LeafSystem):
    """Input ``command`` (n) [N m, velocity order]; outputs ``applied`` (n), the torque that
    acts, and ``rate_limited`` (n), 1 where the rate limit changed this tick's command.
    Discrete state [y; r; r_{k-1} ... r_{k-d}] (zero before the first command), updated
    every ``period``."""

    def __init__(self, n: int, period: float, delay: int = 0,
                 cutoff_hz: Optional[float] = None,
                 rate_limit: Optional[Sequence[float]] = None):
        super().__init__()
        self.n, self.T, self.d = n, float(period), int(delay)
        self.a = lowpass_coefficient(self.T, cutoff_hz)
        self.max_step = None if rate_limit is None else \
            np.broadcast_to(np.asarray(rate_limit, dtype=float), (n,)) * self.T
        self._cmd = self.DeclareVectorInputPort("command", n)
        self._state = self.DeclareDiscreteState((2 + self.d) * n)
        self.DeclarePeriodicDiscreteUpdateEvent(self.T, 0.0, self._update)
        applied_deps = {self._cmd.ticket(), self.xd_ticket()} if self.d == 0 else \
            {self.xd_ticket()}
        self.DeclareVectorOutputPort("applied", n, self._calc_applied,
                                     prerequisites_of_calc=applied_deps)
        self.DeclareVectorOutputPort("rate_limited", n, self._calc_limited,
                                     prerequisites_of_calc={self._cmd.ticket(),
                                                            self.xd_ticket()})

    def _step(self, context: Context):
        x = context.get_discrete_state(self._state).get_value()
        n = self.n
        c = self._cmd.Eval(context)
        return (*filter_and_limit(c, x[:n], x[n:2 * n], self.a, self.max_step), x)

    def _update(self, context: Context, out: DiscreteValues) -> None:
        x = context.get_discrete_state(self._state).get_value()
        out.set_value(self._state, driver_step(x, self._cmd.Eval(context), self.n, self.d,
                                               self.a, self.max_step)[2])

    def _calc_applied(self, context: Context, output: BasicVector) -> None:
        if self.d == 0:
            output.SetFromVector(self._step(context)[1])
        else:
            x = context.get_discrete_state(self._state).get_value()
            output.SetFromVector(x[(1 + self.d) * self.n:])            # r_{k-d}

    def _calc_limited(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._step(context)[2])
