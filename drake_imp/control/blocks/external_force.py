"""What a measured external wrench F_ext (task axes) does, for force-aware control.

    lambda_inv_f = Lambda^-1 F = J A^-1 J^T F     the task acceleration F causes [m/s^2]
    target_inv_f = M_d^-1 F                       the one the target impedance wants
    u_force      = (M_d^-1 - Lambda^-1) F         what u must add for a target inertia M_d
Every model term is the controller's (``task_dynamics``).
"""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from drake_imp.control import stages as st
from drake_imp.control.blocks.task_state import TaskDynamics


class ExternalForceAcceleration(LeafSystem):
    """Inputs ``task_dynamics`` (abstract), ``external_wrench`` (m) [N, N m]. Outputs
    ``lambda_inv_f`` (m), and with ``target_inertia`` M_d (m values) ``target_inv_f`` and
    ``u_force`` (m)."""

    def __init__(self, m: int, target_inertia: Optional[Sequence[float]] = None):
        super().__init__()
        self._dyn = self.DeclareAbstractInputPort("task_dynamics",
                                                  AbstractValue.Make(TaskDynamics()))
        self._f = self.DeclareVectorInputPort("external_wrench", m)
        self._a = self.DeclareVectorOutputPort("lambda_inv_f", m, self._calc_lambda)
        self._md = None if target_inertia is None else np.asarray(target_inertia, dtype=float)
        if self._md is not None:
            self.DeclareVectorOutputPort("target_inv_f", m, self._calc_target)
            self.DeclareVectorOutputPort("u_force", m, self._calc_u)

    def _calc_lambda(self, context: Context, output: BasicVector) -> None:
        d: TaskDynamics = self._dyn.Eval(context)
        f = self._f.Eval(context)
        output.SetFromVector(st.mat_vec(d.J, d.solve_mass(st.mat_t_vec(d.J, f))))

    def _calc_target(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._f.Eval(context) / self._md)

    def _calc_u(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._f.Eval(context) / self._md - self._a.Eval(context))
