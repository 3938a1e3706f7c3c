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

from ..control_math import (TaskSpaceTerms, orientation_error, task_space_terms,
                            task_space_terms_reference)

AXIS_INDEX = {"x": 0, "y": 1, "z": 2}
#: Rows of the task axes in Drake's spatial vectors [angular; translational].
SPATIAL_INDEX = {"rx": 0, "ry": 1, "rz": 2, "x": 3, "y": 4, "z": 5}
ROTATION_AXES = ("rx", "ry", "rz")


def axis_rows(task_axes: Sequence[str]):
    """Row selector of the task axes: in a 3-vector (position-only tasks) or in a spatial
    6-vector [w; v] (tasks with rotation axes); a slice when contiguous (cheaper)."""
    index = SPATIAL_INDEX if any(a in ROTATION_AXES for a in task_axes) else AXIS_INDEX
    idx = [index[a] for a in task_axes]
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


@dataclass
class Orientation:
    """What rotation task axes need: which task components are rotations, and the base
    orientation R_base of the reference (R_d = exp(r_d) R_base, r_d from the reference)."""
    task_index: np.ndarray          # positions in the task vector of rx/ry/rz axes
    component: np.ndarray           # 0, 1, 2 for rx, ry, rz
    R_base: np.ndarray              # (3, 3)


def compute_task_dynamics(plant: MultibodyPlant, context: Context, frame, rows,
                          state: np.ndarray, terms=task_space_terms,
                          orientation: "Orientation | None" = None,
                          r_d: "np.ndarray | None" = None,
                          damping: "np.ndarray | None" = None) -> TaskDynamics:
    """Evaluate the model at ``state`` = [q; v] (writes ``context``).

    Position-only tasks use the translational Jacobian; with rotation axes (``orientation``)
    the spatial-velocity Jacobian [w; v] and the bias spatial acceleration. For a rotation axis
    the task coordinate is x = r_d + log(R R_d^T), so that x - x_d is exactly the SO(3) error
    (``r_d``: the reference's rotation vector, one per rotation axis). ``damping``: joint
    damping D [N m s/rad] that the model compensates (bias += D v)."""
    n = len(state) // 2
    q, v = state[:n].copy(), state[n:].copy()
    plant.SetPositionsAndVelocities(context, state)
    world = plant.world_frame()
    origin = np.zeros(3)
    M = plant.CalcMassMatrix(context)
    bias = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
    if damping is not None:
        bias = bias + damping * v
    if orientation is None:
        p = plant.CalcPointsPositions(context, frame, origin, world)[:, 0]
        Jfull = plant.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kV, frame,
                                                        origin, world, world)
        Jdv = plant.CalcBiasTranslationalAcceleration(context, JacobianWrtVariable.kV, frame,
                                                      origin, world, world)[:, 0]
        J = Jfull[rows]
        return TaskDynamics(q=q, v=v, x=p[rows], xdot=J @ v, M=M, bias=bias, J=J,
                            Jdot_v=Jdv[rows], terms=terms(M, J))
    X = plant.CalcRelativeTransform(context, world, frame)
    Jfull = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, frame, origin,
                                              world, world)
    A = plant.CalcBiasSpatialAcceleration(context, JacobianWrtVariable.kV, frame, origin,
                                          world, world)
    Jdv = np.concatenate([A.rotational(), A.translational()])
    pose = np.concatenate([np.zeros(3), X.translation()])
    x = pose[rows].copy()
    full = np.zeros(3)
    full[orientation.component] = r_d
    e = orientation_error(X.rotation().matrix(), full, orientation.R_base)
    x[orientation.task_index] = r_d + e[orientation.component]
    J = Jfull[rows]
    return TaskDynamics(q=q, v=v, x=x, xdot=J @ v, M=M, bias=bias, J=J, Jdot_v=Jdv[rows],
                        terms=terms(M, J))


class TaskSpaceModel(LeafSystem):
    """Input ``plant_state`` (2n). Outputs ``task_state`` (2m: x [m or rad], x' [m/s or
    rad/s]), ``task_velocity`` (m) and the abstract ``task_dynamics`` (TaskDynamics).

    Rotation axes (rx, ry, rz: about the world axes) add an input ``reference`` (3m, only the
    rotation vectors r_d of the rotation axes are read): the task coordinate of a rotation axis
    is r_d + log(R R_d^T), R_d = exp(r_d) R_base, so downstream blocks see x - x_d = the SO(3)
    error. ``orientation_base``: R_base (3 x 3), default the frame's orientation at the
    context's positions.

    Owns the controller's model plant and its context; never reads the simulated plant.
    ``reference_math``: use the straightforward Cholesky/eigen computation of Lambda.
    ``damping``: per-joint damping D that the model compensates (bias += D v), or None.
    """

    def __init__(self, model: MultibodyPlant, model_context: Context, end_effector_frame: str,
                 task_axes: Sequence[str], reference_math: bool = False,
                 orientation_base: "np.ndarray | None" = None,
                 damping: "np.ndarray | None" = None):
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
        self._damping = None if damping is None or not np.any(damping) else np.asarray(
            damping, dtype=float)
        rot = [i for i, a in enumerate(task_axes) if a in ROTATION_AXES]
        self.orientation = None
        if rot:
            if orientation_base is None:
                orientation_base = model.CalcRelativeTransform(
                    model_context, model.world_frame(), self._frame).rotation().matrix()
            self.orientation = Orientation(
                task_index=np.array(rot), component=np.array(
                    [ROTATION_AXES.index(task_axes[i]) for i in rot]),
                R_base=np.asarray(orientation_base, dtype=float))
            self._ref = self.DeclareVectorInputPort("reference", 3 * m)
            state.add(self._ref.ticket())
        self.DeclareVectorOutputPort("task_state", 2 * m, self._calc_task_state,
                                     prerequisites_of_calc=state)
        self.DeclareVectorOutputPort("task_velocity", m, self._calc_task_velocity,
                                     prerequisites_of_calc=state)
        self._dyn = self.DeclareAbstractOutputPort(
            "task_dynamics", lambda: AbstractValue.Make(TaskDynamics()), self._calc_dynamics,
            prerequisites_of_calc=state)

    def _calc_dynamics(self, context: Context, value: AbstractValue) -> None:
        r_d = None
        if self.orientation is not None:
            r_d = self._ref.Eval(context)[self.orientation.task_index]
        value.set_value(compute_task_dynamics(self._plant, self._ctx, self._frame, self._rows,
                                              self._input.Eval(context), self._terms,
                                              self.orientation, r_d, self._damping))

    def dynamics(self, context: Context) -> TaskDynamics:
        """The cached TaskDynamics of the current plant state."""
        return self._dyn.Eval(context)

    def _calc_task_state(self, context: Context, output: BasicVector) -> None:
        d = self.dynamics(context)
        output.SetFromVector(np.concatenate([d.x, d.xdot]))

    def _calc_task_velocity(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.dynamics(context).xdot)
