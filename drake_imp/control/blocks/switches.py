"""Run-time switches of the controller (a live session turns parts on and off)."""
from __future__ import annotations

from pydrake.systems.framework import BasicVector, Context, LeafSystem

#: Entries of the controller's ``switches`` input.
SWITCHES = ("dob", "ismc", "force_aware")


class SwitchGate(LeafSystem):
    """Input ``signal`` (m) and ``switches`` (3, SWITCHES, 0 or 1); output ``gated`` (m) =
    signal when switches[index] is on, else 0."""

    def __init__(self, m: int, switch: str):
        super().__init__()
        self._k = SWITCHES.index(switch)
        self._x = self.DeclareVectorInputPort("signal", m)
        self._s = self.DeclareVectorInputPort("switches", len(SWITCHES))
        self.DeclareVectorOutputPort("gated", m, self._calc)

    def _calc(self, context: Context, output: BasicVector) -> None:
        on = self._s.Eval(context)[self._k] > 0.5
        output.SetFromVector(self._x.Eval(context) * (1.0 if on else 0.0))
