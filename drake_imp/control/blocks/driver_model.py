"""The robot driver's torque path, the controller side of it too (robot.driver on the plant,
controller.driver_model in the controller): libfranka's order, per joint, at the period T,
c_k the command computed from the state measured at t_k:
    filter      y_k = a c_k + (1 - a) y_{k-1},   a = T / (T + 1 / (2 pi f_c))   (lowpassFilter)
    rate limit  r_k = r_{k-1} + clip(y_k - r_{k-1}, -L T, +L T)                  (limitRate)
    delay       the torque that acts over [t_k, t_{k+1}) is r_{k-d}
or, with the ``franky`` form (``rate_limiter: franky``: franky's SimpleTorqueMotion, whose
``max_delta_tau`` = L T clips the command against the torque the robot was last sent, the
filtered one, before libfranka's low-pass; measured on franky-sim, docs/franka.md):
    step limit  c'_k = clip(c_k, y_{k-1} - L T, y_{k-1} + L T)
    filter      y_k = a c'_k + (1 - a) y_{k-1},  r_k = y_k   (tau_J_d moves <= a L T a cycle)
Before the first command the driver applied zero torque: y_{-1} = r_{-1} = 0, so what acts
ramps up from zero within the rate limit, and is zero while k < d.
"""
from __future__ import annotations

import math
from typing import Optional, Sequence, Tuple

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from drake_imp.control import stages as st


# --------------------------------------------------------------------------- the math
def lowpass_coefficient(period: float, cutoff_hz: Optional[float]) -> float:
    """a of libfranka's first-order low-pass y = a u + (1 - a) y_prev (1 = no filter)."""
    if cutoff_hz is None:
        return 1.0
    return period / (period + 1.0 / (2.0 * math.pi * cutoff_hz))


def own_step_limit(command: np.ndarray, y_prev: np.ndarray, u_prev: np.ndarray,
                   max_step: np.ndarray) -> np.ndarray:
    """The controller's own limit on franky's path (limit_command): the command within
    max_step of the last filtered torque (franky's step limit then passes it) and of the
    previous command (its rate within L). Never empty: |u_prev - y_prev| <= (1 - a) L T.
    (stages.own_step_limit, which also flags where it acted.)"""
    return st.own_step_limit(command, y_prev, u_prev, max_step)[0]


def own_limited(command: np.ndarray, clipped: np.ndarray, max_step: np.ndarray) -> np.ndarray:
    """1.0 where the controller's own limit changed the command (beyond round-off)."""
    return (np.abs(clipped - command) > max_step * 1e-9).astype(float)


def filter_and_limit(command: np.ndarray, y_prev: np.ndarray, r_prev: np.ndarray, a: float,
                     max_step: Optional[np.ndarray], franky: bool = False
                     ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(y_k, r_k, limited) of one tick: the filtered command, the rate-limited one, and where
    the rate limit acted (1.0) [N m]. ``max_step`` = L T per joint, None = no limit;
    ``franky``: franky's step limit before the filter (module docstring), r_k = y_k.
    (stages.filter_and_limit.)"""
    limit = max_step is not None
    return st.filter_and_limit(np.asarray(command, dtype=float), y_prev, r_prev, float(a),
                               max_step if limit else y_prev, limit, bool(franky))


def driver_step(x: np.ndarray, command: np.ndarray, n: int, delay: int, a: float,
                max_step: Optional[np.ndarray], franky: bool = False):
    """One tick of the torque path on DriverTorque's state x = [y; r; r_(k-1) ... r_(k-d)]:
    (the torque that acts now, where the rate limit acted, the next state).
    (stages.driver_step.)"""
    limit = max_step is not None
    return st.driver_step(x, np.asarray(command, dtype=float), int(n), int(delay), float(a),
                          max_step if limit else x[:n], limit, bool(franky))


def hold_steps(x: np.ndarray, command: Optional[np.ndarray], ticks: int, n: int, delay: int,
               a: float, max_step: Optional[np.ndarray], franky: bool = False) -> np.ndarray:
    """DriverTorque's state after ``ticks`` periods from ``x`` with ``command`` held at its
    input (a gap in which the driver got no new command); None: its filtered torque x[:n]
    held (a driver that filters on the client, as libfranka, steps only on a new command:
    the filter stands, the delay line fills with it)."""
    held = x[:n].copy() if command is None else command
    for _ in range(ticks):
        x = driver_step(x, held, n, delay, a, max_step, franky)[2]
    return x


class DriverTorque(LeafSystem):
    """Input ``command`` (n) [N m, velocity order]; outputs ``applied`` (n), the torque that
    acts, and ``rate_limited`` (n), 1 where the rate limit changed this tick's command.
    Discrete state [y; r; r_{k-1} ... r_{k-d}] (zero before the first command), updated
    every ``period``. ``franky``: franky's step limit (module docstring); ``own_limit``
    (with it, in the controller: limit_command) adds the output ``clipped``, the command
    within L T of the last filtered torque and of the previous clipped command
    (own_step_limit; a state of its own), which the robot's step limit then passes as it
    is; ``rate_limited`` is then where that own limit changed the command (the robot's
    limiter idle)."""

    def __init__(self, n: int, period: float, delay: int = 0,
                 cutoff_hz: Optional[float] = None,
                 rate_limit: Optional[Sequence[float]] = None, franky: bool = False,
                 own_limit: bool = False):
        super().__init__()
        self.n, self.T, self.d = n, float(period), int(delay)
        self.a = lowpass_coefficient(self.T, cutoff_hz)
        self.max_step = None if rate_limit is None else \
            np.broadcast_to(np.asarray(rate_limit, dtype=float), (n,)) * self.T
        self.franky = bool(franky) and self.max_step is not None
        self.own_limit = bool(own_limit) and self.franky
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
        if self.own_limit:
            self._sent = self.DeclareDiscreteState(n)          # the last clipped command
            self.DeclareVectorOutputPort("clipped", n, self._calc_clipped,
                                         prerequisites_of_calc={self._cmd.ticket(),
                                                                self.xd_ticket()})

    def snapshot(self, context: Context) -> Tuple[np.ndarray, Optional[np.ndarray]]:
        """Copies of the state and (own_limit) of the last clipped command: what ``hold``
        starts from."""
        x = context.get_discrete_state(self._state).get_value().copy()
        sent = context.get_discrete_state(self._sent).get_value().copy() \
            if self.own_limit else None
        return x, sent

    def hold(self, context: Context, before, command: Optional[np.ndarray],
             ticks: int) -> None:
        """Write into ``context`` hold_steps from ``before`` (a snapshot): what the robot's
        driver did over a gap in which it got no new command. The last clipped command
        stays."""
        x, sent = before
        x = hold_steps(x, command, ticks, self.n, self.d, self.a, self.max_step, self.franky)
        context.get_mutable_discrete_state(self._state).SetFromVector(x)
        if sent is not None:
            context.get_mutable_discrete_state(self._sent).SetFromVector(sent)

    def _step(self, context: Context):
        x = context.get_discrete_state(self._state).get_value()
        n = self.n
        c = self._cmd.Eval(context)
        return (*filter_and_limit(c, x[:n], x[n:2 * n], self.a, self.max_step, self.franky),
                x)

    def _update(self, context: Context, out: DiscreteValues) -> None:
        x = context.get_discrete_state(self._state).get_value()
        c = self._cmd.Eval(context)
        if self.own_limit:
            c = self._clipped(context, x, c)
            out.set_value(self._sent, c)
        out.set_value(self._state, driver_step(x, c, self.n, self.d, self.a, self.max_step,
                                               self.franky)[2])

    def _clipped(self, context: Context, x: np.ndarray, c: np.ndarray) -> np.ndarray:
        return own_step_limit(c, x[:self.n], context.get_discrete_state(self._sent).get_value(),
                              self.max_step)

    def _calc_clipped(self, context: Context, output: BasicVector) -> None:
        x = context.get_discrete_state(self._state).get_value()
        output.SetFromVector(self._clipped(context, x, self._cmd.Eval(context)))

    def _calc_applied(self, context: Context, output: BasicVector) -> None:
        if self.d == 0:
            output.SetFromVector(self._step(context)[1])
        else:
            x = context.get_discrete_state(self._state).get_value()
            output.SetFromVector(x[(1 + self.d) * self.n:])            # r_{k-d}

    def _calc_limited(self, context: Context, output: BasicVector) -> None:
        if self.own_limit:          # the robot's limiter idle: where the own limit clipped
            c = self._cmd.Eval(context)
            x = context.get_discrete_state(self._state).get_value()
            output.SetFromVector(own_limited(c, self._clipped(context, x, c), self.max_step))
        else:
            output.SetFromVector(self._step(context)[2])
