"""The robot's reflexes as the plant sees them (``robot.driver.reflexes``): the checks a
Franka arm runs on every 1 kHz cycle in torque control, and what it does when one fails.

Per cycle k, on the torque the robot receives (tau_J_d: the command after libfranka's
low-pass and rate limit, without the gravity the robot adds itself) and the measured state:

- ``tau_J_range_violation``: |tau_J_d,i| > effort_i (the URDF's effort limit: 87 N m on
  joints 1-4, 12 N m on 5-7 for the Franka arms);
- ``controller_torque_discontinuity``: |tau_J_d,k - tau_J_d,k-1| / T > 1000 N m/s (libfranka's
  kMaxTorqueRate, the backward-Euler rate the robot computes);
- ``joint_velocity_violation``: q'_i outside the velocity envelope by more than 0.1 rad/s.
  On the FR3 the envelope depends on the position (libfranka's JointVelocityLimitsConfig):
  upper_i(q) = max(0, min(v_max,i, max(0, -o_i + sqrt(2 a_i (q_max,i - q_i)))) - 1e-3),
  lower_i(q) its mirror, so a joint is stopped on its way into a position limit; on other
  arms (the Panda) the URDF's constant velocity limit;
- ``joint_position_limits_violation``: q_i outside the URDF's [lower, upper].

The first failing check (in that order, joints in order) latches: from the next cycle on the
motors get no torque and the brakes hold the arm where it was, modelled as a critically
damped joint spring to the position at the reflex, -K_b (q - q_r) - D q' with D = k diag(A(q0)),
k <= 40/s and max eig(A^-1 D) T <= 0.5 (discretely stable at T), K_b = (k / 2)^2 diag(A(q0)),
as the robot stops a motion with libfranka's error name. The robot's own gravity compensation goes
on (it is added outside this path). Tables as franka-sim (the FCI emulator with the robot's
reflexes) reads them from libfranka; the margins (0.1 rad/s on a measured velocity, 1e-3
inside the envelope) are its.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Optional, Sequence

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from drake_imp.results.reflexes import REFLEXES, UNITS

#: libfranka's kMaxTorqueRate [N m/s].
MAX_TORQUE_RATE = 1000.0
#: The FR3's URDF velocity limits, which select its position-based envelope [rad/s].
FR3_VELOCITY = (2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26)
#: libfranka's FR3 JointVelocityLimitsConfig: velocity offset [rad/s] and deceleration
#: limit [rad/s^2] per joint.
FR3_OFFSET = (0.30, 0.20, 0.20, 0.30, 0.35, 0.35, 0.35)
FR3_DECELERATION = (6.0, 2.585, 3.5, 4.0, 17.0, 5.5, 17.0)
MEASURED_VELOCITY_MARGIN = 0.1          # rad/s
ENVELOPE_TOLERANCE = 1e-3               # rad/s (libfranka's kJointVelocityLimitsTolerance)


@dataclass(frozen=True)
class ReflexTable:
    """What the robot checks, per joint (velocity order): position limits [rad], velocity
    limit [rad/s] (with ``offset`` and ``deceleration``: the FR3's position-based envelope),
    effort [N m] and torque rate [N m/s] limits; ``enabled``: which of REFLEXES run."""
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    torque_rate: np.ndarray
    offset: Optional[np.ndarray] = None
    deceleration: Optional[np.ndarray] = None
    enabled: tuple = REFLEXES


@dataclass(frozen=True)
class Reflex:
    """A reflex: libfranka's name, the joint (0-based, velocity order), the value and the
    limit it crossed, their unit."""
    name: str
    joint: int
    value: float
    limit: float
    unit: str


def franka_table(lower: Sequence[float], upper: Sequence[float], velocity: Sequence[float],
                 effort: Sequence[float], enabled: Sequence[str] = REFLEXES) -> ReflexTable:
    """The Franka's table from the URDF's limits: the FR3's position-based envelope when the
    arm's velocity limits are the FR3's (7 joints), constant velocity limits otherwise."""
    velocity = np.asarray(velocity, dtype=float)
    fr3 = len(velocity) == 7 and np.allclose(velocity, FR3_VELOCITY)
    return ReflexTable(
        lower=np.asarray(lower, dtype=float), upper=np.asarray(upper, dtype=float),
        velocity=velocity, effort=np.asarray(effort, dtype=float),
        torque_rate=np.full(len(velocity), MAX_TORQUE_RATE),
        offset=np.asarray(FR3_OFFSET) if fr3 else None,
        deceleration=np.asarray(FR3_DECELERATION) if fr3 else None,
        enabled=tuple(enabled))


def velocity_envelope(table: ReflexTable, q: np.ndarray):
    """(lower, upper) velocity limits at q [rad/s] (module docstring)."""
    if table.offset is None:
        return -table.velocity, table.velocity.copy()
    up_ramp = np.sqrt(np.maximum(0.0, 2.0 * table.deceleration * (table.upper - q)))
    lo_ramp = np.sqrt(np.maximum(0.0, 2.0 * table.deceleration * (q - table.lower)))
    upper = np.minimum(table.velocity, np.maximum(0.0, -table.offset + up_ramp))
    lower = np.maximum(-table.velocity, np.minimum(0.0, table.offset - lo_ramp))
    return (np.minimum(0.0, lower + ENVELOPE_TOLERANCE),
            np.maximum(0.0, upper - ENVELOPE_TOLERANCE))


def first_reflex(table: ReflexTable, q: np.ndarray, v: np.ndarray, tau: np.ndarray,
                 tau_prev: Optional[np.ndarray], period: float) -> Optional[Reflex]:
    """The first check of the cycle that fails (module docstring), or None. ``tau_prev``:
    the previous cycle's tau_J_d (None at the first cycle: no rate yet)."""
    checks: List[tuple] = []
    if "tau_J_range_violation" in table.enabled:
        checks.append(("tau_J_range_violation", tau, -table.effort, table.effort))
    if tau_prev is not None and "controller_torque_discontinuity" in table.enabled:
        rate = (tau - tau_prev) / period
        # The limiter's own output (exactly the limit, give or take the rounding of
        # (tau_prev + rate T) - tau_prev) is not a violation.
        slack = table.torque_rate * (1.0 + 1e-9)
        checks.append(("controller_torque_discontinuity", rate, -slack, slack))
    if "joint_velocity_violation" in table.enabled:
        lo, hi = velocity_envelope(table, q)
        checks.append(("joint_velocity_violation", v, lo - MEASURED_VELOCITY_MARGIN,
                       hi + MEASURED_VELOCITY_MARGIN))
    if "joint_position_limits_violation" in table.enabled:
        checks.append(("joint_position_limits_violation", q, table.lower, table.upper))
    for name, value, lo, hi in checks:
        bad = (value < lo) | (value > hi)
        if bad.any():
            j = int(np.argmax(bad))
            limit = hi[j] if value[j] > hi[j] else lo[j]
            if name == "controller_torque_discontinuity":
                limit = math.copysign(table.torque_rate[j], limit)
            elif name == "joint_velocity_violation":
                limit = limit - MEASURED_VELOCITY_MARGIN if value[j] > hi[j] else \
                    limit + MEASURED_VELOCITY_MARGIN
            return Reflex(name, j, float(value[j]), float(limit), UNITS[name])
    return None


def brake_damping(A: np.ndarray, period: float) -> np.ndarray:
    """Joint damping D [N m s/rad] that holds an arm of joint inertia ``A`` like its brakes
    (or a communication reflex): D = k diag(A), k = 40/s or less, so that
    max eig(A^-1 D) T <= 0.5 (explicit damping from sampled velocities is discretely stable
    below 2)."""
    lam = float(np.max(np.linalg.eigvals(np.linalg.solve(A, np.diag(np.diag(A)))).real))
    return min(40.0, 0.5 / (period * lam)) * np.diag(A)


class RobotReflexes(LeafSystem):
    """Inputs ``command`` (n: tau_J_d [N m], velocity order) and ``state`` (2n: the plant's
    [q; v]); outputs ``torque`` (n) [N m]: the command, or after a reflex the brakes'
    -K_b (q - q_r) - D q' (no motor torque), and ``reflex`` (6): [latched (0/1), time [s],
    code (index into REFLEXES, -1 before), joint, value, limit]. Discrete state: that
    vector, the last tau_J_d (n) and the position held q_r (n), updated at the controller
    period T from t = 0. ``damping`` D and ``inertia`` diag(A(q0)) give the brakes."""

    def __init__(self, table: ReflexTable, period: float, damping: Sequence[float],
                 inertia: Sequence[float]):
        super().__init__()
        n = len(table.velocity)
        self.table, self.T, self.n = table, float(period), n
        self.D = np.asarray(damping, dtype=float)           # the brakes (module docstring)
        self.K = self.D ** 2 / (4.0 * np.asarray(inertia, dtype=float))
        self._tau = self.DeclareVectorInputPort("command", n)
        self._x = self.DeclareVectorInputPort("state", 2 * n)
        self._s = self.DeclareDiscreteState(np.array([0.0, -1.0, -1.0, -1.0, 0.0, 0.0]))
        self._prev = self.DeclareDiscreteState(np.zeros(n))
        self._held = self.DeclareDiscreteState(np.zeros(n))       # q at the reflex
        self._started = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(self.T, 0.0, self._update)
        self.DeclareVectorOutputPort("torque", n, self._calc_torque)
        self.DeclareVectorOutputPort("reflex", 6, self._calc_reflex,
                                     prerequisites_of_calc={self.xd_ticket()})

    def _calc_torque(self, context: Context, output: BasicVector) -> None:
        if context.get_discrete_state(self._s).get_value()[0] > 0.5:
            x = self._x.Eval(context)
            held = context.get_discrete_state(self._held).get_value()
            output.SetFromVector(-self.K * (x[:self.n] - held) - self.D * x[self.n:])
        else:
            output.SetFromVector(self._tau.Eval(context))

    def _calc_reflex(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(self._s).get_value())

    def _update(self, context: Context, out: DiscreteValues) -> None:
        s = context.get_discrete_state(self._s).get_value()
        if s[0] > 0.5:
            return                                        # latched: the brakes hold
        x = self._x.Eval(context)
        tau = np.array(self._tau.Eval(context))
        started = context.get_discrete_state(self._started).get_value()[0] > 0.5
        prev = context.get_discrete_state(self._prev).get_value() if started else None
        r = first_reflex(self.table, x[:self.n], x[self.n:], tau, prev, self.T)
        if r is not None:
            out.set_value(self._s, [1.0, context.get_time(), float(REFLEXES.index(r.name)),
                                    float(r.joint), r.value, r.limit])
            out.set_value(self._held, x[:self.n])
        out.set_value(self._prev, tau)
        out.set_value(self._started, [1.0])
