"""The task-error clip (controller.limits.task_error): x_d* = x - sat_c(x - x_d)."""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from drake_imp.control.control_math import clip_reference


class ReferenceClip(LeafSystem):
    """Inputs ``task_state`` (2m: x, x') and ``reference`` (3m: x_d, x_d', x_d''); output
    ``reference`` (3m): x_d moved to within ``clip`` c (m, per task axis [m or rad]) of x,
    x_d' and x_d'' unchanged. Downstream, the impedance law and the ISMC see e = sat_c(e):
    a reference that jumps pulls the hand with at most K c."""

    def __init__(self, clip):
        super().__init__()
        self.clip = np.asarray(clip, dtype=float)
        m = self.m = len(self.clip)
        self._state = self.DeclareVectorInputPort("task_state", 2 * m)
        self._ref = self.DeclareVectorInputPort("reference", 3 * m)
        self.DeclareVectorOutputPort("reference", 3 * m, self._calc)

    def _calc(self, context: Context, output: BasicVector) -> None:
        x = self._state.Eval(context)[:self.m]
        output.SetFromVector(clip_reference(x, self._ref.Eval(context), self.clip))
