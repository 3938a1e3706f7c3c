"""Collision monitor: tell a sudden, unmeasured contact from the disturbances the DOBs reject,
and the reaction policy that makes the controller yield to it.

**External torque: a discrete generalized-momentum observer** (De Luca & Mattone 2003;
Haddadin et al. 2017, "Robot collisions: a survey"). With p = A(q) q' and Drake's dynamics
A q'' + C q' = tau_g + tau + tau_ext (C q' the Coriolis vector, bias h = C q' - tau_g + D q'),

    p' = tau + tau_ext - h + A' q',    r' = K_o (tau_ext - r)    (r -> tau_ext, lag 1/K_o).

The momentum form needs no acceleration: r = K_o (p - integral(tau - h + A'q' + r)). At the
controller period T the integrand is held over a step and A'q' over [t_(k-1), t_k] is
(A_k - A_(k-1)) q'_k, so that Delta p - (A_k - A_(k-1)) q'_k = A_(k-1) (q'_k - q'_(k-1)):

    w_k = A_(k-1) (q'_k - q'_(k-1)) / T + h_(k-1) - tau_(k-1) - J_s^T F_k      [N m]
    r_k = r_(k-1) + a_o (w_k - r_(k-1)),   a_o = 1 - exp(-K_o T)

exact on a plant that steps like the controller's model (the same torque held over the step),
so r is the torque nobody commanded, minus what the F/T sensor explains (F_k: the wrench it
measured over the last period; J_s^T F_k its joint torque, J_s the hand's 6-D Jacobian).

**What separates a collision from a disturbance: speed.** The paper's 500 sin t, a wrong
model, friction and a payload all reach r too; they vary slowly (seconds) or with the motion.
A contact rises within milliseconds. The monitor tracks the slow part of r with a low-pass
baseline b (time constant tau_b) and judges only the fast part e = r - b:

    e_k = r_k - b_(k-1);  collision when |e_k,i| > threshold_i for any joint i;
    b_k = b_(k-1) + a_b (r_k - b_(k-1)), a_b = 1 - exp(-T / tau_b), frozen during a collision

so a disturbance varying at w rad/s leaves |e| ~ w tau_b of its amplitude (500 sin t with
tau_b = 0.05 s: 25 N m), while a contact that rises faster than tau_b shows whole.
Where it fails: a disturbance that changes within tau_b (a step, an impact of a payload, a
chattering controller against a wrong model) looks like a collision; a contact that builds up
over many tau_b (a slow squeeze) is taken for a disturbance.

**Release**: back to normal once max_i |e_i| / threshold_i stayed below ``fraction`` for
``hold`` seconds (the baseline is re-seated to r then); stop latches (an operator resumes).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from drake_imp.control import stages as st
from drake_imp.control.blocks.task_state import TaskDynamics

_NONE = np.zeros(0)

#: collision_state entries: latched collision (0/1), detections so far, time of the first [s]
#: (-1 before any), and the worst joint's |e_i| / threshold_i at this tick.
STATE_FIELDS = ("collision", "detections", "first_detection_s", "residual_ratio")
#: The ``reaction`` vector (CollisionMonitor): what the task DOB and ISMC terms are
#: multiplied by (1 normal, 0 fully yielded), the impedance stiffness scale, stop (0/1) and
#: reseat (1: the ISMC re-seats its surface this tick); then n joint gates (of the joint
#: DOB's torque, per joint) and n posture stiffness scales.
REACTION_FIELDS = ("gate", "stiffness_scale", "stop", "reseat")
#: A joint carries the contact when its |e_i| exceeded its threshold during the collision
#: (below it, a joint's residual is what the disturbances may leave).
INVOLVED = 1.0
REACTIONS = ("yield_nullspace", "compliant", "stop", "none")


# --------------------------------------------------------------------------- the math
def first_order_coefficient(period: float, time_constant: float) -> float:
    """a = 1 - exp(-T / tau): y_k = y_(k-1) + a (u_k - y_(k-1)) is the exact ZOH discretisation
    of tau y' = u - y."""
    return 1.0 - math.exp(-period / time_constant)


def momentum_residual(r_prev: np.ndarray, A_prev: np.ndarray, v_prev: np.ndarray,
                      h_minus_tau_prev: np.ndarray, v: np.ndarray, period: float,
                      a_o: float, sensed: Optional[np.ndarray] = None) -> np.ndarray:
    """r_k of the discrete momentum observer (module docstring) [N m]: ``h_minus_tau_prev`` =
    h_(k-1) - tau_(k-1), ``sensed`` = J_s^T F_k (None: no sensor). (stages.momentum_residual.)"""
    return st.momentum_residual(r_prev, np.asarray(A_prev, dtype=float), v_prev,
                                h_minus_tau_prev, v, float(period), float(a_o),
                                _NONE if sensed is None else sensed, sensed is not None)


@dataclass(frozen=True)
class MonitorParams:
    """What monitor_step needs: thresholds (n) [N m], period T [s], the observer's and the
    baseline's coefficients a_o, a_b, and the release rule (fraction None: latch)."""
    thresholds: np.ndarray
    inverse_thresholds: np.ndarray
    period: float
    a_o: float
    a_b: float
    release_fraction: Optional[float]
    release_hold: float


def monitor_step(x: np.ndarray, p: MonitorParams, v: np.ndarray, M: np.ndarray,
                 bias: np.ndarray, tau: np.ndarray, sensed: Optional[np.ndarray],
                 t: float) -> np.ndarray:
    """One tick of the monitor (CollisionMonitor's state layout) at time ``t`` from the
    sampled q' = ``v``, the model's A(q) = ``M`` and bias h, the torque ``tau`` that acts over
    the coming period and J_s^T F (``sensed``): the residual, the baseline, detection, the
    involved joints and the release rule (module docstring). Returns the new state.
    (stages.monitor_step.)"""
    return st.monitor_step(x, p.inverse_thresholds, p.period, p.a_o, p.a_b,
                           -1.0 if p.release_fraction is None else p.release_fraction,
                           p.release_hold, v, M, bias, tau, _NONE if sensed is None else sensed,
                           sensed is not None, float(t))


# --------------------------------------------------------------------------- the systems
class CollisionMonitor(LeafSystem):
    """Inputs ``task_dynamics`` (abstract TaskDynamics of the controller's model at the
    sampled state), ``joint_torque`` (n) [N m, velocity order]: the torque that acts over the
    coming period (after limits; the driver replica's with a driver model), and with
    ``model`` (a model plant, its context and the hand frame) ``ft_wrench`` (6) [N m, N]: the
    F/T sensor's wrench on the robot, world axes, about the hand point [moment; force].

    Outputs, state output ports (copied in C++, no Python per tick): ``collision_state``
    (STATE_FIELDS), ``collision_residual`` (n) e = r - b [N m] (what the thresholds judge),
    ``external_torque_estimate`` (n) r [N m], ``collision_joints`` (n): 1 on the joints
    that carry the contact (|e_i| >= INVOLVED threshold_i at some tick of the collision; a
    contact on link j loads joints 1..j only), and ``reaction`` (REACTION_FIELDS, n joint
    gates, n posture scales): what ``reaction`` makes of it, the blend c following the
    latched collision with ``reaction_time_constant`` (stop acts at once).

    One Python callback per tick: the periodic update (stages.monitor_tick). The first
    update only records; the second seats r and b on the first step's external torque
    (what acts at the start, a wrong model's gravity error say, is a disturbance: e starts
    at 0, as the ISMC's s does).
    """

    def __init__(self, n: int, period: float, thresholds: Sequence[float],
                 observer_gain: float, baseline_time_constant: float,
                 release_fraction: Optional[float] = None, release_hold: float = 0.0,
                 model=None, reaction: str = "none", reaction_time_constant: float = 0.01,
                 posture_stiffness_scale: float = 0.0, stiffness_scale: float = 1.0):
        super().__init__()
        if reaction not in REACTIONS:
            raise ValueError(f"reaction must be one of {REACTIONS}, got {reaction!r}")
        self.n, self.T = n, float(period)
        self.thresholds = np.broadcast_to(np.asarray(thresholds, dtype=float), (n,)).copy()
        self.a_o = 1.0 - math.exp(-observer_gain * self.T)
        self.a_b = first_order_coefficient(self.T, baseline_time_constant)
        self.release_fraction, self.release_hold = release_fraction, float(release_hold)
        self.params = MonitorParams(self.thresholds, 1.0 / self.thresholds, self.T, self.a_o,
                                    self.a_b, release_fraction, self.release_hold)
        self.reaction = reaction
        self.a_c = first_order_coefficient(self.T, reaction_time_constant)
        self._scales = (float(posture_stiffness_scale), float(stiffness_scale))
        self._dyn = self.DeclareAbstractInputPort("task_dynamics",
                                                  AbstractValue.Make(TaskDynamics()))
        self._tau = self.DeclareVectorInputPort("joint_torque", n)
        self._ft = None
        if model is not None:
            self._plant, self._ctx, self._frame = model
            self._ft = self.DeclareVectorInputPort("ft_wrench", 6)
        k = 6 * n + n * n
        self._k = k
        x0, blend0, normal = self.initial_state()
        self._state = self.DeclareDiscreteState(x0)
        self._blend = self.DeclareDiscreteState(blend0)      # [c, stopped, held joints]
        groups = {"collision_state": x0[k:k + 4], "collision_residual": np.zeros(n),
                  "external_torque_estimate": np.zeros(n), "collision_joints": np.zeros(n),
                  "reaction": normal}
        self._out = {}
        for name, value in groups.items():
            self._out[name] = self.DeclareDiscreteState(np.asarray(value, dtype=float))
            self.DeclareStateOutputPort(name, self._out[name])
        self.DeclarePeriodicDiscreteUpdateEvent(self.T, 0.0, self._update)

    @property
    def senses_wrench(self) -> bool:
        """The monitor subtracts an F/T wrench (input ``ft_wrench``)."""
        return self._ft is not None

    def initial_state(self):
        """(monitor state, blend state, reaction vector) at t = 0: nothing seen, no
        detection (first detection -1), the reaction normal."""
        n = self.n
        x0 = np.concatenate([np.zeros(self._k), [0.0, 0.0, -1.0, 0.0, 0.0, 0.0]])
        return x0, np.zeros(2 + n), reaction_values(self.reaction, 0.0, False, np.zeros(n),
                                                    *self._scales)

    def _sensed(self, context: Context, d: TaskDynamics) -> Optional[np.ndarray]:
        """J_s^T F of the measured wrench (None when there is none)."""
        if self._ft is None:
            return None
        return self.sensed_torque(d.q, self._ft.Eval(context))

    def sensed_torque(self, q: np.ndarray, F: np.ndarray) -> Optional[np.ndarray]:
        """J_s^T F [N m] of a 6-D wrench F on the hand at q (None when F is zero)."""
        if not F.any():
            return None
        p = self._plant
        p.SetPositions(self._ctx, q)
        J = p.CalcJacobianSpatialVelocity(self._ctx, JacobianWrtVariable.kV, self._frame,
                                          np.zeros(3), p.world_frame(), p.world_frame())
        return J.T.dot(F)

    def tick(self, x: np.ndarray, blend: np.ndarray, reaction: np.ndarray, d: TaskDynamics,
             tau: np.ndarray, sensed, t: float):
        """One update as values: (monitor state, blend state, reaction vector) next, from
        the current ones (the fused controller calls it; _update is the same)."""
        k = self._k
        p = self.params
        new, new_blend, new_reaction = st.monitor_tick(
            x, blend, reaction, REACTIONS.index(self.reaction), self.a_c, self._scales[0],
            self._scales[1], p.inverse_thresholds, p.period, p.a_o, p.a_b,
            -1.0 if p.release_fraction is None else p.release_fraction, p.release_hold,
            d.v, d.M, d.bias, np.asarray(tau, dtype=float),
            _NONE if sensed is None else sensed, sensed is not None, float(t))
        if not new[k] > 0.5 and not x[k] and blend[0] == 0.0 and not blend[1]:
            return new, blend, reaction       # normal and staying so
        return new, new_blend, new_reaction

    def _update(self, context: Context, out: DiscreteValues) -> None:
        n, k = self.n, self._k
        x = context.get_discrete_state(self._state).get_value()
        d: TaskDynamics = self._dyn.Eval(context)
        sensed = None if not x[k + 5] else self._sensed(context, d)
        blend = context.get_discrete_state(self._blend).get_value()
        reaction = context.get_discrete_state(self._out["reaction"]).get_value()
        new, new_blend, new_reaction = self.tick(x, blend, reaction, d,
                                                 self._tau.Eval(context), sensed,
                                                 context.get_time())
        out.set_value(self._state, new)
        o = self._out
        out.set_value(o["collision_state"], new[k:k + 4])
        out.set_value(o["collision_residual"], new[2 * n:3 * n])
        out.set_value(o["external_torque_estimate"], new[:n])
        if new_blend is blend:
            return        # normal and staying so: the joints, the blend, the reaction hold
        out.set_value(self._blend, new_blend)
        out.set_value(o["collision_joints"], new[5 * n:6 * n])
        out.set_value(o["reaction"], new_reaction)


def reaction_values(reaction: str, c: float, active: bool, joints: np.ndarray,
                    posture_stiffness_scale: float, stiffness_scale: float) -> np.ndarray:
    """REACTION_FIELDS, joint gates, posture scales for blend c in [0, 1] (0 normal, 1 fully
    reacting) and the joints that carry the contact (``joints``, 0/1): yield_nullspace
    fades out the joint DOB and scales the posture stiffness on those joints only (the
    others keep rejecting their disturbances); compliant fades out every observer and the
    ISMC (re-seated while reacting) and scales the impedance stiffness; stop replaces the
    torque (damping and gravity only). (stages.reaction_values.)"""
    return st.reaction_values(REACTIONS.index(reaction), float(c), bool(active),
                              np.asarray(joints, dtype=float), float(posture_stiffness_scale),
                              float(stiffness_scale))


def normal_reaction(n: int) -> np.ndarray:
    """The reaction vector when nothing reacts: gates and scales 1, no stop, no reseat."""
    return np.concatenate([[1.0, 1.0, 0.0, 0.0], np.ones(2 * n)])


class ReactionGate(LeafSystem):
    """Inputs ``signal`` (k) and ``reaction`` (size ``reaction_size``); output ``gated`` (k)
    = reaction[gate] * signal (the compliant reaction's task DOB and ISMC terms; the joint
    DOB's per-joint gates act in the actuator, TaskSpaceActuator's ``joint_dob_gate``)."""

    def __init__(self, k: int, reaction_size: int):
        super().__init__()
        self._x = self.DeclareVectorInputPort("signal", k)
        self._r = self.DeclareVectorInputPort("reaction", reaction_size)
        self.DeclareVectorOutputPort("gated", k, self._calc)

    def _calc(self, context: Context, output: BasicVector) -> None:
        g = self._r.Eval(context)[0]
        x = self._x.Eval(context)
        output.SetFromVector(x if g == 1.0 else g * x)


class ImpedanceSoftening(LeafSystem):
    """The compliant reaction's stiffness scale as a task acceleration: inputs ``task_state``
    (2m), ``reference`` (3m) and ``reaction``; output ``u_softening`` (m) =
    (1 - scale) K (x - x_d) [m/s^2], which added to u_nom = x_d'' - B e' - K e gives
    x_d'' - B e' - scale K e."""

    def __init__(self, stiffness: Sequence[float], reaction_size: int, frame=None):
        super().__init__()
        self.K = np.asarray(stiffness, dtype=float)
        m = len(self.K)
        if frame is not None:               # per axis of a frame V: the matrix V K V^T
            V = np.asarray(frame, dtype=float)
            self.K = (V * self.K) @ V.T
        self._x = self.DeclareVectorInputPort("task_state", 2 * m)
        self._ref = self.DeclareVectorInputPort("reference", 3 * m)
        self._r = self.DeclareVectorInputPort("reaction", reaction_size)
        self.DeclareVectorOutputPort("u_softening", m, self._calc)

    def _calc(self, context: Context, output: BasicVector) -> None:
        scale = self._r.Eval(context)[1]
        m = len(self.K)
        if scale == 1.0:
            output.SetFromVector(np.zeros(m))
            return
        e = self._x.Eval(context)[:m] - self._ref.Eval(context)[:m]
        Ke = self.K @ e if self.K.ndim == 2 else self.K * e
        output.SetFromVector((1.0 - scale) * Ke)


class StopOverride(LeafSystem):
    """Inputs ``joint_torque_raw`` (n), ``task_dynamics`` (abstract, with tau_g) and
    ``reaction``; output ``joint_torque`` (n) = the raw torque, or while stopped
    -tau_g(q) - D_stop q' (gravity compensation and damping only) [N m]."""

    def __init__(self, damping: Sequence[float]):
        super().__init__()
        self.D = np.asarray(damping, dtype=float)
        n = len(self.D)
        self._raw = self.DeclareVectorInputPort("joint_torque_raw", n)
        self._dyn = self.DeclareAbstractInputPort("task_dynamics",
                                                  AbstractValue.Make(TaskDynamics()))
        self._r = self.DeclareVectorInputPort("reaction", len(REACTION_FIELDS) + 2 * n)
        self.DeclareVectorOutputPort("joint_torque", n, self._calc)

    def _calc(self, context: Context, output: BasicVector) -> None:
        if self._r.Eval(context)[2] < 0.5:
            output.SetFromVector(self._raw.Eval(context))
            return
        d: TaskDynamics = self._dyn.Eval(context)
        output.SetFromVector(-d.tau_g - self.D * d.v)
