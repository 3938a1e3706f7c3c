"""Task-space actuator: commanded task acceleration u -> joint torques (with null space).

tau_0 = -Kp sat(q - q_post) - Kd q'  [N m]           (posture PD, PAPER.md; sat: clip to +-pi)
a_0 = A^-1 tau_0 - d_hat_q                            [rad/s^2]
q''_cmd = Jbar (u - J'q') + (I - Jbar J) a_0
tau = A q''_cmd + C(q,q') q' + g(q)
    = J^T Lambda (u - J'q') + C q' + g + N^T (tau_0 - A d_hat_q)

every model term from the controller's model (the ``task_dynamics`` input). ``d_hat_q`` is the
optional joint-space DOB estimate, acting only through the null space, so that (with an exact
model, J A^-1 N^T = 0) it leaves the task-space response to the task-space DOB and ISMC.
Discrete-time stability of the posture PD needs Kd T / A_min < 2 (PAPER.md; checked when the
scenario is loaded).
"""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from ..control_math import operational_space_acceleration
from .task_state import TaskDynamics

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

    Inputs ``task_dynamics`` (abstract TaskDynamics), ``u_command`` (m) [m/s^2] and, when
    ``joint_dob`` is set, ``joint_acceleration_disturbance_estimate`` (n) [rad/s^2]. Outputs
    ``joint_torque`` (n) [N m] and ``joint_acceleration_command`` (n) [rad/s^2, q''_cmd, for the
    joint DOB]. Stateless, direct feedthrough: the torque at a controller tick uses the state
    sampled at that tick (the zero-order hold is the plant's step or a ZeroOrderHold).
    """

    def __init__(self, n: int, m: int, *, posture: Optional[Sequence[float]],
                 stiffness=0.0, damping=0.0, joint_dob: bool = False):
        super().__init__()
        self.n, self.m = n, m
        self._posture = None if posture is None else np.asarray(posture, dtype=float)
        # Per-joint gains (a scalar is used for every joint).
        self._kp = np.broadcast_to(np.asarray(stiffness, dtype=float), (n,)).copy()
        self._kd = np.broadcast_to(np.asarray(damping, dtype=float), (n,)).copy()
        self._dyn = self.DeclareAbstractInputPort("task_dynamics",
                                                  AbstractValue.Make(TaskDynamics()))
        self._u = self.DeclareVectorInputPort("u_command", m)
        self._dhat = (self.DeclareVectorInputPort("joint_acceleration_disturbance_estimate", n)
                      if joint_dob else None)
        # q''_cmd is an output port (cached by Drake); the torque port reads it.
        self.DeclareVectorOutputPort("joint_torque", n, self._calc_tau)
        self._qdd = self.DeclareVectorOutputPort("joint_acceleration_command", n, self._calc_qdd)

    def _calc_qdd(self, context: Context, output: BasicVector) -> None:
        d: TaskDynamics = self._dyn.Eval(context)
        a0 = None
        if self._posture is not None:
            tau0 = -self._kp * posture_error(d.q, self._posture) - self._kd * d.v
            a0 = np.linalg.solve(d.M, tau0)
        if self._dhat is not None:
            dhat = self._dhat.Eval(context)
            a0 = -dhat if a0 is None else a0 - dhat
        output.SetFromVector(operational_space_acceleration(d.terms, self._u.Eval(context),
                                                            d.Jdot_v, a0))

    def _calc_tau(self, context: Context, output: BasicVector) -> None:
        d: TaskDynamics = self._dyn.Eval(context)
        output.SetFromVector(d.M @ self._qdd.Eval(context) + d.bias)
