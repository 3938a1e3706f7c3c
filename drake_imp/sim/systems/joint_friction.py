"""Joint friction of the simulated robot (plant only, unknown to the controller)."""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, LeafSystem


def friction_torque(v: np.ndarray, viscous: np.ndarray, coulomb: np.ndarray,
                    stribeck_velocity: float) -> np.ndarray:
    """tau_f = -(b v + c tanh(v / v_s)) [N m]: viscous plus a smooth Coulomb term."""
    return -(viscous * v + coulomb * np.tanh(v / stribeck_velocity))


class JointFriction(LeafSystem):
    """Input ``plant_state`` (2n); output ``joint_torque`` (n) = friction_torque(q'), to be
    summed into the plant's applied_generalized_force. Viscous b [N m s/rad], Coulomb c
    [N m] per joint, Stribeck velocity v_s [rad/s]."""

    def __init__(self, n: int, viscous, coulomb, stribeck_velocity: float = 0.01):
        super().__init__()
        self.n = n
        self._b = np.broadcast_to(np.asarray(viscous, dtype=float), (n,)).copy()
        self._c = np.broadcast_to(np.asarray(coulomb, dtype=float), (n,)).copy()
        self._vs = float(stribeck_velocity)
        self._x = self.DeclareVectorInputPort("plant_state", 2 * n)
        self.DeclareVectorOutputPort("joint_torque", n, self._calc)

    def _calc(self, context: Context, output: BasicVector) -> None:
        v = self._x.Eval(context)[self.n:]
        output.SetFromVector(friction_torque(v, self._b, self._c, self._vs))
