"""RobustImpedanceController: the whole controller as one Drake Diagram, to put in any diagram.

    estimated_state ─► task_model ─task_state─► impedance_law ─u_nominal──────┐
    reference ───────► impedance_law, tracking_error ─► ismc (z) ─u_ismc─────►├ u_sum ─u─►
    task_state ─x'─► dob (Q filter) ─(-)d_hat─────────────────────────────────┘
    u, task_dynamics ─► task_space_actuator ─generalized_force─► B^+ ─actuation─►
    estimated_state ─q'─► joint_dob ◄─q''_cmd (through the null space)

It is used like Drake's ``InverseDynamicsController``: built from a MultibodyPlant (the
controller's *model* of the robot), it reads ``estimated_state`` [q; v] and ``reference``
[x_d; x_d'; x_d''] and outputs ``generalized_force`` (tau, in the model's *velocity* order)
and ``actuation`` (u = B^+ tau, in the model's *actuator* order: what a MultibodyPlant's
actuation input port takes). The two orders differ for many published URDFs (actuators
declared in another order than the tree's joints); connect ``actuation`` to a plant's
``actuation`` input, never ``generalized_force``. Every block is a LeafSystem (or a small C++
diagram) of ``drake_imp.control.blocks``; ``GetSubsystemByName`` returns them.
"""
from typing import Dict, Optional, Sequence

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem, System
from pydrake.systems.primitives import (
    Adder,
    ConstantVectorSource,
    Demultiplexer,
    Gain,
    MatrixGain,
    Multiplexer,
    ZeroOrderHold,
)

from drake_imp.control.blocks.collision import (
    REACTION_FIELDS,
    STATE_FIELDS,
    CollisionMonitor,
    ImpedanceSoftening,
    ReactionGate,
    StopOverride,
    normal_reaction,
)
from drake_imp.control.blocks.dob import JOINT_PORTS, DisturbanceObserver, make_disturbance_observer
from drake_imp.control.blocks.driver_model import DriverTorque, lowpass_coefficient
from drake_imp.control.blocks.external_force import ExternalForceAcceleration
from drake_imp.control.blocks.impedance import GainGuard, ImpedanceLaw
from drake_imp.control.blocks.ismc import IntegralSlidingMode, make_integral_sliding_mode
from drake_imp.control.blocks.reference_clip import ReferenceClip
from drake_imp.control.blocks.switches import SwitchGate
from drake_imp.control.blocks.tank import EnergyTank
from drake_imp.control.blocks.task_space_actuator import TaskSpaceActuator, make_task_space_actuator
from drake_imp.control.blocks.task_state import (
    SPATIAL_INDEX,
    TaskSpaceModel,
    axis_rows,
    compute_task_dynamics,
)
from drake_imp.control.blocks.torque_limits import AppliedAcceleration, TorqueLimiter
from drake_imp.control.blocks.tracking_error import make_tracking_error, tracking_error_matrix
from drake_imp.control.config import (
    ControllerConfig,
    check_controller_config,
    impedance_axes,
    nullspace_gains,
    per_item,
)
from drake_imp.control.control_math import impedance_gain_matrix
from drake_imp.control.model_errors import apply_model_errors

IMPLEMENTATIONS = ("fast", "reference", "fused")

#: Output ports: name -> what it carries (size in terms of n joints, m task axes).
OUTPUT_PORTS = {
    "actuation": "nu: u = B^+ tau [N m], in the model's actuator order (JointActuatorIndex): "
                 "connect it to a plant's actuation input",
    "generalized_force": "n: tau [N m], generalized forces in the model's velocity order",
    "task_state": "2m: [x; x'] of the end-effector frame on the task axes [m, m/s]",
    "u_nominal": "m: impedance law u_nom = x_d'' - B e' - K e [m/s^2]",
    "u": "m: total task acceleration command u = u_nom + u_ismc - d_hat [m/s^2]",
    "disturbance_estimate": "m: task DOB estimate d_hat [m/s^2] (0 without a DOB)",
    "sliding_variable": "m: velocity half of the ISMC sliding variable s2 [m/s] (0 without)",
    "u_ismc": "m: sliding-mode term [m/s^2] (0 without an ISMC)",
    "joint_disturbance_estimate": "n: joint DOB estimate [rad/s^2] (0 without)",
    "generalized_force_raw": "n: tau before clipping to torque_limits [N m], velocity order "
                             "(= generalized_force without limits)",
    "saturation": "n: 1 where the torque was clipped this tick, else 0 (velocity order)",
    "collision_state": "4: collision (0/1, latched until release), detections so far, time "
                       "of the first [s] (-1 before), max_i |e_i| / threshold_i (0 without "
                       "a monitor)",
    "collision_residual": "n: e = r - b, the fast part of the external torque estimate that "
                          "the thresholds judge [N m] (0 without a monitor)",
    "external_torque_estimate": "n: r, the momentum observer's external joint torque, minus "
                                "J^T F of the F/T sensor [N m] (0 without a monitor)",
    "collision_joints": "n: 1 on the joints that carry the contact during a collision",
    "reaction": "4 + 2n: the task DOB / ISMC gate, impedance stiffness scale, stop, reseat "
                "(1, 1, 0, 0 when normal), then n joint-DOB gates and n posture stiffness "
                "scales (1 when normal)",
}


def joint_damping(plant: MultibodyPlant) -> np.ndarray:
    """Per-velocity joint damping D [N m s/rad] of the plant's (default) joints."""
    D = np.zeros(plant.num_velocities())
    for i in plant.GetJointIndices():
        j = plant.get_joint(i)
        if j.num_velocities() > 0:
            D[j.velocity_start():j.velocity_start() + j.num_velocities()] = \
                j.default_damping_vector()
    return D


def joint_name(plant: MultibodyPlant, velocity_index: int) -> str:
    for i in plant.GetJointIndices():
        j = plant.get_joint(i)
        if j.velocity_start() <= velocity_index < j.velocity_start() + j.num_velocities():
            return j.name()
    return str(velocity_index)


def actuation_pseudoinverse(plant: MultibodyPlant) -> np.ndarray:
    """B^+ (n x n) of the plant's actuation matrix B (tau = B u, checked square and invertible
    by check_model_plant): maps generalized forces in velocity order to actuation in actuator
    order. For the usual URDF (B a permutation) it is B^T, exactly; else B^-1. (Drake's
    MakeActuationMatrixPseudoinverse gives the same but needs scipy.)"""
    B = np.asarray(plant.MakeActuationMatrix(), dtype=float)
    permutation = (np.isin(B, (0.0, 1.0)).all() and (B.sum(axis=0) == 1).all()
                   and (B.sum(axis=1) == 1).all())
    return B.T.copy() if permutation else np.linalg.inv(B)


class GravityTorque(LeafSystem):
    """Input ``plant_state`` [q; v]; output ``gravity_generalized_force`` (n): sign tau_g(q)
    of the plant in the given context (Drake's sign: the generalized force gravity applies,
    so sign = -1 gives the torque that compensates it) [N m]."""

    def __init__(self, plant: MultibodyPlant, context, sign: float = 1.0):
        super().__init__()
        self._plant, self._ctx, self._sign = plant, context.Clone(), float(sign)
        self._nq = plant.num_positions()
        self.DeclareVectorInputPort("plant_state", plant.num_positions() +
                                    plant.num_velocities())
        self.DeclareVectorOutputPort("gravity_generalized_force", plant.num_velocities(),
                                     self._calc)

    def _calc(self, context, output) -> None:
        q = self.get_input_port().Eval(context)[:self._nq]
        self._plant.SetPositions(self._ctx, q)
        tau_g = self._plant.CalcGravityGeneralizedForces(self._ctx)
        output.SetFromVector(tau_g if self._sign == 1.0 else self._sign * tau_g)


def check_model_plant(plant: MultibodyPlant) -> None:
    """Refuse a model the controller cannot drive: a joint without an actuator (B is not
    invertible on the controlled joints), more actuators than joints, or constraints it does
    not model (e.g. a URDF mimic joint's coupler). Raises ValueError naming them."""
    B = np.asarray(plant.MakeActuationMatrix(), dtype=float)
    missing = sorted({joint_name(plant, i) for i in range(B.shape[0]) if not np.any(B[i])})
    if missing and B.shape[1] == 0:
        raise ValueError("the model has no actuators (a URDF without <transmission>); add one "
                         "per joint, as drake_imp.load_robot does")
    if missing:
        raise ValueError(f"the model's joints {', '.join(missing)} have no actuator (B is not "
                         f"invertible on the controlled joints); add actuators or weld them "
                         f"(drake_imp.load_robot welds a scenario's locked_joints)")
    if B.shape[1] != B.shape[0] or np.linalg.matrix_rank(B) < B.shape[0]:
        raise ValueError(f"the model has {B.shape[1]} actuators on {B.shape[0]} velocities; "
                         f"the controller needs exactly one actuator per joint")
    if plant.num_constraints() > 0:
        raise ValueError(f"the model has {plant.num_constraints()} constraint(s) (e.g. the "
                         f"coupler of a URDF mimic joint), which the controller does not "
                         f"model; weld or remove the constrained joints")


class ControllerConfigError(ValueError):
    """A ControllerConfig option is invalid; the message names the option."""


def _leaves(diagram: Diagram):
    """The leaf systems of ``diagram``, sub-diagrams opened."""
    for system in diagram.GetSystems():
        if isinstance(system, Diagram):
            yield from _leaves(system)
        else:
            yield system


class RobustImpedanceController(Diagram):
    """Task-space impedance control made robust by a task-space DOB and an integral sliding
    mode ("Robust Impedance Control of High-DOF Robot Based on ISMC and DOB"; docs/paper.md),
    with null-space posture control and an optional joint DOB.

    Args:
        model_plant: a finalized MultibodyPlant with q' = v whose *default* parameters are the
            controller's model of the robot. The controller creates and owns a context of it
            (``config.model`` errors are applied there) and never reads any other context, in
            particular not the simulated plant's. Pass a separately parsed plant when the
            simulated one carries things the controller must not know (plant-only payloads).
        config: ControllerConfig (period, task axes, impedance, null space, DOB, ISMC).
        end_effector_frame: name of the frame whose origin is the task point.
        initial_positions: q0 [rad]: the default null-space posture (when
            ``config.nullspace.posture`` is None); default the plant's default positions.
            When given, the model must be controllable there (check_model_at_q0: a moving
            end effector, A(q0) not singular, full-rank task Jacobian, a stable posture
            loop), else ControllerConfigError.
        initial_velocities: v0 [rad/s] at t = 0 (the C++ DOB's velocity memory; default 0).
        orientation_base: R_base (3 x 3 or a pydrake RotationMatrix) of rotation task axes:
            the reference's rotation vector r_d means R_d = exp(r_d) R_base; default the end
            effector's orientation at ``initial_positions``.
        implementation: "fast" (C++ primitives for the linear blocks), "reference"
            (all-Python LeafSystems; the straightforward computation the fast one is pinned
            to) or "fused" (one LeafSystem, drake_imp.control.fused: one output computation
            per tick, its state held by a C++ ZeroOrderHold; every option, ``live``
            included). None (default): ``config.implementation``, else "fast".
        live: add run-time inputs ``switches`` (3: DOB, ISMC, force awareness on/off) and
            ``impedance_gains`` (2m: [K; B]), for a live session. Needs config.dob, config.ismc
            and an F/T sensor on ``external_wrench``; the parts run all the time and the
            switches gate what they add (an ISMC switched on starts from s = 0).

    Input ports: ``estimated_state`` (2n) [q; v]; ``reference`` (3m) [x_d; x_d'; x_d''];
    with force awareness or a target inertia, ``external_wrench`` (m) [N, N m]: the measured
    wrench the environment applies to the hand on the task axes (an F/T sensor's output,
    held over the last period).
    Output ports: see OUTPUT_PORTS (``actuation`` first). Every n-vector (generalized_force,
    saturation, joint_disturbance_estimate, estimated_state) is in the model's velocity
    order; only ``actuation`` is in actuator order. Optional outputs: ``impedance_gains_used``
    (a variable impedance's [K; B]), ``tank`` (its energy tank) and, with the joint-limit
    guard's hold, ``limit_hold`` (n + m + 1: each joint's hold weight at the tick, the task
    acceleration the task yields [m/s^2], 1 when it yields; TaskSpaceActuator).

    Digital control: every block samples at ``config.period``; ``actuation`` is a direct
    function of the state sampled at the tick (no extra delay). Hold it for one period: a
    discrete plant with time step = period does that itself (connect it directly); otherwise
    put a ``ZeroOrderHold(period, n)`` between the controller and the plant.
    """

    def __init__(self, model_plant: MultibodyPlant, config: ControllerConfig, *,
                 end_effector_frame: str = "ee",
                 initial_positions: Optional[Sequence[float]] = None,
                 initial_velocities: Optional[Sequence[float]] = None,
                 orientation_base: Optional[object] = None,
                 implementation: Optional[str] = None, live: bool = False):
        Diagram.__init__(self)
        implementation = implementation or config.implementation or "fast"
        self._check_arguments(model_plant, config, end_effector_frame, implementation, live)
        self._setup_model(model_plant, initial_positions, initial_velocities)
        self._b = DiagramBuilder()
        self.blocks: Dict[str, System] = {}
        if implementation == "fused":
            self._build_fused(orientation_base)
            return
        self._terms = []            # what u_sum adds: u_nom, u_ismc, -d_hat, u_force
        self._ismc_flags = []       # what re-seats (or freezes) the ISMC: clipping, reactions
        task = self._add_task_model(orientation_base)
        self._add_reference_clip(task)
        monitor = self._add_collision_monitor(task)
        tank = self._add_gains(task)
        stack, u_nominal = self._add_impedance_law(task)
        ismc = self._add_ismc(task, stack)
        dob = self._add_dob(task)
        self._add_force_awareness(task, dob, ismc)
        self._add_softening(task)
        usum = self._add("u_sum", Adder(len(self._terms), self.m))
        for i, port in enumerate(self._terms):
            self._b.Connect(port, usum.get_input_port(i))
        act = self._add_actuator(task, usum)
        tau_raw = self._add_stop(task, act.GetOutputPort("joint_torque"))
        tau, saturation, applied = self._add_torque_limits(task, tau_raw, ismc, dob)
        command = self._add_robot_gravity(task, tau)
        command, applied, acting = self._add_driver_model(task, tau, command, ismc, dob,
                                                          applied)
        tau = command
        if dob is not None:
            if applied is not None:
                self._b.Connect(applied.GetOutputPort("task_acceleration_applied"),
                                dob.GetInputPort("u_applied"))
            elif act.HasOutputPort("task_acceleration_applied"):     # the guard's hold
                self._b.Connect(act.GetOutputPort("task_acceleration_applied"),
                                dob.GetInputPort("u_applied"))
            else:
                self._b.Connect(usum.get_output_port(), dob.GetInputPort("u_applied"))
        jdob = self._add_joint_dob(act, applied)
        self._connect_ismc_flags(ismc)
        if monitor is not None:
            self._b.Connect(acting, monitor.GetInputPort("joint_torque"))
        self._export(task, u_nominal, usum, dob, ismc, jdob, tau, tau_raw, saturation,
                     monitor)
        if self._gains is not None:
            self._b.ExportOutput(self._gains, "impedance_gains_used")
        if act.HasOutputPort("limit_hold"):
            self._b.ExportOutput(act.GetOutputPort("limit_hold"), "limit_hold")
        if tank is not None:
            self._b.ExportOutput(tank.GetOutputPort("tank"), "tank")
        self._b.BuildInto(self)
        del self._b
        self.set_name("controller")
        #: Which optional parts this instance has (the diagnostics of the others are 0).
        self.has = {"dob": dob is not None, "ismc": ismc is not None,
                    "joint_dob": jdob is not None, "torque_limits": saturation is not None,
                    "collision": monitor is not None,
                    # a schedule's or a policy's gains (a live session logs its panel's)
                    "variable": self._gains is not None and not self._live,
                    "tank": tank is not None}

    # ---------------------------------------------------------------- the fused form
    def _build_fused(self, orientation_base) -> None:
        """implementation="fused": the same controller as one FusedController (one output
        computation per tick; its next state held by a C++ ZeroOrderHold and fed back), its
        ``tick`` split into the component's ports by a C++ Demultiplexer. Refuses what the
        fused form does not cover (``unsupported``)."""
        from drake_imp.control.fused import FusedController, unsupported
        c, b, n, m = self.config, self._b, self.n, self.m
        missing = unsupported(c, self._live)
        if missing:
            raise ControllerConfigError(
                f"implementation fused does not cover {', '.join(missing)} yet; use "
                f"implementation fast (the block diagram)")
        task = self._add_task_model(orientation_base)
        monitor = self._add_collision_monitor(task)
        ns = c.nullspace
        posture, kp, kd = None, 0.0, 0.0
        if ns is not None:
            posture = self._q0 if ns.posture is None else np.asarray(ns.posture, dtype=float)
            kp, kd = nullspace_gains(ns, self._A0)
        self.nullspace_gains = (kp, kd)
        joint_dob = None if ns is None else ns.dob_time_constant
        actuator = TaskSpaceActuator(n, m, posture=posture, stiffness=kp, damping=kd,
                                     joint_dob=joint_dob is not None, fast=True,
                                     limits=self._limit_guard())
        xdot0 = None if c.dob is None else self._initial_task_velocity(task)
        K, B = self.impedance.K, self.impedance.B
        fused = self._add("fused_controller", FusedController(
            task, actuator, K, B, c.period, frame=self.impedance.frame,
            dob=None if c.dob is None else (c.dob.time_constant, c.dob.order),
            ismc=None if c.ismc is None else (c.ismc.d_max, c.ismc.boundary_layer),
            joint_dob=joint_dob, xdot0=xdot0, v0=self._v0,
            robot_gravity=c.robot_compensates_gravity, robot_space=self.robot_torque_space,
            torque_limits=None if c.torque_limits is None else per_item(c.torque_limits, n),
            anti_windup_ismc=c.anti_windup.ismc, anti_windup_dob=c.anti_windup.dob,
            force=self._fused_force(), driver=self._fused_driver(), monitor=monitor,
            task_error=None if c.limits is None or c.limits.task_error is None else
            per_item(c.limits.task_error, m),
            posture=posture is not None,
            stop_damping=self._stop_damping() if self._reaction_is("stop") else None,
            live=self._live, gains_input=c.impedance.variable and not self._live,
            tank=None if c.impedance.tank is None else (
                c.impedance.tank.initial, c.impedance.tank.max, c.impedance.tank.min,
                c.impedance.tank.refill)))
        b.ExportInput(fused.GetInputPort("estimated_state"), "estimated_state")
        b.ExportInput(fused.GetInputPort("reference"), "reference")
        variable = c.impedance.variable and not self._live
        for name in ("external_wrench", "ft_wrench", "switches", "impedance_gains"):
            if fused.HasInputPort(name) and not (variable and name == "impedance_gains"):
                b.ExportInput(fused.GetInputPort(name), name)
        if variable:        # a schedule's or a policy's gains, checked (as the blocks do)
            guard = self._add("impedance_gains_guard", GainGuard(
                self.impedance.K, self.impedance.B, c.period))
            b.ExportInput(guard.GetInputPort("impedance_gains"), "impedance_gains")
            b.Connect(guard.GetOutputPort("gains"), fused.GetInputPort("impedance_gains"))
        split = self._add("tick", Demultiplexer(list(fused.layout.values())))
        b.ExportOutput(fused.GetOutputPort("tick"), "tick")     # one logger takes it all
        offsets = np.cumsum([0] + list(fused.layout.values()))
        #: {segment: (start, stop)} of the ``tick`` output (the fused form only).
        self.tick_layout = {name: (int(offsets[i]), int(offsets[i + 1]))
                            for i, name in enumerate(fused.layout)}
        b.Connect(fused.GetOutputPort("tick"), split.get_input_port())
        port = {name: split.get_output_port(i) for i, name in enumerate(fused.layout)}
        if fused.nx:                    # the state, held by C++ from tick to tick
            memory = self._add("memory", ZeroOrderHold(c.period, fused.nx))
            b.Connect(port["next"], memory.get_input_port())
            b.Connect(memory.get_output_port(), fused.GetInputPort("memory"))
        Bplus = actuation_pseudoinverse(self.model_plant)
        actuation = port["command"]
        if not np.array_equal(Bplus, np.eye(n)):
            order = self._add("to_actuator_order", MatrixGain(Bplus))
            b.Connect(port["command"], order.get_input_port())
            actuation = order.get_output_port()
        b.ExportOutput(actuation, "actuation")
        b.ExportOutput(port["command"], "generalized_force")
        for name in ("task_state", "u_nominal", "u", "disturbance_estimate",
                     "sliding_variable", "u_ismc", "joint_disturbance_estimate"):
            b.ExportOutput(port[name], name)
        b.ExportOutput(port["tau_raw"], "generalized_force_raw")
        b.ExportOutput(port["saturation"], "saturation")
        for name in ("impedance_gains_used", "tank", "limit_hold"):   # optional parts
            if name in port:
                b.ExportOutput(port[name], name)
        none = {"collision_state": np.zeros(len(STATE_FIELDS)),
                "collision_residual": np.zeros(n), "external_torque_estimate": np.zeros(n),
                "collision_joints": np.zeros(n),
                "reaction": normal_reaction(n)}
        for name, value in none.items():
            b.ExportOutput(port[name] if name in port else self._add(
                f"no_{name}", ConstantVectorSource(value)).get_output_port(), name)
        b.BuildInto(self)
        del self._b
        self.set_name("controller")
        self.has = {"dob": c.dob is not None, "ismc": c.ismc is not None,
                    "joint_dob": joint_dob is not None,
                    "torque_limits": c.torque_limits is not None,
                    "collision": monitor is not None,
                    "variable": c.impedance.variable and not self._live,
                    "tank": c.impedance.tank is not None}

    def _initial_task_velocity(self, task) -> np.ndarray:
        """x'(0) = J(q0) v0 on the model (the DOB's velocity memory at t = 0)."""
        o = task.orientation
        return compute_task_dynamics(
            self.model_plant, self._model_context.Clone(),
            self.model_plant.GetFrameByName(self.end_effector_frame), self.task_rows,
            np.concatenate([self._q0, self._v0]), orientation=o,
            r_d=None if o is None else np.zeros(len(o.task_index))).xdot

    def _fused_driver(self):
        """(own limiter's max step or None, (delay, a, max step), DOBs see the acting
        torque) of the driver model for FusedController, None without one."""
        c, n = self.config, self.n
        dm = c.driver_model
        if dm is None:
            return None
        rate = None if dm.torque_rate_limit is None else per_item(dm.torque_rate_limit, n)
        step = None if rate is None else rate * c.period
        own = step if dm.limit_command and rate is not None else None
        joint_dob = c.nullspace is not None and c.nullspace.dob_time_constant is not None
        franky = dm.franky_step_limit
        return (own, (dm.replica_delay, lowpass_coefficient(c.period, dm.torque_filter_hz),
                      step, franky),
                c.dob is not None or joint_dob)

    def _fused_force(self):
        """(dob, ismc, M_d or None) of force awareness for FusedController, None without
        (the blocks' _add_force_awareness: the same input exists exactly then)."""
        c = self.config
        inertia = c.impedance.inertia
        if not (c.external_force.dob or c.external_force.ismc or inertia is not None
                or self._live):
            return None
        md = None if inertia is None else per_item(inertia, self.m)
        return (c.dob is not None and (c.external_force.dob or self._live),
                c.ismc is not None and (c.external_force.ismc or self._live), md)

    # ---------------------------------------------------------------- construction steps
    def _check_arguments(self, model_plant, config, end_effector_frame, implementation,
                         live) -> None:
        if implementation not in IMPLEMENTATIONS:
            raise ValueError(f"implementation must be one of {IMPLEMENTATIONS}, "
                             f"got {implementation!r}")
        if not model_plant.is_finalized():
            raise ValueError("model_plant must be finalized (call Finalize() first)")
        n = model_plant.num_velocities()
        if model_plant.num_positions() != n:
            raise ValueError("only models with q' = v (revolute/prismatic joints) are "
                             "supported; a floating base must be welded to the world")
        if not model_plant.HasFrameNamed(end_effector_frame):
            raise ValueError(f"the model has no frame named {end_effector_frame!r}")
        check_model_plant(model_plant)

        def bad(key: str, msg: str):
            raise ControllerConfigError(f"config.{key}: {msg}")

        check_controller_config(config, n, bad)
        if live and (config.dob is None or config.ismc is None):
            raise ControllerConfigError("config: a live controller needs both dob and ismc "
                                        "(the switches turn them off)")
        self.n, self.m, self.config = n, len(config.task_axes), config
        self.task_axes = list(config.task_axes)
        self.task_rows = axis_rows(config.task_axes)
        #: The impedance per axis of its frame (control/config.py: ImpedanceAxes).
        self.impedance = impedance_axes(config.impedance, self.task_axes)
        self.end_effector_frame = end_effector_frame
        self.implementation = implementation
        self._fast, self._live = implementation in ("fast", "fused"), live
        c = config
        #: Whether the controller computes in the torque the robot is commanded: with
        #: robot_compensates_gravity the command A q'' + C q' + D q' is tau + tau_g, so where
        #: no part needs tau_g apart (no torque limits, which clip tau with gravity, no stop
        #: reaction, -tau_g - D q', no collision monitor, whose residual takes the whole
        #: torque) the model's bias is C q' + D q' and tau_g is never computed: one inverse
        #: dynamics less a tick, and no minus_gravity block. Every form does it alike.
        self.robot_torque_space = bool(c.robot_compensates_gravity) and \
            c.torque_limits is None and c.collision is None

    def _setup_model(self, model_plant, initial_positions, initial_velocities) -> None:
        """The controller's own model context (model errors applied), q0, v0 and A(q0)."""
        c, n = self.config, self.n
        model_ctx = model_plant.CreateDefaultContext()
        try:
            apply_model_errors(model_plant, model_ctx, c.model.mass_scale,
                               c.model.payload_mass, self.end_effector_frame,
                               c.model.com_offset)
        except ValueError as e:
            raise ControllerConfigError(f"config.{e}") from None
        self.model_plant, self._model_context = model_plant, model_ctx
        q0 = (model_plant.GetDefaultPositions() if initial_positions is None
              else np.asarray(initial_positions, dtype=float))
        v0 = np.zeros(n) if initial_velocities is None else np.asarray(initial_velocities,
                                                                          dtype=float)
        if q0.shape != (n,) or v0.shape != (n,):
            raise ValueError(f"initial_positions and initial_velocities need {n} values")
        self._q0, self._v0 = q0, v0
        ctx0 = model_ctx.Clone()
        model_plant.SetPositions(ctx0, q0)
        self._A0 = model_plant.CalcMassMatrix(ctx0)

        def bad(key: str, msg: str):
            raise ControllerConfigError(f"config.{key}: {msg}" if hasattr(c, key.split(".")[0])
                                        else f"{key}: {msg}")
        if initial_positions is not None:       # the caller says where it starts
            check_model_at_q0(model_plant, ctx0, c, self.end_effector_frame, bad, self._A0)

    def reseat_sliding_surface(self, root_context) -> bool:
        """After a gap in the measurements (a robot loop that missed statuses): s2 = 0 again
        at the state now, as at t = 0, so that the ISMC's integral does not carry what the
        gap did (over it the controller integrated the stale state, while the robot held
        its last torque). ``root_context``: the context of the diagram this controller is
        in. Returns whether there was an ISMC to re-seat."""
        if self.config.ismc is None:
            return False
        s2 = np.array(self.GetOutputPort("sliding_variable").Eval(
            self.GetMyContextFromRoot(root_context)))
        fused = self.blocks.get("fused_controller")
        if fused is not None:
            memory = None
            if fused._zmode:
                hold = self.blocks["memory"]
                memory = hold.GetMyMutableContextFromRoot(root_context) \
                    .get_mutable_discrete_state(0).get_mutable_value()
            fused.reseat(fused.GetMyMutableContextFromRoot(root_context), memory, s2)
            return True
        for system in _leaves(self):
            if hasattr(system, "reseat"):
                system.reseat(system.GetMyMutableContextFromRoot(root_context), s2)
        return True

    def _driver_memory(self, root_context):
        hold = self.blocks["memory"]
        return hold.GetMyMutableContextFromRoot(root_context).get_mutable_discrete_state(
            0).get_mutable_value()

    def driver_model_snapshot(self, root_context):
        """The driver model's state now (the replica's and the own rate limiter's), for
        ``hold_driver_model``; None without ``driver_model``."""
        if self.config.driver_model is None:
            return None
        fused = self.blocks.get("fused_controller")
        if fused is not None:
            return fused.driver_snapshot(self._driver_memory(root_context))
        return {name: block.snapshot(block.GetMyContextFromRoot(root_context))
                for name, block in self.blocks.items() if isinstance(block, DriverTorque)}

    def driver_replica_state(self, root_context) -> Optional[np.ndarray]:
        """The driver replica's state [y; r; r_(k-1) ... r_(k-d)] [N m] (DriverTorque's, in
        either form), None without ``driver_model``."""
        before = self.driver_model_snapshot(root_context)
        if before is None:
            return None
        return before["driver_model"][0] if isinstance(before, dict) else before[1]

    def measured_driver_model(self) -> bool:
        """Whether ``sync_driver_model`` applies: driver_model.measured, in the form a
        Franka's tau_J_d fits (franky's step limit, one cycle: tau_J_d at state k is the
        filtered torque after the command of tick k - 2)."""
        dm = self.config.driver_model
        return dm is not None and dm.measured and dm.franky_step_limit and \
            dm.replica_delay == 1

    def sync_driver_model(self, root_context, measured, sent) -> None:
        """controller.driver_model.measured, at the start of a tick k that follows k - 1
        without a gap: the replica's filtered torque after ``sent`` (the command of tick
        k - 1) recomputed from ``measured`` (what the robot reports it was commanded, after
        the command of tick k - 2) instead of from its own prediction, so that a cycle the
        robot handled otherwise (a late answer) does not stay in the replica. Both forms."""
        if not self.measured_driver_model():
            return
        x = self.synced_replica(self.driver_replica_state(root_context), measured, sent)
        fused = self.blocks.get("fused_controller")
        if fused is not None:
            self._driver_memory(root_context)[fused._replica] = x
        else:
            block = self.blocks["driver_model"]
            block.GetMyMutableContextFromRoot(root_context).get_mutable_discrete_state(
                block._state).SetFromVector(x)

    def synced_replica(self, x: np.ndarray, measured, sent) -> np.ndarray:
        """sync_driver_model's replica state from the replica's own ``x`` (a new array):
        its filtered torque after ``sent`` recomputed from ``measured``."""
        from drake_imp.control.blocks.driver_model import filter_and_limit
        dm, n, T = self.config.driver_model, self.n, self.config.period
        measured = np.asarray(measured, dtype=float)
        sent = np.asarray(sent, dtype=float)
        if measured.shape != (n,) or sent.shape != (n,) or not (
                np.isfinite(measured).all() and np.isfinite(sent).all()):
            raise ValueError(f"sync_driver_model: needs {n} finite torques measured and sent")
        y, r, _ = filter_and_limit(sent, measured, measured,
                                   lowpass_coefficient(T, dm.torque_filter_hz),
                                   per_item(dm.torque_rate_limit, n) * T, True)
        x = np.array(x, dtype=float)
        x[:n], x[n:2 * n], x[2 * n:3 * n] = y, r, r
        return x

    def hold_driver_model(self, root_context, before, command, ticks: int) -> None:
        """After a gap (a robot loop that missed statuses, so sent no command): the driver
        model as the robot's driver went through it, ``ticks`` periods from ``before``
        (driver_model_snapshot at the gap's start), instead of on the commands the
        controller computed over the gap and never sent. ``command``: the last command
        sent, held at the driver's input (a driver that filters on the robot, as the
        station's); None: the filtered torque held (libfranka filters on the client, once
        per callback, against the robot's last commanded torque: over a gap its filter
        does not step). So the replica's filtered, rate-limited torque is the robot's."""
        if command is not None:
            command = np.asarray(command, dtype=float)
            if command.shape != (self.n,) or not np.isfinite(command).all():
                raise ValueError(f"hold_driver_model: the held command must be {self.n} "
                                 f"finite torques, got {command!r}")
        fused = self.blocks.get("fused_controller")
        if fused is not None:
            fused.hold_driver(self._driver_memory(root_context), before, command, ticks)
            return
        for name, snapshot in before.items():
            block = self.blocks[name]
            block.hold(block.GetMyMutableContextFromRoot(root_context), snapshot, command,
                       ticks)

    def _add(self, name: str, system: System) -> System:
        system.set_name(name)
        self.blocks[name] = self._b.AddSystem(system)
        return system

    def _add_task_model(self, orientation_base):
        """The task model on the controller's model; URDF joint damping compensated where
        D_i T / A_ii(q0) < 0.5 (discretely stable)."""
        c, plant, b = self.config, self.model_plant, self._b
        D = joint_damping(plant)
        ratio = D * c.period / np.diag(self._A0)
        compensate = (ratio < 0.5) & c.joint_damping_compensation
        #: Joints whose URDF damping is left to the DOB: name -> D_i T / A_ii(q0).
        self.uncompensated_damping = {
            joint_name(plant, i): float(ratio[i]) for i in range(self.n)
            if D[i] > 0 and not compensate[i]}
        if orientation_base is not None and hasattr(orientation_base, "matrix"):
            orientation_base = orientation_base.matrix()
        plant.SetPositions(self._model_context, self._q0)   # default R_base: the pose at q0
        task = TaskSpaceModel(
            plant, self._model_context, self.end_effector_frame, c.task_axes,
            reference_math=not self._fast, orientation_base=orientation_base,
            damping=np.where(compensate, D, 0.0),
            gravity_output=(c.robot_compensates_gravity and not self.robot_torque_space) or
            self._reaction_is("stop"), robot_gravity=self.robot_torque_space)
        #: Rotation-axis data of the task model (None for position-only tasks).
        self.task_model_orientation = task.orientation
        if self.implementation == "fused":
            return task                      # its settings, for FusedController
        self._add("task_model", task)
        b.ExportInput(task.GetInputPort("plant_state"), "estimated_state")
        return task

    def _add_gains(self, task):
        """The gains the law and the ISMC use each tick, when they vary (a live session, a
        schedule or a policy at the ``impedance_gains`` input): that input, or behind an
        energy tank (``impedance.tank``). Sets self._gains (None: fixed gains); returns the
        tank (or None)."""
        c, b, m = self.config, self._b, self.m
        self._gains = self._tank_error = None
        if not (self._live or c.impedance.variable):
            return None
        tank_cfg = c.impedance.tank
        K, B = self.impedance.K, self.impedance.B
        guard = self._add("impedance_gains_guard", GainGuard(K, B, c.period))
        b.ExportInput(guard.GetInputPort("impedance_gains"), "impedance_gains")
        if tank_cfg is None:
            self._gains = guard.GetOutputPort("gains")
            return None
        tank = self._add("energy_tank", EnergyTank(m, c.period, tank_cfg.initial,
                                                   tank_cfg.max, tank_cfg.min,
                                                   tank_cfg.refill,
                                                   frame=self.impedance.frame))
        b.Connect(guard.GetOutputPort("gains"), tank.GetInputPort("requested_gains"))
        err = self._add("tank_error", make_tracking_error(m))
        b.Connect(task.GetOutputPort("task_state"), err.GetInputPort("task_state"))
        b.Connect(err.GetOutputPort("error_state"), tank.GetInputPort("error_state"))
        self._tank_error = err
        self._gains = tank.GetOutputPort("impedance_gains")
        return tank

    def _add_reference_clip(self, task) -> None:
        """controller.limits.task_error: the reference the impedance law, the ISMC and the
        softening see, x_d* = x - sat_c(x - x_d) (the task model reads the raw one)."""
        lim = self.config.limits
        self._clip, self._reference_exported = None, False
        if lim is None or lim.task_error is None:
            return
        clip = self._add("reference_clip", ReferenceClip(per_item(lim.task_error, self.m)))
        self._b.Connect(task.GetOutputPort("task_state"), clip.GetInputPort("task_state"))
        self._b.ExportInput(clip.GetInputPort("reference"), "reference")
        self._clip = clip.GetOutputPort("reference")

    def _connect_reference(self, port) -> None:
        """``port`` reads the reference: the clipped one with a task-error clip, else the
        diagram's ``reference`` input (exported at the first port)."""
        if self._clip is not None:
            self._b.Connect(self._clip, port)
        elif self._reference_exported:
            self._b.ConnectInput("reference", port)
        else:
            self._b.ExportInput(port, "reference")
            self._reference_exported = True

    def _add_impedance_law(self, task):
        """u_nom = x_d'' - B e' - K e. Fast: a MatrixGain on one shared Multiplexer
        [task_state; reference] (C++, no Python per tick), which the tracking error reuses.
        Returns (that Multiplexer or None, the u_nominal port)."""
        c, b, m = self.config, self._b, self.m
        K, B, frame = self.impedance.K, self.impedance.B, self.impedance.frame
        stack = None
        variable = self._live or c.impedance.variable
        if self._fast and not variable:
            stack = self._add("task_and_reference", Multiplexer([2 * m, 3 * m]))
            b.Connect(task.GetOutputPort("task_state"), stack.get_input_port(0))
            self._connect_reference(stack.get_input_port(1))
            imp = self._add("impedance_law", MatrixGain(impedance_gain_matrix(K, B, frame)))
            b.Connect(stack.get_output_port(), imp.get_input_port())
            u_nominal = imp.get_output_port()
        else:
            imp = self._add("impedance_law", ImpedanceLaw(K, B, gains_input=variable,
                                                          frame=frame))
            b.Connect(task.GetOutputPort("task_state"), imp.GetInputPort("task_state"))
            self._connect_reference(imp.GetInputPort("reference"))
            u_nominal = imp.GetOutputPort("u_nominal")
        if variable:
            b.Connect(self._gains, imp.GetInputPort("impedance_gains"))
        if self._tank_error is not None:
            self._connect_reference(self._tank_error.GetInputPort("reference"))
        if task.orientation is not None:
            b.ConnectInput("reference", task.GetInputPort("reference"))
        self._terms.append(u_nominal)
        return stack, u_nominal

    def _add_ismc(self, task, stack):
        """The integral sliding mode on the tracking error e_z = [e; e'] (None without)."""
        c, b, m = self.config, self._b, self.m
        if c.ismc is None:
            return None
        if stack is not None:
            err = self._add("tracking_error", MatrixGain(tracking_error_matrix(m)))
            b.Connect(stack.get_output_port(), err.get_input_port())
            error_state = err.get_output_port()
        elif self._tank_error is not None:      # the tank's e_z: computed once a tick
            error_state = self._tank_error.GetOutputPort("error_state")
        else:
            err = self._add("tracking_error", make_tracking_error(m))
            b.Connect(task.GetOutputPort("task_state"), err.GetInputPort("task_state"))
            self._connect_reference(err.GetInputPort("reference"))
            error_state = err.GetOutputPort("error_state")
        K, B = self.impedance.K, self.impedance.B
        limited = c.torque_limits is not None or (
            c.driver_model is not None and c.driver_model.torque_rate_limit is not None) or (
            c.limits is not None and c.limits.hold)
        anti_windup = c.anti_windup.ismc if limited else "none"
        if self._reaction_is("compliant", "stop"):     # re-seated while reacting
            anti_windup = "reset" if anti_windup == "none" else anti_windup
            self._ismc_flags.append(self._select(REACTION_FIELDS.index("reseat"),
                                                 "reaction_reseat"))
        ismc = self._add("ismc", (make_integral_sliding_mode if self._fast
                                  else IntegralSlidingMode)(
            K, B, c.ismc.d_max, c.ismc.boundary_layer, c.period,
            anti_windup=anti_windup,
            known_acceleration=c.external_force.ismc or self._live, live=self._live,
            gains_input=self._gains is not None, frame=self.impedance.frame))
        b.Connect(error_state, ismc.GetInputPort("error_state"))
        if self._gains is not None and not self._live:      # live: _add_force_awareness
            b.Connect(self._gains, ismc.GetInputPort("impedance_gains"))
        self._terms.append(self._gated(ismc.GetOutputPort("u_ismc"), m, "ismc_gate",
                                       "compliant"))
        return ismc

    def _add_dob(self, task):
        """The task-space DOB, d_hat = Q(s) (x'' - u_applied), subtracted from u (None
        without); in a live controller behind its switch."""
        c, b, m = self.config, self._b, self.m
        if c.dob is None:
            return None
        known = c.external_force.dob or self._live
        if self._fast:
            dob = self._add("dob", make_disturbance_observer(
                m, c.dob.time_constant, c.dob.order, c.period,
                initial_velocity=self._initial_task_velocity(task),
                known_acceleration=known, state_port="task_state"))
        else:
            dob = self._add("dob", DisturbanceObserver(m, c.dob.time_constant, c.dob.order,
                                                       c.period, known_acceleration=known))
        neg = self._add("negate_d_hat", Gain(-1.0, m))
        if self._fast:    # the fast DOB reads x' out of task_state itself
            b.Connect(task.GetOutputPort("task_state"), dob.GetInputPort("task_state"))
        else:
            b.Connect(task.GetOutputPort("task_velocity"), dob.GetInputPort("task_velocity"))
        b.Connect(dob.GetOutputPort("disturbance_estimate"), neg.get_input_port())
        if self._live:
            gate = self._add("dob_switch", SwitchGate(m, "dob"))
            b.Connect(neg.get_output_port(), gate.GetInputPort("signal"))
            b.ExportInput(gate.GetInputPort("switches"), "switches")
            self._terms.append(gate.GetOutputPort("gated"))
        else:
            self._terms.append(self._gated(neg.get_output_port(), m, "dob_gate", "compliant"))
        return dob

    def _add_force_awareness(self, task, dob, ismc) -> None:
        """A measured external wrench (F/T sensor): force-aware DOB / ISMC, target inertia."""
        c, b, m = self.config, self._b, self.m
        inertia = c.impedance.inertia
        if not (c.external_force.dob or c.external_force.ismc or inertia is not None
                or self._live):
            return
        force = self._add("external_force", ExternalForceAcceleration(
            m, None if inertia is None else per_item(inertia, m)))
        b.Connect(task.GetOutputPort("task_dynamics"), force.GetInputPort("task_dynamics"))
        b.ExportInput(force.GetInputPort("external_wrench"), "external_wrench")
        if inertia is not None:
            self._terms.append(force.GetOutputPort("u_force"))
        known = force.GetOutputPort("target_inv_f" if inertia is not None else "lambda_inv_f")
        if self._live:                    # force awareness switched at run time
            fgate = self._add("force_aware_switch", SwitchGate(m, "force_aware"))
            b.Connect(force.GetOutputPort("lambda_inv_f"), fgate.GetInputPort("signal"))
            b.ConnectInput("switches", fgate.GetInputPort("switches"))
            b.Connect(fgate.GetOutputPort("gated"), dob.GetInputPort("known_acceleration"))
            b.Connect(fgate.GetOutputPort("gated"), ismc.GetInputPort("known_acceleration"))
            b.ConnectInput("switches", ismc.GetInputPort("switches"))
            b.Connect(self._gains, ismc.GetInputPort("impedance_gains"))
            return
        if dob is not None and c.external_force.dob:
            b.Connect(force.GetOutputPort("lambda_inv_f"), dob.GetInputPort("known_acceleration"))
        if ismc is not None and c.external_force.ismc:
            b.Connect(known, ismc.GetInputPort("known_acceleration"))

    def _limit_guard(self) -> Optional[dict]:
        """limit_guard_acceleration's parameters from controller.limits and the model's URDF
        limits (None without controller.limits)."""
        lim = self.config.limits
        if lim is None:
            return None
        plant = self.model_plant
        if plant.num_positions() != plant.num_velocities():
            raise ControllerConfigError("config.limits: needs a robot whose joints have one "
                                        "position each")
        return {"lower": np.asarray(plant.GetPositionLowerLimits(), dtype=float),
                "upper": np.asarray(plant.GetPositionUpperLimits(), dtype=float),
                "velocity": np.asarray(plant.GetVelocityUpperLimits(), dtype=float),
                "margin": float(lim.position_margin),
                "natural_frequency": float(lim.natural_frequency),
                "velocity_fraction": float(lim.velocity_fraction),
                "velocity_damping": float(lim.velocity_damping), "hold": bool(lim.hold)}

    def _add_actuator(self, task, usum):
        """tau = J^T Lambda (u - J'q') + C q' + g + N^T tau_0, with the posture PD tau_0."""
        ns = self.config.nullspace
        posture, kp, kd = None, 0.0, 0.0
        if ns is not None:
            posture = self._q0 if ns.posture is None else np.asarray(ns.posture, dtype=float)
            kp, kd = nullspace_gains(ns, self._A0)
        self.nullspace_gains = (kp, kd)
        joint_dob = ns is not None and ns.dob_time_constant is not None
        scale = posture is not None and self._reaction_is("yield_nullspace")
        gate = joint_dob and self._reaction_is("yield_nullspace", "compliant")
        act = self._add("task_space_actuator", (make_task_space_actuator if self._fast else
                                                TaskSpaceActuator)(
            self.n, self.m, posture=posture, stiffness=kp, damping=kd, joint_dob=joint_dob,
            posture_scale=scale, joint_dob_gate=gate, limits=self._limit_guard()))
        if act.HasOutputPort("limit_hold") and self.config.ismc is not None and (
                self.config.anti_windup.ismc != "none" or self._reaction_is("compliant",
                                                                            "stop")):
            held = np.zeros((1, self.n + self.m + 1))   # re-seated while the task yields
            held[0, -1] = 1.0
            count = self._add("task_yields", MatrixGain(held))
            self._b.Connect(act.GetOutputPort("limit_hold"), count.get_input_port())
            self._ismc_flags.append(count.get_output_port())
        if gate:
            head = len(REACTION_FIELDS)
            self._b.Connect(self._select(slice(head, head + self.n), "reaction_joint_gates"),
                            act.GetInputPort("joint_dob_gate"))
        self._b.Connect(task.GetOutputPort("task_dynamics"), act.GetInputPort("task_dynamics"))
        if scale:
            head = len(REACTION_FIELDS) + self.n
            self._b.Connect(self._select(slice(head, head + self.n), "reaction_posture_scale"),
                            act.GetInputPort("posture_stiffness_scale"))
        self._b.Connect(usum.get_output_port(), act.GetInputPort("u_command"))
        return act

    def _add_torque_limits(self, task, tau_raw, ismc, dob):
        """Clip to torque_limits and (anti-windup) tell the DOBs what the clipped torque
        does. Returns (tau, saturation port or None, applied-acceleration block or None)."""
        c, b = self.config, self._b
        if c.torque_limits is None:
            return tau_raw, None, None
        lim = self._add("torque_limits", TorqueLimiter(per_item(c.torque_limits, self.n)))
        b.Connect(tau_raw, lim.GetInputPort("joint_torque_raw"))
        tau, saturation = lim.GetOutputPort("joint_torque"), lim.GetOutputPort("saturation")
        if ismc is not None and c.anti_windup.ismc != "none":
            self._ismc_flags.append(lim.GetOutputPort("saturated"))
        applied = None
        joint_dob = c.nullspace is not None and c.nullspace.dob_time_constant is not None
        if c.anti_windup.dob and (dob is not None or joint_dob):
            applied = self._add("applied_acceleration", AppliedAcceleration(self.n, self.m))
            b.Connect(task.GetOutputPort("task_dynamics"), applied.GetInputPort("task_dynamics"))
            if c.driver_model is None:      # else the torque that acts (_add_driver_model)
                b.Connect(tau, applied.GetInputPort("joint_torque"))
        return tau, saturation, applied

    def _add_driver_model(self, task, tau, command, ismc, dob, applied):
        """With ``driver_model``: (limit_command) the command rate-limited by the controller
        itself, and the robust parts told what the driver makes of it: the torque that acts
        is replica(command) + (tau - command) (the robot's own gravity back in), which the
        DOBs and the collision monitor compare the motion with (AppliedAcceleration, as under
        torque limits), and the replica's rate limit drives the ISMC's anti-windup.
        Returns (command, applied, the acting torque's port)."""
        dm, b, n = self.config.driver_model, self._b, self.n
        if dm is None:
            return command, applied, tau
        rate = None if dm.torque_rate_limit is None else per_item(dm.torque_rate_limit, n)
        franky = dm.franky_step_limit
        raw, own = command, None
        if dm.limit_command and rate is not None and not franky:
            own = self._add("command_rate_limit", DriverTorque(n, self.config.period, 0, None,
                                                               rate))
            b.Connect(raw, own.GetInputPort("command"))
            command = own.GetOutputPort("applied")
        # franky's step limit clips against the filtered torque: the replica clips the
        # command itself (its output ``clipped`` is what is sent, which the robot passes).
        replica = self._add("driver_model", DriverTorque(
            n, self.config.period, dm.replica_delay, dm.torque_filter_hz, rate,
            franky=franky, own_limit=franky and dm.limit_command))
        b.Connect(command, replica.GetInputPort("command"))
        if franky and dm.limit_command:
            command = replica.GetOutputPort("clipped")
        joint_dob = self.config.nullspace is not None and \
            self.config.nullspace.dob_time_constant is not None
        acting_port = tau
        if dob is not None or joint_dob or self.config.collision is not None:
            acting = self._add("acting_torque", Adder(3, n))
            minus = self._add("minus_raw_command", MatrixGain(-np.eye(n)))
            b.Connect(raw, minus.get_input_port())
            b.Connect(replica.GetOutputPort("applied"), acting.get_input_port(0))
            b.Connect(tau, acting.get_input_port(1))
            b.Connect(minus.get_output_port(), acting.get_input_port(2))
            acting_port = acting.get_output_port()
        if dob is not None or joint_dob:
            if applied is None:
                applied = self._add("applied_acceleration",
                                    AppliedAcceleration(self.n, self.m))
                b.Connect(task.GetOutputPort("task_dynamics"),
                          applied.GetInputPort("task_dynamics"))
            b.Connect(acting_port, applied.GetInputPort("joint_torque"))
        if ismc is not None and rate is not None and ismc.HasInputPort("saturated") \
                and self.config.torque_limits is None:
            # The ISMC re-seats where a rate limit changed the command: the replica's (the
            # robot's limiter), and the controller's own (limit_command: else its integral
            # winds against the limit, and the proposed case ends further from the
            # rate-limited nominal than the DOB alone; franky's own limit is flagged by the
            # replica itself).
            any_limited = self._add("driver_limited", MatrixGain(np.ones((1, n))))
            b.Connect(replica.GetOutputPort("rate_limited"), any_limited.get_input_port())
            self._ismc_flags.append(any_limited.get_output_port())
            if own is not None:
                own_limited = self._add("own_limited", MatrixGain(np.ones((1, n))))
                b.Connect(own.GetOutputPort("rate_limited"), own_limited.get_input_port())
                self._ismc_flags.append(own_limited.get_output_port())
        return command, applied, acting_port

    def _connect_ismc_flags(self, ismc) -> None:
        """The ISMC's ``saturated`` input: the one flag, or the sum of several (> 0.5: any)."""
        flags = self._ismc_flags
        if ismc is None or not flags:
            return
        if len(flags) == 1:
            self._b.Connect(flags[0], ismc.GetInputPort("saturated"))
            return
        anyflag = self._add("ismc_flags", Adder(len(flags), 1))
        for i, port in enumerate(flags):
            self._b.Connect(port, anyflag.get_input_port(i))
        self._b.Connect(anyflag.get_output_port(), ismc.GetInputPort("saturated"))

    # ------------------------------------------------------------ the collision monitor
    def _reaction_is(self, *reactions: str) -> bool:
        cc = self.config.collision
        return cc is not None and cc.reaction in reactions

    def _add_collision_monitor(self, task):
        """The collision monitor and its reaction policy (None without config.collision); the
        monitor's torque input is connected once the acting torque is known."""
        cc, b, n = self.config.collision, self._b, self.n
        self._reaction = None
        if cc is None:
            return None
        model = None
        if cc.ft_wrench:
            plant = self.model_plant
            model = (plant, self._model_context.Clone(),
                     plant.GetFrameByName(self.end_effector_frame))
        release = cc.release
        monitor = CollisionMonitor(
            n, self.config.period, per_item(cc.thresholds, n), cc.observer_gain,
            cc.baseline_time_constant, None if release is None else release.fraction,
            0.0 if release is None else release.hold, model=model, reaction=cc.reaction,
            reaction_time_constant=cc.reaction_time_constant,
            posture_stiffness_scale=cc.posture_stiffness_scale,
            stiffness_scale=cc.stiffness_scale)
        if self.implementation == "fused":
            return monitor                   # its settings and tick, for FusedController
        self._add("collision_monitor", monitor)
        b.Connect(task.GetOutputPort("task_dynamics"), monitor.GetInputPort("task_dynamics"))
        if model is not None:
            b.ExportInput(monitor.GetInputPort("ft_wrench"), "ft_wrench")
        self._reaction = monitor.GetOutputPort("reaction")
        return monitor

    def _select(self, index, name: str):
        """Entries of the reaction vector (a C++ MatrixGain): an index or a slice."""
        rows = np.eye(len(REACTION_FIELDS) + 2 * self.n)[index]
        sel = self._add(name, MatrixGain(np.atleast_2d(rows)))
        self._b.Connect(self._reaction, sel.get_input_port())
        return sel.get_output_port()

    def _gated(self, port, size: int, name: str, *reactions: str):
        """``port`` times the reaction's gate when the reaction is one of ``reactions``."""
        if not self._reaction_is(*reactions):
            return port
        gate = self._add(name, ReactionGate(size, len(REACTION_FIELDS) + 2 * self.n))
        self._b.Connect(port, gate.GetInputPort("signal"))
        self._b.Connect(self._reaction, gate.GetInputPort("reaction"))
        return gate.GetOutputPort("gated")

    def _add_softening(self, task) -> None:
        """The compliant reaction's stiffness scale, as a term of u."""
        if not self._reaction_is("compliant"):
            return
        soft = self._add("impedance_softening", ImpedanceSoftening(
            self.impedance.K, len(REACTION_FIELDS) + 2 * self.n, frame=self.impedance.frame))
        self._b.Connect(task.GetOutputPort("task_state"), soft.GetInputPort("task_state"))
        self._connect_reference(soft.GetInputPort("reference"))
        self._b.Connect(self._reaction, soft.GetInputPort("reaction"))
        self._terms.append(soft.GetOutputPort("u_softening"))

    def _stop_damping(self) -> np.ndarray:
        """D_stop [N m s/rad]: collision.stop_damping, else the null-space Kd, else
        10 A_ii(q0)."""
        cc, ns = self.config.collision, self.config.nullspace
        if cc.stop_damping is not None:
            D = per_item(cc.stop_damping, self.n)
        elif ns is not None:
            D = np.asarray(nullspace_gains(ns, self._A0)[1], dtype=float)
        else:
            D = 10.0 * np.diag(self._A0)
        self.stop_damping = D
        return D

    def _add_stop(self, task, tau_raw):
        """The stop reaction: gravity compensation and damping instead of the torque."""
        if not self._reaction_is("stop"):
            return tau_raw
        D = self._stop_damping()
        stop = self._add("collision_stop", StopOverride(D))
        self._b.Connect(tau_raw, stop.GetInputPort("joint_torque_raw"))
        self._b.Connect(task.GetOutputPort("task_dynamics"), stop.GetInputPort("task_dynamics"))
        self._b.Connect(self._reaction, stop.GetInputPort("reaction"))
        return stop.GetOutputPort("joint_torque")

    def _add_robot_gravity(self, task, tau):
        """With robot_compensates_gravity: the command is tau - g(q) (the robot adds g(q)
        itself), g from the controller's model (the task model's tau_g = -g, computed with
        its other terms). The DOBs still see the whole torque."""
        if not self.config.robot_compensates_gravity or self.robot_torque_space:
            return tau
        command = self._add("minus_gravity", Adder(2, self.n))
        self._b.Connect(tau, command.get_input_port(0))
        self._b.Connect(task.GetOutputPort("gravity_generalized_force"),
                        command.get_input_port(1))
        return command.get_output_port()

    def _add_joint_dob(self, act, applied):
        """The null-space joint DOB on q'' = q''_cmd + d (None without)."""
        ns, b, n, T = self.config.nullspace, self._b, self.n, self.config.period
        if ns is None or ns.dob_time_constant is None:
            return None
        if self._fast:    # reads v out of the estimated state [q; v] itself
            jdob = self._add("joint_dob", make_disturbance_observer(
                n, ns.dob_time_constant, 2, T, initial_velocity=self._v0, ports=JOINT_PORTS,
                state_port="estimated_state"))
            b.ConnectInput("estimated_state", jdob.GetInputPort("estimated_state"))
        else:
            joint_v = self._add("state_split", Demultiplexer([n, n]))
            b.ConnectInput("estimated_state", joint_v.get_input_port())
            jdob = self._add("joint_dob", DisturbanceObserver(n, ns.dob_time_constant, 2, T,
                                                              ports=JOINT_PORTS))
            b.Connect(joint_v.get_output_port(1), jdob.GetInputPort("joint_velocity"))
        b.Connect(act.GetOutputPort("joint_acceleration_command") if applied is None else
                  applied.GetOutputPort("joint_acceleration_applied"),
                  jdob.GetInputPort("joint_acceleration_command"))
        b.Connect(jdob.GetOutputPort("joint_acceleration_disturbance_estimate"),
                  act.GetInputPort("joint_acceleration_disturbance_estimate"))
        return jdob

    def _export(self, task, u_nominal, usum, dob, ismc, jdob, tau, tau_raw, saturation,
                monitor):
        """The output ports of OUTPUT_PORTS; an absent part's diagnostics are zeros."""
        b, n, m = self._b, self.n, self.m

        def zeros(name: str, size: int):
            return self._add(name, ConstantVectorSource(np.zeros(size))).get_output_port()

        # Velocity order -> actuator order: u = B^+ tau (exact for a permutation; the same
        # port when B = I, as for the planar arms).
        Bplus = actuation_pseudoinverse(self.model_plant)
        if Bplus.shape == (n, n) and np.array_equal(Bplus, np.eye(n)):
            actuation = tau
        else:
            order = self._add("to_actuator_order", MatrixGain(Bplus))
            b.Connect(tau, order.get_input_port())
            actuation = order.get_output_port()
        b.ExportOutput(actuation, "actuation")
        b.ExportOutput(tau, "generalized_force")
        b.ExportOutput(task.GetOutputPort("task_state"), "task_state")
        b.ExportOutput(u_nominal, "u_nominal")
        b.ExportOutput(usum.get_output_port(), "u")
        b.ExportOutput(dob.GetOutputPort("disturbance_estimate") if dob is not None
                       else zeros("no_dob", m), "disturbance_estimate")
        b.ExportOutput(ismc.GetOutputPort("sliding_variable") if ismc is not None
                       else zeros("no_ismc_s", m), "sliding_variable")
        b.ExportOutput(ismc.GetOutputPort("u_ismc") if ismc is not None
                       else zeros("no_ismc_u", m), "u_ismc")
        b.ExportOutput(jdob.GetOutputPort("joint_acceleration_disturbance_estimate")
                       if jdob is not None else zeros("no_joint_dob", n),
                       "joint_disturbance_estimate")
        b.ExportOutput(tau_raw, "generalized_force_raw")
        b.ExportOutput(saturation if saturation is not None else zeros("no_limits", n),
                       "saturation")
        for port, size in (("collision_state", len(STATE_FIELDS)), ("collision_residual", n),
                           ("external_torque_estimate", n), ("collision_joints", n)):
            b.ExportOutput(monitor.GetOutputPort(port) if monitor is not None
                           else zeros(f"no_{port}", size), port)
        b.ExportOutput(self._reaction if monitor is not None else
                       self._add("no_reaction", ConstantVectorSource(
                           normal_reaction(n))).get_output_port(),
                       "reaction")

    def model_context(self):
        """The controller's own context of the model plant (with the model errors applied):
        read it, e.g. to evaluate Lambda(q) as the controller sees it; do not share it. Its
        joint damping is the damping the controller compensates (0 on the other joints)."""
        return self._model_context


def check_model_at_q0(model: MultibodyPlant, ctx, config: ControllerConfig,
                      end_effector_frame: str, bad, A: Optional[np.ndarray] = None) -> None:
    """The controller's model in ``ctx`` (at q0, model errors applied) is one it can control:
    a joint moves the end effector, the mass matrix A(q0) is not singular, the task Jacobian
    has full row rank, and the posture loop is discretely stable (max eig(A^-1 Kd) T < 2,
    else gains that are stable are suggested), as is a collision stop's damping.
    ``bad(key, msg)`` raises; keys are the config's, or end_effector_frame, model_plant,
    initial_positions. ``A``: A(q0) when the caller has it."""
    c, world = config, model.world_frame()
    joints = [joint_name(model, i) for i in range(model.num_velocities())]
    ee = model.GetFrameByName(end_effector_frame)
    moving = [i for i in model.GetJointIndices() if model.get_joint(i).num_velocities() > 0]
    if ee.body().index() not in set(model.GetBodiesKinematicallyAffectedBy(moving)):
        bad("end_effector_frame", f"no joint moves frame {ee.name()!r} (it is on link "
            f"{ee.body().name()!r}, welded to the world)")
    A = model.CalcMassMatrix(ctx) if A is None else A
    eig, vec = np.linalg.eigh(A)
    if not eig[0] > 1e-7 * max(eig[-1], 1e-300):       # cond(A) > 1e7: singular
        names = [joints[i] for i in np.argsort(-np.abs(vec[:, 0])) if abs(vec[i, 0]) > 0.2]
        bad("model_plant", f"the mass matrix is singular at q0 (smallest eigenvalue "
            f"{eig[0]:.2g}, largest {eig[-1]:.3g}) along joints {', '.join(names)}: links "
            f"without mass or inertia; lock those joints or give the links inertia")
    axes = list(c.task_axes)
    J = model.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, ee, np.zeros(3),
                                          world, world)[[SPATIAL_INDEX[a] for a in axes], :]
    dead = [a for a, row in zip(axes, J) if not np.any(np.abs(row) > 1e-12)]
    if dead:
        bad("task_axes", f"no joint moves {ee.name()!r} along {', '.join(dead)} at q0 (an "
            f"axis the arm cannot move, or a singular pose); control fewer axes or start "
            f"elsewhere")
    cc = c.collision
    if cc is not None and cc.stop_damping is not None:
        D = per_item(cc.stop_damping, A.shape[0])
        ratio = float(np.max(np.linalg.eigvals(np.linalg.solve(A, np.diag(D))).real)) * c.period
        if ratio >= 2.0:
            bad("collision.stop_damping", f"max eig(A(q0)^-1 D) T = {ratio:.3g} >= 2: the stop "
                f"would be unstable at this period; lower it")
    sv = np.linalg.svd(J, compute_uv=False)
    if len(sv) < len(axes) or sv[-1] <= 1e-6 * sv[0]:
        bad("initial_positions", f"the task Jacobian at q0 has rank < {len(axes)} (singular "
            f"values {', '.join(f'{v:.2g}' for v in sv)}): q0 is a singular pose for the axes "
            f"{', '.join(axes)}; start elsewhere or control fewer axes")
    ns = c.nullspace
    if ns is None:
        return
    T = c.period
    ratio = float(np.max(np.linalg.eigvals(np.linalg.solve(A, np.diag(
        nullspace_gains(ns, A)[1]))).real)) * T
    if ratio >= 2.0:
        # Kd = 2 zeta w diag(A): ratio(w) = 2 zeta w T max eig(A^-1 diag(A)).
        zeta = float(ns.damping_ratio) if ns.natural_frequency is not None else 1.0
        lam = float(np.max(np.linalg.eigvals(np.linalg.solve(A, np.diag(np.diag(A)))).real))
        w_max = 2.0 / (2.0 * max(zeta, 1e-12) * T * lam)
        w = float(f"{0.8 * w_max:.2g}")
        bad("nullspace.damping" if ns.natural_frequency is None else
            "nullspace.natural_frequency",
            f"max eig(A(q0)^-1 Kd) T = {ratio:.3g} >= 2: the posture loop is unstable at this "
            f"period; gains that meet it: nullspace: {{natural_frequency: {w:g}, "
            f"damping_ratio: {zeta:g}}} (stable below {w_max:.3g} rad/s)")
