"""Task state and task-space dynamics of the end effector, through the controller's own model.

One system computes, once per plant state, every model quantity the controller needs: x,
x' = J q', J, J'q', A(q), C(q,q')q' + g(q) and Khatib's Lambda, Jbar. They are the value of the
abstract ``task_dynamics`` output port, which Drake caches until the plant state changes; the
other outputs and the actuator read that cached value instead of recomputing.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from ..control_math import TaskSpaceTerms, task_space_terms, task_space_terms_reference

AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


def axis_rows(task_axes: Sequence[str]):
    """Row selector of the task axes in a 3-vector: a slice when contiguous (cheaper)."""
    idx = [AXIS_INDEX[a] for a in task_axes]
    if idx == list(range(idx[0], idx[0] + len(idx))):
        return slice(idx[0], idx[0] + len(idx))
    return idx


@dataclass
class TaskDynamics:
    """Model quantities at one (q, v); shapes for n joints and m task axes."""
    q: np.ndarray = field(default_factory=lambda: np.zeros(0))       # (n,) rad
    v: np.ndarray = field(default_factory=lambda: np.zeros(0))       # (n,) rad/s
    x: np.ndarray = field(default_factory=lambda: np.zeros(0))       # (m,) m
    xdot: np.ndarray = field(default_factory=lambda: np.zeros(0))    # (m,) m/s
    M: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (n, n) kg m^2
    bias: np.ndarray = field(default_factory=lambda: np.zeros(0))    # (n,) C q' + g [N m]
    J: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (m, n) m
    Jdot_v: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (m,) m/s^2
    terms: TaskSpaceTerms | None = None


def compute_task_dynamics(plant: MultibodyPlant, context: Context, frame, rows: Sequence[int],
                          state: np.ndarray, terms=task_space_terms) -> TaskDynamics:
    """Evaluate the model at ``state`` = [q; v] (writes ``context``)."""
    n = len(state) // 2
    q, v = state[:n].copy(), state[n:].copy()
    plant.SetPositionsAndVelocities(context, state)
    world = plant.world_frame()
    origin = np.zeros(3)
    p = plant.CalcPointsPositions(context, frame, origin, world)[:, 0]
    Jfull = plant.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kV, frame,
                                                    origin, world, world)
    Jdv = plant.CalcBiasTranslationalAcceleration(context, JacobianWrtVariable.kV, frame,
                                                  origin, world, world)[:, 0]
    M = plant.CalcMassMatrix(context)
    bias = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
    J = Jfull[rows]
    return TaskDynamics(q=q, v=v, x=p[rows], xdot=J @ v, M=M, bias=bias, J=J,
                        Jdot_v=Jdv[rows], terms=terms(M, J))


class TaskSpaceModel(LeafSystem):
    """Input ``plant_state`` (2n). Outputs ``task_state`` (2m: x [m], x' [m/s]),
    ``task_velocity`` (m) and the abstract ``task_dynamics`` (TaskDynamics).

    Owns the controller's model plant and its context; never reads the simulated plant.
    ``reference_math``: use the straightforward Cholesky/eigen computation of Lambda.
    """

    def __init__(self, model: MultibodyPlant, model_context: Context, end_effector_frame: str,
                 task_axes: Sequence[str], reference_math: bool = False):
        super().__init__()
        self._plant = model
        self._ctx = model_context
        self._frame = model.GetFrameByName(end_effector_frame)
        self._rows = self.rows = axis_rows(task_axes)
        self.end_effector_frame = end_effector_frame
        self._terms = task_space_terms_reference if reference_math else task_space_terms
        n = self.n = model.num_velocities()
        m = self.m = len(task_axes)
        self._input = self.DeclareVectorInputPort("plant_state", 2 * n)
        state = {self._input.ticket()}
        self.DeclareVectorOutputPort("task_state", 2 * m, self._calc_task_state,
                                     prerequisites_of_calc=state)
        self.DeclareVectorOutputPort("task_velocity", m, self._calc_task_velocity,
                                     prerequisites_of_calc=state)
        self._dyn = self.DeclareAbstractOutputPort(
            "task_dynamics", lambda: AbstractValue.Make(TaskDynamics()), self._calc_dynamics,
            prerequisites_of_calc=state)

    def _calc_dynamics(self, context: Context, value: AbstractValue) -> None:
        value.set_value(compute_task_dynamics(self._plant, self._ctx, self._frame, self._rows,
                                              self._input.Eval(context), self._terms))

    def dynamics(self, context: Context) -> TaskDynamics:
        """The cached TaskDynamics of the current plant state."""
        return self._dyn.Eval(context)

    def _calc_task_state(self, context: Context, output: BasicVector) -> None:
        d = self.dynamics(context)
        output.SetFromVector(np.concatenate([d.x, d.xdot]))

    def _calc_task_velocity(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.dynamics(context).xdot)
