"""A stiffness schedule (controller.impedance.schedule) as a source of the controller's
``impedance_gains`` input [K; B], sampled at the controller period T:

    K*(t)   the schedule: points held or interpolated, or mean + amplitude sin(w t + phase)
    K_k     = K_k-1 + a (K*(t_k) - K_k-1),  a = T / (T + time_constant)   (smoothing; K_-1 = K*(0))
    B_k     = 2 zeta sqrt(K_k) with a damping ratio zeta, else the impedance's damping
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem


def scheduled_stiffness(schedule, t: float, m: int) -> np.ndarray:
    """K*(t) per task axis [1/s^2] (m values)."""
    if schedule.times is not None:
        times = np.asarray(schedule.times, dtype=float)
        rows = np.array([np.broadcast_to(np.asarray(r, dtype=float), (m,))
                         for r in schedule.stiffness])
        if t <= times[0]:
            return rows[0].copy()
        if t >= times[-1]:
            return rows[-1].copy()
        i = int(np.searchsorted(times, t, side="right")) - 1
        if schedule.interpolation == "hold":
            return rows[i].copy()
        f = (t - times[i]) / (times[i + 1] - times[i])
        return (1.0 - f) * rows[i] + f * rows[i + 1]
    mean = np.broadcast_to(np.asarray(schedule.mean, dtype=float), (m,))
    amp = np.broadcast_to(np.asarray(schedule.amplitude or [0.0], dtype=float), (m,))
    return mean + amp * np.sin(schedule.angular_frequency * t + schedule.phase)


def smoothing_coefficient(period: float, time_constant) -> float:
    """a of K_k = K_k-1 + a (K* - K_k-1) (1: no smoothing)."""
    return 1.0 if not time_constant else period / (period + float(time_constant))


def scheduled_damping(schedule, K: np.ndarray, damping: np.ndarray) -> np.ndarray:
    """B_k: 2 zeta sqrt(K_k) with the schedule's damping ratio, else the fixed damping."""
    if schedule.damping_ratio is None:
        return damping
    return 2.0 * schedule.damping_ratio * np.sqrt(np.maximum(K, 0.0))


class GainScheduleSource(LeafSystem):
    """Output ``impedance_gains`` (2m: [K_k; B_k]) at each tick t_k = k T; discrete state
    K_k-1 (m), K*(0) before the first tick (so the output is right before any
    initialization event reads it)."""

    def __init__(self, schedule, m: int, period: float, damping: Sequence[float]):
        super().__init__()
        self.schedule, self.m, self.T = schedule, m, float(period)
        self.a = smoothing_coefficient(self.T, schedule.time_constant)
        self.damping = np.broadcast_to(np.asarray(damping, dtype=float), (m,)).copy()
        self._state = self.DeclareDiscreteState(scheduled_stiffness(schedule, 0.0, m))
        self.DeclarePeriodicDiscreteUpdateEvent(self.T, 0.0, self._update)
        self.DeclareVectorOutputPort("impedance_gains", 2 * m, self._calc,
                                     prerequisites_of_calc={self.xd_ticket(),
                                                            self.time_ticket()})

    def _K(self, context: Context) -> np.ndarray:
        prev = context.get_discrete_state(self._state).get_value()
        target = scheduled_stiffness(self.schedule, context.get_time(), self.m)
        return prev + self.a * (target - prev)

    def _calc(self, context: Context, output: BasicVector) -> None:
        K = self._K(context)
        output.SetFromVector(np.concatenate([K, scheduled_damping(self.schedule, K,
                                                                  self.damping)]))

    def _update(self, context: Context, out: DiscreteValues) -> None:
        out.set_value(self._state, self._K(context))
