"""Task state and task-space dynamics of the end effector, through the controller's own model.

One system computes, once per plant state, every model quantity the controller needs: x,
x' = J q', J, J'q', A(q), A^-1 (one LU inverse, shared by everything downstream),
C(q,q')q' + g(q) and Khatib's Lambda, Jbar. They are the value of the abstract
``task_dynamics`` output port, which Drake caches until the plant state changes (refilled in
place); the other outputs and the actuator read that cached value instead of recomputing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces_
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from drake_imp.control import stages as st
from drake_imp.control.control_math import (
    TaskSpaceTerms,
    orientation_error,
    task_space_terms_reference,
)

AXIS_INDEX = {"x": 0, "y": 1, "z": 2}
#: Rows of the task axes in Drake's spatial vectors [angular; translational].
SPATIAL_INDEX = {"rx": 0, "ry": 1, "rz": 2, "x": 3, "y": 4, "z": 5}
ROTATION_AXES = ("rx", "ry", "rz")
_ZEROS3 = np.zeros(3)
_ORIGIN = np.zeros(3)
_KV = JacobianWrtVariable.kV
_EYE3 = np.eye(3)
_NONE = np.zeros(0, dtype=np.int64)
_ZEROS0 = np.zeros(0)
#: The bound on tr(G) tr(G^-1) of G = J A^-1 J^T beyond which Lambda is floored
#: (control_math.spd_inverse's max_condition).
MAX_CONDITION = 1e4
_ROWS = {}


def row_index(rows, spatial: bool) -> np.ndarray:
    """The task axes' rows (axis_rows: a slice or a list) as an index array."""
    key = (("slice", rows.start, rows.stop) if isinstance(rows, slice) else
           ("list",) + tuple(rows)) + (spatial,)
    if key not in _ROWS:
        _ROWS[key] = np.arange(6 if spatial else 3, dtype=np.int64)[rows]
    return _ROWS[key]


def axis_rows(task_axes: Sequence[str]):
    """Row selector of the task axes: in a 3-vector (position-only tasks) or in a spatial
    6-vector [w; v] (tasks with rotation axes); a slice when contiguous (cheaper)."""
    index = SPATIAL_INDEX if any(a in ROTATION_AXES for a in task_axes) else AXIS_INDEX
    idx = [index[a] for a in task_axes]
    if idx == list(range(idx[0], idx[0] + len(idx))):
        return slice(idx[0], idx[0] + len(idx))
    return idx


class TaskDynamics:
    """Model quantities at one (q, v), n joints and m task axes:

        state = [q; v], q, v (n) [rad, rad/s];
        x, xdot (m) [m or rad, m/s or rad/s]; task_state = [x; xdot];
        M = A(q) (n x n) [kg m^2]; M_inv = A^-1 (None in the reference math, which solves);
        bias = C(q, q') q' + g(q) (n) [N m]; J (m x n); Jdot_v = J'q' (m) [m/s^2];
        Lambda = (J A^-1 J^T)^-1 (m x m) [kg]; Jbar = A^-1 J^T Lambda (n x m);
        tau_g (n) [N m]: Drake's gravity generalized force (-g(q)), when asked for, else
        empty.

    TaskSpaceModel's cached value, refilled in place when the plant state changes (no object
    is allocated per tick); read it through the ``task_dynamics`` port, do not keep it.
    """
    __slots__ = ("state", "q", "v", "x", "xdot", "task_state", "M", "M_inv", "bias", "J",
                 "Jdot_v", "Lambda", "Jbar", "tau_g")

    def __init__(self):
        for name in ("state", "q", "v", "x", "xdot", "task_state", "bias", "Jdot_v", "tau_g"):
            setattr(self, name, np.zeros(0))
        for name in ("M", "J", "Lambda", "Jbar"):
            setattr(self, name, np.zeros((0, 0)))
        self.M_inv = None

    @property
    def terms(self) -> TaskSpaceTerms:
        return TaskSpaceTerms(Lambda=self.Lambda, Jbar=self.Jbar, J=self.J)

    def solve_mass(self, b: np.ndarray) -> np.ndarray:
        """A^-1 b (with the shared inverse; an LU solve in the reference math)."""
        return np.linalg.solve(self.M, b) if self.M_inv is None else st.mat_vec(self.M_inv, b)


class ModelScratch:
    """What the fast path reuses every tick for one model plant (no per-tick allocation):
    a MultibodyForces, a zero acceleration, the world frame."""
    __slots__ = ("forces", "zero", "world")

    def __init__(self, plant: MultibodyPlant):
        self.forces = MultibodyForces_[float](plant)
        self.zero = np.zeros(plant.num_velocities())
        self.world = plant.world_frame()


@dataclass
class Orientation:
    """What rotation task axes need: which task components are rotations, and the base
    orientation R_base of the reference (R_d = exp(r_d) R_base, r_d from the reference)."""
    task_index: np.ndarray          # positions in the task vector of rx/ry/rz axes
    component: np.ndarray           # 0, 1, 2 for rx, ry, rz
    R_base: np.ndarray              # (3, 3)


def compute_task_dynamics(plant: MultibodyPlant, context: Context, frame, rows,
                          state: np.ndarray, reference_math: bool = False,
                          orientation: "Orientation | None" = None,
                          r_d: "np.ndarray | None" = None,
                          damping: "np.ndarray | None" = None,
                          out: "TaskDynamics | None" = None,
                          scratch: "ModelScratch | None" = None,
                          copy_state: bool = True, gravity: bool = False,
                          robot_gravity: bool = False) -> TaskDynamics:
    """Evaluate the model at ``state`` = [q; v] (writes ``context``; fills ``out`` in place
    when given, else a new TaskDynamics).

    Position-only tasks use the translational Jacobian; with rotation axes (``orientation``)
    the spatial-velocity Jacobian [w; v] and the bias spatial acceleration. For a rotation axis
    the task coordinate is x = r_d + log(R R_d^T), so that x - x_d is exactly the SO(3) error
    (``r_d``: the reference's rotation vector, one per rotation axis). ``damping``: joint
    damping D [N m s/rad] that the model compensates (bias += D v). ``scratch``: the
    ModelScratch of ``plant``; then the bias is one inverse dynamics with the context's
    force elements, C v - g + D_ctx v, where D_ctx is the joint damping *in the context*
    (TaskSpaceModel sets it to the compensated D; ``damping`` is not read). ``copy_state``:
    False when ``state`` is a fresh array the result may keep (an input port's Eval).
    ``gravity``: also fill tau_g (Drake's gravity generalized force, from the kinematics
    already computed at this state). ``robot_gravity``: the bias in the torque a robot that
    adds its own gravity compensation is commanded, C v + D v, and tau_g zeros
    (model_quantities).

    Lambda and Jbar: one inverse A^-1 per state (pydrake.math.inv, Eigen's LU), shared with
    the blocks downstream; ``reference_math``: the straightforward Cholesky/eigen computation
    (task_space_terms_reference), no A^-1 kept.
    """
    d = TaskDynamics() if out is None else out
    n = len(state) // 2
    if copy_state:
        state = np.array(state, dtype=float)     # own copy: q and v are views of it
    q, v = state[:n], state[n:]
    if not math.isfinite(float(state.sum())):   # Drake would abort the process (DRAKE_DEMAND)
        raise RuntimeError("the controller's estimated state is not finite")
    if reference_math:
        plant.SetPositionsAndVelocities(context, state)
        world, origin = plant.world_frame(), _ORIGIN
        M = plant.CalcMassMatrix(context)
        bias = plant.CalcBiasTerm(context)
        g = None if robot_gravity else plant.CalcGravityGeneralizedForces(context)
        if g is not None:
            bias = bias - g
        if damping is not None:
            bias += damping * v
        if orientation is None:
            x = plant.CalcPointsPositions(context, frame, origin, world)[rows, 0]
            J = plant.CalcJacobianTranslationalVelocity(context, _KV, frame, origin, world,
                                                        world)[rows]
            Jdv = plant.CalcBiasTranslationalAcceleration(context, _KV, frame, origin, world,
                                                          world)[rows, 0]
        else:
            X = plant.CalcRelativeTransform(context, world, frame).GetAsMatrix34()   # [R p]
            J = plant.CalcJacobianSpatialVelocity(context, _KV, frame, origin, world,
                                                  world)[rows]
            Jdv = plant.CalcBiasSpatialAcceleration(context, _KV, frame, origin, world,
                                                    world).get_coeffs()[rows]     # [w; v]
            x = np.concatenate((_ZEROS3, X[:, 3]))[rows]
            full = np.zeros(3)
            full[orientation.component] = r_d
            e = orientation_error(X[:, :3], full, orientation.R_base)
            x[orientation.task_index] = r_d + e[orientation.component]
        xdot = J.dot(v)
        t = task_space_terms_reference(M, J)
        d.M_inv, d.Lambda, d.Jbar = None, t.Lambda, t.Jbar
        tau_g = np.zeros(n) if robot_gravity else g if gravity else _ZEROS0
    else:       # pydrake's quantities, then the compiled model stage
        M, bias, tau_g, p, R, Jf, Jdvf = model_quantities(
            plant, context, frame, state, orientation is not None, scratch, damping, gravity,
            robot_gravity)
        o = orientation
        x, xdot, J, Jdv, d.M_inv, d.Lambda, d.Jbar = st.task_model(
            M, p, R, Jf, Jdvf, v, o is not None, row_index(rows, o is not None),
            _NONE if o is None else o.task_index, _NONE if o is None else o.component,
            _ZEROS0 if o is None else np.asarray(r_d, dtype=float),
            _EYE3 if o is None else o.R_base, MAX_CONDITION)
    d.state, d.q, d.v, d.x, d.xdot = state, q, v, x, xdot
    d.task_state = np.concatenate((x, xdot))
    d.M, d.bias, d.J, d.Jdot_v = M, bias, J, Jdv
    d.tau_g = tau_g
    return d


#: How a tick finishes the bias from model_calls' C q' (bias_mode): as given (an inverse
#: dynamics with the context's force elements), C q' - tau_g, or C q' (the robot's torque
#: space); each + D q' where the model has joint damping.
BIAS_GIVEN, BIAS_LESS_GRAVITY, BIAS_ROBOT_SPACE = 0, 1, 2


def bias_mode(scratch: "ModelScratch | None", gravity: bool, robot_gravity: bool) -> int:
    """model_calls' bias: BIAS_GIVEN, BIAS_LESS_GRAVITY or BIAS_ROBOT_SPACE."""
    if scratch is not None and not gravity and not robot_gravity:
        return BIAS_GIVEN
    return BIAS_ROBOT_SPACE if robot_gravity else BIAS_LESS_GRAVITY


def model_calls(plant: MultibodyPlant, context: Context, frame, state: np.ndarray,
                spatial: bool, scratch: "ModelScratch | None" = None, gravity: bool = False,
                robot_gravity: bool = False, mode: "int | None" = None):
    """The pydrake calls of model_quantities, their values as pydrake gives them: (A(q), the
    bias before it is finished (bias_mode, or ``mode`` where the caller has it: C q' from
    CalcBiasTerm, or the inverse dynamics that is the bias), tau_g (empty unless wanted;
    zeros in the robot's torque space), the hand's pose [R p] (3 x 4; ``spatial``) or
    position (3 x 1), its Jacobian and J'q', all rows). The robot loop finishes them in its
    compiled tick (stages.loop_tick)."""
    plant.SetPositionsAndVelocities(context, state)
    world = plant.world_frame() if scratch is None else scratch.world
    origin = _ORIGIN
    M = plant.CalcMassMatrix(context)
    if mode is None:
        mode = bias_mode(scratch, gravity, robot_gravity)
    if mode == BIAS_GIVEN:
        plant.CalcForceElementsContribution(context, scratch.forces)  # gravity, joint damping
        tau_g, bias = _ZEROS0, plant.CalcInverseDynamics(context, scratch.zero, scratch.forces)
    elif mode == BIAS_ROBOT_SPACE:
        tau_g, bias = np.zeros(len(state) // 2), plant.CalcBiasTerm(context)
    else:               # tau_g is wanted too: two calls, not three
        tau_g, bias = plant.CalcGravityGeneralizedForces(context), plant.CalcBiasTerm(context)
    if not spatial:
        X = plant.CalcPointsPositions(context, frame, origin, world)
        Jf = plant.CalcJacobianTranslationalVelocity(context, _KV, frame, origin, world, world)
        Jdvf = plant.CalcBiasTranslationalAcceleration(context, _KV, frame, origin, world,
                                                       world)[:, 0]
    else:
        X = plant.CalcRelativeTransform(context, world, frame).GetAsMatrix34()   # [R p]
        Jf = plant.CalcJacobianSpatialVelocity(context, _KV, frame, origin, world, world)
        Jdvf = plant.CalcBiasSpatialAcceleration(context, _KV, frame, origin, world,
                                                 world).get_coeffs()          # [w; v]
    return M, bias, tau_g, X, Jf, Jdvf


def model_quantities(plant: MultibodyPlant, context: Context, frame, state: np.ndarray,
                     spatial: bool, scratch: "ModelScratch | None" = None,
                     damping: "np.ndarray | None" = None, gravity: bool = False,
                     robot_gravity: bool = False):
    """pydrake's model quantities at ``state`` (written into ``context``), as few calls as
    give them (model_calls): (A(q), C q' - g + D q', tau_g (empty unless ``gravity``), the
    hand's position p and orientation R (identity unless ``spatial``), its Jacobian and
    J'q', all rows: translational (3), or ``spatial`` [w; v] (6)). With ``scratch`` and no
    ``gravity`` the bias is one inverse dynamics with the context's force elements (gravity,
    the joint damping set in it); else C q' - tau_g + D q' with ``damping`` D.
    ``robot_gravity``: in the torque a robot that adds its own gravity compensation is
    commanded (a Franka's): the bias C q' + D q' (no -tau_g) and tau_g zeros, not computed
    (one inverse dynamics less)."""
    mode = bias_mode(scratch, gravity, robot_gravity)
    M, bias, tau_g, X, Jf, Jdvf = model_calls(plant, context, frame, state, spatial, scratch,
                                              gravity, robot_gravity, mode)
    if mode != BIAS_GIVEN:          # the robot loop's compiled call finishes it the same way
        bias = st.finish_bias(bias, tau_g, _ZEROS0 if damping is None else damping, state,
                              mode)
    if not spatial:
        return M, bias, tau_g, X[:, 0], _EYE3, Jf, Jdvf
    return M, bias, tau_g, X[:, 3], X[:, :3].copy(), Jf, Jdvf   # p: a contiguous column


class TaskSpaceModel(LeafSystem):
    """Input ``plant_state`` (2n). Outputs ``task_state`` (2m: x [m or rad], x' [m/s or
    rad/s]), ``task_velocity`` (m) and the abstract ``task_dynamics`` (TaskDynamics);
    with ``gravity_output``, also ``gravity_generalized_force`` (n) [N m]: Drake's tau_g(q) of
    the model, from the same evaluation (no second kinematics pass).

    Rotation axes (rx, ry, rz: about the world axes) add an input ``reference`` (3m, only the
    rotation vectors r_d of the rotation axes are read): the task coordinate of a rotation axis
    is r_d + log(R R_d^T), R_d = exp(r_d) R_base, so downstream blocks see x - x_d = the SO(3)
    error. ``orientation_base``: R_base (3 x 3), default the frame's orientation at the
    context's positions.

    Owns the controller's model plant and its context; never reads the simulated plant.
    ``reference_math``: use the straightforward Cholesky/eigen computation of Lambda and
    C v - g from CalcBiasTerm and the gravity forces.
    ``robot_gravity``: the bias in the torque a robot that adds its own gravity compensation
    is commanded, C v + D v (compute_task_dynamics), no gravity output.
    ``damping``: per-joint damping D that the model compensates (bias += D v), or None. The
    context's joint damping is set to it (0 where None), so that the fast path's single
    inverse dynamics with the force elements compensates exactly that.
    """

    def __init__(self, model: MultibodyPlant, model_context: Context, end_effector_frame: str,
                 task_axes: Sequence[str], reference_math: bool = False,
                 orientation_base: "np.ndarray | None" = None,
                 damping: "np.ndarray | None" = None, gravity_output: bool = False,
                 robot_gravity: bool = False):
        super().__init__()
        self._plant = model
        self._ctx = model_context
        self._frame = model.GetFrameByName(end_effector_frame)
        self._rows = self.rows = axis_rows(task_axes)
        self.end_effector_frame = end_effector_frame
        self._reference_math = reference_math
        #: The bias in the torque a robot that adds its own gravity compensation is
        #: commanded (C v + D v; compute_task_dynamics' robot_gravity).
        self.robot_gravity = bool(robot_gravity)
        n = self.n = model.num_velocities()
        m = self.m = len(task_axes)
        self._input = self.DeclareVectorInputPort("plant_state", 2 * n)
        state = {self._input.ticket()}
        self._damping = None if damping is None or not np.any(damping) else np.asarray(
            damping, dtype=float)
        D = np.zeros(n) if self._damping is None else self._damping
        for i in model.GetJointIndices():
            joint = model.get_joint(i)
            if joint.num_velocities() > 0:
                k = joint.velocity_start()
                joint.SetDampingVector(model_context, D[k:k + joint.num_velocities()])
        self._scratch = None if reference_math else ModelScratch(model)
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
        self._gravity = gravity_output
        if gravity_output:
            self.DeclareVectorOutputPort("gravity_generalized_force", n, self._calc_gravity,
                                         prerequisites_of_calc=state)

    def evaluate(self, state: np.ndarray, reference: "np.ndarray | None", out: TaskDynamics,
                 copy_state: bool = False) -> TaskDynamics:
        """compute_task_dynamics with this block's model, context and settings (fills
        ``out``); ``reference`` (3m) is read for rotation axes only."""
        r_d = None
        if self.orientation is not None:
            r_d = reference[self.orientation.task_index]
        return compute_task_dynamics(self._plant, self._ctx, self._frame, self._rows, state,
                                     self._reference_math, self.orientation, r_d,
                                     self._damping, out=out, scratch=self._scratch,
                                     copy_state=copy_state, gravity=self._gravity,
                                     robot_gravity=self.robot_gravity)

    def _calc_dynamics(self, context: Context, value: AbstractValue) -> None:
        self.evaluate(self._input.Eval(context),
                      None if self.orientation is None else self._ref.Eval(context),
                      value.get_mutable_value())

    def dynamics(self, context: Context) -> TaskDynamics:
        """The cached TaskDynamics of the current plant state."""
        return self._dyn.Eval(context)

    def _calc_task_state(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._dyn.Eval(context).task_state)

    def _calc_gravity(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._dyn.Eval(context).tau_g)

    def _calc_task_velocity(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._dyn.Eval(context).xdot)
