"""Task-space actuator: commanded task acceleration u -> joint torques (with null space).

tau_0 = -Kp sat(q - q_post) - Kd q'  [N m]           (posture PD, docs/paper.md; sat: clip to +-pi)
a_0 = A^-1 tau_0 - d_hat_q                            [rad/s^2]
q''_cmd = Jbar (u - J'q') + (I - Jbar J) (a_0 + a_l)   (a_l: the joint-limit guard, if any)
          then, with the guard's ``hold``, the joints deep in a margin and driven into it
          given a_l and the rest corrected to keep J q''_cmd (control_math.hold_joints)
tau = A q''_cmd + C(q,q') q' + g(q)
    = J^T Lambda (u - J'q') + C q' + g + N^T (tau_0 - A d_hat_q)

every model term from the controller's model (the ``task_dynamics`` input). ``d_hat_q`` is the
optional joint-space DOB estimate, acting only through the null space, so that (with an exact
model, J A^-1 N^T = 0) it leaves the task-space response to the task-space DOB and ISMC.
Discrete-time stability of the posture PD needs Kd T / A_min < 2 (docs/paper.md; checked when the
scenario is loaded).
"""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from drake_imp.control import stages as st
from drake_imp.control.blocks.task_state import TaskDynamics
from drake_imp.control.control_math import (
    LimitGuard,
    operational_space_acceleration,
)

#: The posture error is saturated at this magnitude [rad] (see posture_error).
POSTURE_ERROR_LIMIT = np.pi


def posture_error(q: np.ndarray, q_post: np.ndarray) -> np.ndarray:
    """q - q_post saturated at +-pi: continuous (no flip, unlike wrapping to (-pi, pi], which
    reverses the restoring torque of a joint pushed past pi and makes it spin a full turn), and
    a link that has been spun k turns by a disturbance is not pulled back with k turns' force."""
    # np.minimum/np.maximum: same as np.clip, several times cheaper on small arrays.
    return np.minimum(np.maximum(q - q_post, -POSTURE_ERROR_LIMIT), POSTURE_ERROR_LIMIT)


class TaskSpaceActuator(LeafSystem):
    """Posture gains: ``stiffness`` Kp [N m/rad], ``damping`` Kd [N m s/rad], scalars or one
    per joint.

    Inputs ``task_dynamics`` (abstract TaskDynamics), ``u_command`` (m) [m/s^2], when
    ``joint_dob`` is set, ``joint_acceleration_disturbance_estimate`` (n) [rad/s^2], and with
    ``posture_scale`` ``posture_stiffness_scale`` (n: Kp_i is scaled by it). Outputs
    ``joint_torque`` (n) [N m] and ``joint_acceleration_command`` (n) [rad/s^2, q''_cmd, for the
    joint DOB]. Stateless, direct feedthrough: the torque at a controller tick uses the state
    sampled at that tick (the zero-order hold is the plant's step or a ZeroOrderHold).

    ``fast``: one output ``actuation`` = [tau; q''_cmd] (2n) from one callback, with A^-1
    shared from the task model and q''_cmd = Jbar (u - J'q' - J a_0) + a_0 (the same
    expression regrouped); make_task_space_actuator splits it into the two ports above in C++.

    ``limits`` with ``hold`` (controller.limits.hold): a joint inside its margin that the
    command drives into the limit is held, q''_i moved toward a_l,i by a weight that grows
    from 0 where the margin begins to 1 at half of it (LimitGuard.held), and the other joints
    keep the hand's acceleration where they can (hold_joints); where they cannot the task
    yields. Outputs then also ``task_acceleration_applied`` (m: u plus the yield's residual,
    u itself when nothing is held [m/s^2], for the task DOB) and ``limit_hold`` (n + m + 1:
    each joint's hold weight at this tick, the yield's residual J (q''_held - q''_cmd)
    [m/s^2], and 1 when the task yields, for the ISMC's re-seat); the fast ``actuation`` is
    [tau; q''_cmd; those] (3n + 2m + 1).
    """

    def __init__(self, n: int, m: int, *, posture: Optional[Sequence[float]],
                 stiffness=0.0, damping=0.0, joint_dob: bool = False, fast: bool = False,
                 posture_scale: bool = False, joint_dob_gate: bool = False,
                 limits: Optional[dict] = None):
        super().__init__()
        self.n, self.m = n, m
        # The joint-limit guard (controller.limits): the keyword arguments of
        # limit_guard_acceleration but q and v, and ``hold``; its a_l joins a_0 (through the
        # null space).
        limits = dict(limits or {})
        self.holds = bool(limits.pop("hold", False))
        self._limits = LimitGuard(**limits) if limits else None
        self._no_hold = np.zeros(n + m + 1)
        self._posture = None if posture is None else np.asarray(posture, dtype=float)
        # Per-joint gains (a scalar is used for every joint).
        self._kp = np.broadcast_to(np.asarray(stiffness, dtype=float), (n,)).copy()
        self._kd = np.broadcast_to(np.asarray(damping, dtype=float), (n,)).copy()
        self._dyn = self.DeclareAbstractInputPort("task_dynamics",
                                                  AbstractValue.Make(TaskDynamics()))
        self._u = self.DeclareVectorInputPort("u_command", m)
        self._dhat = (self.DeclareVectorInputPort("joint_acceleration_disturbance_estimate", n)
                      if joint_dob else None)
        # A collision reaction's scale s of the posture stiffness (tau_0 = -s Kp sat - Kd q').
        self._scale = (self.DeclareVectorInputPort("posture_stiffness_scale", n)
                       if posture_scale and posture is not None else None)
        # A collision reaction's per-joint gates G of the joint DOB's *torque*: d_hat_q acts as
        # A^-1 (G (A d_hat_q)) (blocks/collision.py: the joints beyond a contact keep theirs).
        self._gate = (self.DeclareVectorInputPort("joint_dob_gate", n)
                      if joint_dob_gate and joint_dob else None)
        deps = {p.ticket() for p in (self._dyn, self._u, self._dhat, self._scale, self._gate)
                if p is not None}
        # The posture PD on the whole state in one product: tau_0 = G sat([q - q_post; v]),
        # G = -[diag(Kp) diag(Kd)], sat clipping only the position half to +-pi.
        if self._posture is not None:
            inf = np.full(n, np.inf)
            self._offset = np.concatenate([self._posture, np.zeros(n)])
            self._hi = np.concatenate([np.full(n, POSTURE_ERROR_LIMIT), inf])
            self._lo = -self._hi
            self._G = -np.hstack([np.diag(self._kp), np.diag(self._kd)])
        if fast:
            size = 2 * n + (n + 2 * m + 1 if self.holds else 0)
            self.DeclareVectorOutputPort("actuation", size, self._calc_actuation,
                                         prerequisites_of_calc=deps)
            return
        if self.holds:
            self.DeclareVectorOutputPort("task_acceleration_applied", m, self._calc_applied,
                                         prerequisites_of_calc=deps)
            self.DeclareVectorOutputPort("limit_hold", n + m + 1, self._calc_hold,
                                         prerequisites_of_calc=deps)
        # q''_cmd is an output port (cached by Drake); the torque port reads it.
        self.DeclareVectorOutputPort("joint_torque", n, self._calc_tau,
                                     prerequisites_of_calc=deps)
        self._qdd = self.DeclareVectorOutputPort("joint_acceleration_command", n, self._calc_qdd,
                                                 prerequisites_of_calc=deps)

    def _inputs(self, context: Context):
        """(d_hat_q or None, posture stiffness scale or None, joint-DOB gates or None) of
        this tick."""
        return (None if self._dhat is None else self._dhat.Eval(context),
                None if self._scale is None else self._scale.Eval(context),
                None if self._gate is None else self._gate.Eval(context))

    def null_acceleration(self, d: TaskDynamics, dhat=None, scale=None, gate=None,
                          fast: bool = False):
        """a_0 = A^-1 tau_0 - d_hat_q [rad/s^2] (None without posture and joint DOB); the
        posture stiffness scaled by ``scale`` (per joint) and d_hat_q's torque by ``gate``
        (per joint: A^-1 (G (A d_hat_q))) when given."""
        if gate is not None and dhat is not None and not np.all(gate == 1.0):
            dhat = gate * dhat if np.all(gate == gate[0]) else d.solve_mass(
                gate * st.mat_vec(d.M, dhat))
        a0 = None
        if self._posture is not None:
            if fast and d.M_inv is not None and (scale is None or not np.any(scale != 1.0)):
                a0 = st.posture_acceleration(d.M_inv, self._G, d.state, self._offset,
                                             self._lo, self._hi)
            elif fast:
                tau0 = st.mat_vec(self._G, np.minimum(np.maximum(d.state - self._offset,
                                                                 self._lo), self._hi))
            else:
                tau0 = -self._kp * posture_error(d.q, self._posture) - self._kd * d.v
            if a0 is None:
                if scale is not None and np.any(scale != 1.0):
                    # -s Kp sat = -Kp sat + (1 - s) Kp sat
                    tau0 = tau0 + (1.0 - scale) * self._kp * posture_error(d.q, self._posture)
                a0 = d.solve_mass(tau0)
        if dhat is not None:
            if a0 is None:
                a0 = -dhat
            else:
                a0 -= dhat
        if self._limits is not None:
            a_l = self._limits.acceleration(d.q, d.v)
            if a_l is not None:
                a0 = a_l if a0 is None else a0 + a_l
        return a0

    #: A yield below this [m/s^2] on every axis is none (rounding where the free joints keep
    #: the task): the ISMC is re-seated only on a tick that yields more.
    YIELD_TOLERANCE = 1e-9

    def hold(self, d: TaskDynamics, u: np.ndarray, qdd: np.ndarray):
        """(q''_cmd, the task acceleration it applies, [weights (n); residual (m); yields])
        after the guard's hold: q''_cmd and u as given, and zeros, when no joint is held."""
        if not self.holds:
            return qdd, u, self._no_hold
        g = self._limits
        mask, a_l, weight = st.limit_guard_held(
            d.q, d.v, qdd, g.lower, g.upper, g.velocity, g.margin, g.natural_frequency,
            g.velocity_fraction, g.velocity_damping)
        if not mask.any():
            return qdd, u, self._no_hold
        qdd, residual = st.hold_joints(d.J, d.M, qdd, a_l, mask, weight)
        yields = float(np.abs(residual).max() > self.YIELD_TOLERANCE)
        return qdd, u + residual, np.concatenate((np.where(mask > 0.5, weight, 0.0), residual,
                                                  [yields]))

    def torque(self, d: TaskDynamics, u: np.ndarray, dhat=None, scale=None, gate=None):
        """(tau [N m], q''_cmd [rad/s^2], the task acceleration applied, [held; residual]) of
        the fast form: q''_cmd = Jbar (u - J'q' - J a_0) + a_0 (then the guard's hold),
        tau = A q''_cmd + C q' + g."""
        a0 = self.null_acceleration(d, dhat, scale, gate, fast=True)
        null = a0 is not None
        tau, qdd = st.operational_space(d.M, d.bias, d.J, d.Jbar, d.Jdot_v, u,
                                        a0 if null else d.bias, null)
        if self.holds:
            qdd2, applied, held = self.hold(d, u, qdd)
            if qdd2 is not qdd:                 # a joint held: tau = A q''_cmd + C q' + g
                tau = st.mat_vec(d.M, qdd2) + d.bias
            return tau, qdd2, applied, held
        return tau, qdd, u, None

    def _calc_actuation(self, context: Context, output: BasicVector) -> None:
        tau, qdd, applied, held = self.torque(self._dyn.Eval(context), self._u.Eval(context),
                                              *self._inputs(context))
        output.SetFromVector(np.concatenate((tau, qdd, applied, held)) if self.holds
                             else np.concatenate((tau, qdd)))

    def _reference_terms(self, context: Context):
        """(q''_cmd, applied, held) of the reference math."""
        d: TaskDynamics = self._dyn.Eval(context)
        u = self._u.Eval(context)
        qdd = operational_space_acceleration(d.terms, u, d.Jdot_v,
                                             self.null_acceleration(d, *self._inputs(context)))
        return self.hold(d, u, qdd)

    def _calc_qdd(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._reference_terms(context)[0])

    def _calc_applied(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._reference_terms(context)[1])

    def _calc_hold(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._reference_terms(context)[2])

    def _calc_tau(self, context: Context, output: BasicVector) -> None:
        d: TaskDynamics = self._dyn.Eval(context)
        output.SetFromVector(d.M @ self._qdd.Eval(context) + d.bias)


def make_task_space_actuator(n: int, m: int, *, posture: Optional[Sequence[float]],
                             stiffness=0.0, damping=0.0, joint_dob: bool = False,
                             posture_scale: bool = False, joint_dob_gate: bool = False,
                             limits: Optional[dict] = None, name: str = "task_space_actuator"):
    """The fast TaskSpaceActuator (one Python callback per tick) with a C++ Demultiplexer
    splitting its ``actuation`` into the ports of the plain one: inputs ``task_dynamics``,
    ``u_command`` (and ``joint_acceleration_disturbance_estimate``), outputs ``joint_torque``,
    ``joint_acceleration_command``."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Demultiplexer

    b = DiagramBuilder()
    leaf = b.AddSystem(TaskSpaceActuator(n, m, posture=posture, stiffness=stiffness,
                                         damping=damping, joint_dob=joint_dob, fast=True,
                                         posture_scale=posture_scale,
                                         joint_dob_gate=joint_dob_gate, limits=limits))
    leaf.set_name("actuator")
    split = b.AddSystem(Demultiplexer([n, n, m, n + m + 1] if leaf.holds else [n, n]))
    split.set_name("split")
    b.Connect(leaf.get_output_port(), split.get_input_port())
    for i in range(leaf.num_input_ports()):
        port = leaf.get_input_port(i)
        b.ExportInput(port, port.get_name())
    b.ExportOutput(split.get_output_port(0), "joint_torque")
    b.ExportOutput(split.get_output_port(1), "joint_acceleration_command")
    if leaf.holds:
        b.ExportOutput(split.get_output_port(2), "task_acceleration_applied")
        b.ExportOutput(split.get_output_port(3), "limit_hold")
    diagram = b.Build()
    diagram.set_name(name)
    return diagram
