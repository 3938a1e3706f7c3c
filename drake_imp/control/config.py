"""Typed configuration of the controller, usable from Python without any YAML.

    from drake_imp import ControllerConfig, DobConfig, IsmcConfig
    config = ControllerConfig(task_axes=["x", "y"], dob=DobConfig(time_constant=0.005),
                              ismc=IsmcConfig(d_max=92.0, boundary_layer=0.1))

The classes are pydantic dataclasses: types, bounds, finiteness and unknown keys are checked
when an object is built or a field is set (pydantic's ``ValidationError``, a ``ValueError``,
names the field). The scenario loader validates YAML against the same classes. What depends on
the robot (lengths per joint) is ``check_controller_config``, run by RobustImpedanceController.

Every vector option takes one value (used for every axis or joint) or one per axis or joint;
a plain float is accepted too. Units are SI: task accelerations (u, d_hat, d_max) in m/s^2,
gains per unit task error, torques in N m.
"""

import ast
import functools
import inspect
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Callable, Dict, List, Literal, Optional, Union

import numpy as np
from pydantic import (
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    Strict,
    StrictBool,
    StrictInt,
    Tag,
)
from pydantic.dataclasses import dataclass as _pydantic_dataclass

#: Task axes: the position of the end-effector frame along the world axes (m) and its
#: rotation about them (rx, ry, rz: SO(3) error, rad).
AXES = ("x", "y", "z", "rx", "ry", "rz")

#: What every config class checks: unknown keys, NaN and infinity (unless a field allows
#: them), and the field types, on construction and on assignment.
SCHEMA = ConfigDict(extra="forbid", allow_inf_nan=False, validate_assignment=True,
                    arbitrary_types_allowed=True)


@functools.lru_cache(maxsize=None)
def _module_docs(filename: str) -> Dict[str, Dict[str, str]]:
    """{class name: {field: its attribute docstring}} of a module's top-level classes (one
    parse of the file, cached)."""
    tree = ast.parse(Path(filename).read_text())
    out: Dict[str, Dict[str, str]] = {}
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            docs = out.setdefault(node.name, {})
            for a, b in zip(node.body, node.body[1:]):
                if (isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name)
                        and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant)
                        and isinstance(b.value.value, str)):
                    docs[a.target.id] = " ".join(b.value.value.split())
    return out


def described(cls):
    """Give each field of ``cls`` its attribute docstring (the string literal under it) as
    its pydantic description: the JSON Schema and the key reference read them."""
    try:
        docs = _module_docs(inspect.getsourcefile(cls)).get(cls.__name__, {})
    except (OSError, TypeError, SyntaxError):       # no source (a frozen build): no docs
        docs = {}
    hints = cls.__dict__.get("__annotations__", {})
    for name, doc in docs.items():
        if name in hints:
            hints[name] = Annotated[hints[name], Field(description=doc)]
    return cls


def schema(cls):
    """The decorator of every config class (a pydantic dataclass with SCHEMA); each field's
    attribute docstring is its description."""
    return _pydantic_dataclass(described(cls), config=SCHEMA)


def _one_or_list(value):
    """A number stands for a list of one; a numpy array for its list."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return [value]
    return value


def tagged(key: Optional[str], variants: Dict[str, object], default: Optional[str] = None):
    """A tagged union: ``key`` of a mapping (or attribute of an object) picks the variant
    (``default`` when absent); key None: a mapping is the "map" variant, a string "word",
    anything else "list". Tags read ``key=name`` in pydantic's error locations."""
    def tag(value):
        if key is None:
            kind = "map" if isinstance(value, dict) else (
                "word" if isinstance(value, str) else "list")
        else:
            kind = value.get(key, default) if isinstance(value, dict) else getattr(
                value, key, default)
        return f"{key or 'kind'}={kind}"
    members = tuple(Annotated[tp, Tag(f"{key or 'kind'}={name}")] for name, tp in
                    variants.items())
    return Annotated[Union[members], Discriminator(tag), _TaggedJson(key, tuple(variants),
                                                                     default)]


class _TaggedJson:
    """The JSON Schema of a tagged union as the loader reads it: ``key``'s value picks the
    variant (``default`` when the key is absent), so an editor checks the variant's keys
    only. Its ``x-tagged`` lists the variants for the key reference. (With key None the
    variants are a mapping, a string and a list: JSON types that cannot be confused.)"""

    def __init__(self, key: Optional[str], names: tuple, default: Optional[str]):
        self.key, self.names, self.default = key, names, default

    def __get_pydantic_json_schema__(self, core, handler):
        js = handler(core)
        if self.key is None:
            return js
        members = js.get("oneOf") or js.get("anyOf")
        rules = [{"if": {"required": [self.key], "properties": {self.key: {"const": name}}},
                  "then": member} for name, member in zip(self.names, members)]
        if self.default is not None:
            rules.append({"if": {"not": {"required": [self.key]}},
                          "then": members[self.names.index(self.default)]})
        return {"type": "object", "properties": {self.key: {"enum": list(self.names)}},
                "allOf": rules, "x-tagged": {"key": self.key, "default": self.default,
                                             "variants": dict(zip(self.names, members))}}


Float = Annotated[float, Strict()]                  # a number: int or float, not bool or str
Positive = Annotated[Float, Field(gt=0.0)]
NonNegative = Annotated[Float, Field(ge=0.0)]


def values(item=Float):
    """A list of ``item`` that also takes one plain value (one for every axis or joint)."""
    return Annotated[List[item], BeforeValidator(_one_or_list,
                                                 json_schema_input_type=Union[item, List[item]])]


Vector, Positives, NonNegatives = values(), values(Positive), values(NonNegative)


def _gains_kind(value) -> str:
    rows = value.tolist() if isinstance(value, np.ndarray) else value
    return "form=matrix" if isinstance(rows, list) and rows and isinstance(rows[0], list) \
        else "form=values"


#: Task-space gains: one value per axis (or one for all), or a full m x m matrix.
Gains = Annotated[Union[Annotated[List[NonNegative], Tag("form=values")],
                        Annotated[List[List[Float]], Tag("form=matrix")]],
                  Discriminator(_gains_kind), BeforeValidator(
                      _one_or_list, json_schema_input_type=Union[
                          NonNegative, List[NonNegative], List[List[Float]]])]
Vec3 = Annotated[List[Float], Field(min_length=3, max_length=3)]     # x, y, z (or r, p, y)


def per_joint(item=Float, word: Optional[str] = None):
    """One value per joint (or one for all), or a mapping {joint: value}; with ``word``,
    also that word (``torque_limits: urdf``). The loader resolves mappings and words
    against the robot (a Python caller passes lists)."""
    variants = {"list": values(item), "map": Dict[str, item]}
    if word is not None:
        variants["word"] = Literal[word]
    return tagged(None, variants)


@schema
class ModelConfig:
    """The controller's model of the robot, as a perturbation of the model plant's default
    parameters (applied in the controller's own context; the plant itself is not changed)."""
    mass_scale: per_joint(Positive) = field(default_factory=lambda: [1.0])
    """Every body's mass and rotational inertia is multiplied by this: one value, or one per
    body in body-index order (world excluded), or in YAML {link: scale}. 1.0: the exact
    model."""
    payload_mass: NonNegative = 0.0
    """[kg] A point mass the model believes sits at the end-effector frame."""
    com_offset: Dict[str, Vec3] = field(default_factory=dict)
    """[m] {link: [dx, dy, dz]}: the model puts that link's centre of mass off by this (body
    frame), keeping its central inertia."""


@schema
class GainSchedule:
    """A stiffness that changes with time, per task axis (a scenario's source feeds the
    component's ``impedance_gains`` input with it every tick): points (``times`` and
    ``stiffness``) or a sinusoid (``mean`` + ``amplitude`` sin(``angular_frequency`` t +
    ``phase``))."""
    times: Optional[List[Float]] = None
    """[s] Increasing times of the points (with ``stiffness``)."""
    stiffness: Optional[List[NonNegatives]] = None
    """[1/s^2] One row per time (one value or one per task axis); before the first time the
    first row."""
    interpolation: Literal["hold", "linear"] = "hold"
    """Between the points: hold (each row until the next time) or linear."""
    mean: Optional[NonNegatives] = None
    """[1/s^2] Mean stiffness of the sinusoid, per task axis."""
    amplitude: Optional[NonNegatives] = None
    """[1/s^2] Amplitude of the sinusoid, per task axis (mean - amplitude >= 0)."""
    angular_frequency: NonNegative = 0.0
    """[rad/s] Angular frequency of the sinusoid."""
    phase: Float = 0.0
    """[rad] Phase of the sinusoid."""
    time_constant: Optional[NonNegative] = None
    """[s] A first-order smoothing of K (as franka_ros' filter or franky's
    gains_time_constant); null: none."""
    damping_ratio: Optional[NonNegative] = None
    """zeta: B = 2 zeta sqrt(K) at every tick (exact for the decoupled law's unit mass);
    null: the impedance's ``damping``."""


@schema
class TankConfig:
    """An energy tank for a changing stiffness (Ferraguti, Secchi and Fantuzzi, "A tank-based
    approach to impedance control with variable stiffness", ICRA 2013). Each tick the energy a
    change of K adds, 1/2 e^T (K_k - K_k-1) e, is drawn from the tank (a softer K gives its
    energy back); the damping's dissipation T e'^T B e' refills it, up to ``max``. A change
    the tank cannot pay for without going below ``min`` is scaled down to what it can.
    Energies per unit mass of the decoupled law [J/kg = m^2/s^2]."""
    initial: NonNegative = 0.5
    """[m^2/s^2] The tank's energy at the start (min <= initial <= max)."""
    max: NonNegative = 1.0
    """[m^2/s^2] Its capacity."""
    min: NonNegative = 0.0
    """[m^2/s^2] The floor below which it pays for nothing."""
    refill: Annotated[Float, Field(ge=0.0, le=1.0)] = 1.0
    """The fraction of the dissipation that goes into the tank (1: all of it, the paper's
    tank: the storage stays bounded; below 1 the rest is lost, so a schedule that keeps
    pumping cannot hold the error up and it decays)."""


@schema
class FrameRpy:
    """A frame of the impedance by its roll-pitch-yaw in the world; it turns the position
    axes x, y, z and the rotation axes rx, ry, rz alike."""
    rpy: Vec3
    """[rad] Roll, pitch, yaw (Drake's RollPitchYaw: R = Rz(yaw) Ry(pitch) Rx(roll))."""


@schema
class ImpedanceConfig:
    """Desired error dynamics e'' + B e' + K e = 0 (paper Eq. 5), per task axis or with full
    matrices. In a frame V the law is u_nom = x_d'' - V B V^T e' - V K V^T e, and so are the
    ISMC's nominal and the tank (docs/variable_impedance.md).

    Variable impedance: ``gains_input`` true gives the component an input
    ``impedance_gains`` (2m: [K; B]) that sets the gains every tick (a policy, a trajectory
    source); ``schedule`` (scenario files) is such a source and implies it; stiffness and
    damping are then the gains before the first tick."""
    stiffness: Gains = field(default_factory=lambda: [400.0])
    """[1/s^2] K: one value per task axis (or one for all; 400: omega_n = 20 rad/s), or a
    symmetric positive semidefinite m x m matrix in task coordinates (its own frame)."""
    damping: Gains = field(default_factory=lambda: [40.0])
    """[1/s] B, in the same forms (40: critically damped with K = 400); a matrix must share
    the stiffness's principal axes (K B = B K)."""
    damping_ratio: Optional[NonNegative] = None
    """zeta: B = 2 zeta sqrt(K) on every axis of the impedance's frame (instead of
    ``damping``)."""
    frame: Optional[tagged(None, {"map": FrameRpy, "list": List[List[Float]]})] = None
    """The axes along which per-axis gains act: an m x m orthonormal matrix whose columns are
    the axes in task coordinates, or {rpy: [r, p, y]}; null: the task axes."""
    inertia: Optional[Positives] = None
    """[kg or kg m^2] Target inertia M_d per task axis, so that M_d e'' + M_d B e' + M_d K e =
    F_ext (u gains (M_d^-1 - Lambda^-1) F_ext from the measured wrench); null: the natural
    Lambda(q) (the paper)."""
    gains_input: StrictBool = False
    """true: an input port ``impedance_gains`` [K; B] sets the gains every tick."""
    schedule: Optional[GainSchedule] = None
    """A stiffness schedule in time (implies ``gains_input``)."""
    tank: Optional[TankConfig] = None
    """An energy tank between the gains asked for and the ones the law uses."""

    @property
    def variable(self) -> bool:
        """The gains come from the ``impedance_gains`` input (a schedule's or anyone's)."""
        return bool(self.gains_input or self.schedule is not None)


@schema
class NullspaceConfig:
    """Posture PD projected by N^T: tau0 = -Kp sat(q - q_post) - Kd q' [N m] (docs/paper.md).
    Discrete-time stability needs max eig(A(q0)^-1 Kd) T < 2 (checked when a scenario is
    loaded; real arms have light wrists, so prefer natural_frequency there)."""
    stiffness: per_joint(NonNegative) = field(default_factory=lambda: [100.0])
    """[N m/rad] Kp, one value or one per joint."""
    damping: per_joint(NonNegative) = field(default_factory=lambda: [20.0])
    """[N m s/rad] Kd, one value or one per joint."""
    natural_frequency: Optional[NonNegative] = None
    """[rad/s] w: when set, Kp_i = w^2 A_ii(q0) and Kd_i = 2 zeta w A_ii(q0) from the
    controller's model at the initial posture (stiffness and damping are then ignored)."""
    damping_ratio: NonNegative = 1.0
    """zeta, with natural_frequency."""
    posture: Optional[per_joint()] = None
    """[rad] q_post; null: the controller's initial positions."""
    dob_time_constant: Optional[Positive] = None
    """[s] tau of a joint-space DOB acting only through the null space; null: off."""


def nullspace_gains(ns: NullspaceConfig, A: np.ndarray):
    """(Kp, Kd) per joint [N m/rad, N m s/rad] for the joint inertia ``A`` = A(q0)."""
    n = A.shape[0]
    if ns.natural_frequency is not None:
        a = np.diag(A)
        w = float(ns.natural_frequency)
        return w * w * a, 2.0 * float(ns.damping_ratio) * w * a
    return per_item(ns.stiffness, n), per_item(ns.damping, n)


@schema
class LimitsConfig:
    """A guard that keeps the joints inside their URDF limits through the null space
    (control_math.limit_guard_acceleration). It acts through the task's null space only (the
    hand's task is untouched), so it cannot keep a joint inside where the task itself needs
    it outside (but see ``hold``)."""
    position_margin: Positive = 0.15
    """[rad] Within this of a position limit a joint is pushed back by a spring."""
    natural_frequency: Positive = 20.0
    """[rad/s] That spring's natural frequency (critically damped on its way in)."""
    velocity_fraction: Annotated[Float, Field(gt=0.0, le=1.0)] = 0.8
    """Above this fraction of its velocity limit a joint is damped."""
    velocity_damping: NonNegative = 50.0
    """[1/s] The damping rate there."""
    task_error: Optional[Positives] = None
    """[m or rad] The task-error clip c, one value or one per task axis
    (control_math.clip_reference): the law and the ISMC see e clipped to |e_i| <= c_i, so a
    reference that jumps pulls the hand with at most K c, e'' + B e' + K sat_c(e) = 0; null:
    no clip."""
    hold: StrictBool = True
    """Where the null space cannot keep a joint out (inside its margin and still driven into
    the limit), move its acceleration toward the guard's (a weight from 0 where the margin
    begins to 1 at half of it) and let the other joints keep the hand's acceleration where
    they can; where they cannot, the task yields there, said once by the run."""


@schema
class DobConfig:
    """Task-space disturbance observer d_hat = Q(s) (x'' - u), Q(s) = 1/(tau s + 1)^order
    (paper Eqs. 10-13)."""
    time_constant: Positive = 0.005
    """[s] tau of the Q filter."""
    order: Annotated[int, Strict(), Field(ge=2)] = 2
    """Relative degree r >= 2 of Q (so that s^2 Q(s) is proper)."""


@schema
class IsmcConfig:
    """Integral sliding mode u_ismc = -d_max s2 / max(|s2|, phi) (paper Eq. 21)."""
    d_max: NonNegative = 92.0
    """[m/s^2] The switching gain."""
    boundary_layer: NonNegative = 0.0
    """[m/s] phi; 0: the paper's pure unit-vector control. Keep phi >= ~3 d_max T under
    model error."""


Periods = Annotated[StrictInt, Field(ge=0)]     # whole controller periods


@schema
class DriverModelConfig:
    """What the controller knows of the robot's driver (its torque path, in the driver's
    order: low-pass, rate limit, delay; see blocks/driver_model.py). The DOBs compare the
    measured motion with what the torque that *acts* commands (the controller replays the
    driver on its own command), and the ISMC's anti-windup takes the rate limit as a clip."""
    command_delay: Periods = 0
    """[periods] The command's transport delay."""
    torque_filter_hz: Optional[Positive] = None
    """[Hz] Cutoff of the driver's first-order low-pass; null: none."""
    torque_rate_limit: Optional[Positives] = None
    """[N m/s] The driver's rate limit, one value or one per joint; null: none."""
    limit_command: StrictBool = False
    """Rate-limit the controller's own command to ``torque_rate_limit``, so that the robot's
    limiter never acts (a low-pass of a rate-limited signal stays within the limit; with
    ``rate_limiter: franky`` the command is kept within L T of the filtered torque the
    replica says the robot was last sent, which franky's step limit passes)."""
    mirror: StrictBool = False
    """Scenario files: take the values from ``robot.driver``."""
    measurement_delay: Periods = 0
    """[periods] How much the state the controller reads lags the robot's; the DOBs then
    compare it with the torque that acted as long before."""
    rate_limiter: Literal["libfranka", "franky"] = "libfranka"
    """The form of the rate limit (as ``robot.driver.rate_limiter``)."""
    measured: StrictBool = False
    """Where the robot reports the torque it was commanded after its driver's filter and
    limits (a Franka's tau_J_d, through --driver franka), the replica is corrected by it at
    every tick and predicts only the cycle not yet reported (franky's form, one cycle of
    delay); elsewhere the replica alone, said at the start."""

    @property
    def franky_step_limit(self) -> bool:
        """Whether the rate limit is franky's step limit, before the low-pass."""
        return self.rate_limiter == "franky" and self.torque_rate_limit is not None

    @property
    def replica_delay(self) -> int:
        """Periods from a command to the motion the controller sees it cause [periods]."""
        return int(self.command_delay) + int(self.measurement_delay)


@schema
class AntiWindupConfig:
    """What the robust parts do when the torque is clipped (only with torque_limits)."""
    dob: StrictBool = True
    """Feed the DOBs the acceleration the *clipped* torque produces, J A^-1 (tau - C q' - g)
    + J' q', instead of the command u."""
    ismc: Literal["none", "freeze", "reset"] = "reset"
    """reset: re-seat the sliding surface (s = 0) on every clipped sample; freeze: hold the
    integral; none: let it wind up."""


@schema
class ExternalForceConfig:
    """Force-aware robust control with a measured external wrench (input external_wrench)."""
    dob: StrictBool = False
    """The task DOB subtracts Lambda^-1 F_ext from its residual, so it does not cancel the
    measured force (false: the paper, it does)."""
    ismc: StrictBool = False
    """The sliding surface is that of e'' + B e' + K e = Lambda^-1 F_ext (or M_d^-1 F_ext
    with a target inertia), so the ISMC does not fight it either."""


Fraction = Annotated[Float, Field(gt=0.0, le=1.0)]


@schema
class CollisionReleaseConfig:
    """Back to normal when max_i |e_i| / threshold_i stayed below ``fraction`` for ``hold``
    seconds (the residual back at its pre-contact baseline, i.e. the contact gone; a yield
    makes a lasting contact light, 0.04-0.2 of the thresholds on scenarios/link4_post.yaml,
    and a larger fraction released it while it lasted). A stop never releases."""
    fraction: Fraction = 0.02
    """The fraction of the thresholds the residual must stay below."""
    hold: NonNegative = 0.2
    """[s] For how long."""


@schema
class CollisionConfig:
    """The collision monitor (blocks/collision.py): a generalized-momentum observer estimates
    the external joint torque r nobody measured (minus J^T F of the F/T sensor); a collision
    is the fast part e = r - b (b: a low-pass baseline of r that absorbs slow disturbances and
    model error) exceeding ``thresholds`` on any joint."""
    thresholds: per_joint(Positive)
    """[N m] Per joint (one value, one per joint, or in YAML {joint: value})."""
    observer_gain: Positive = 500.0
    """[1/s] K_o of the momentum observer (r lags tau_ext by 1/K_o)."""
    baseline_time_constant: Positive = 0.02
    """[s] tau_b of the baseline: slower changes are taken for disturbances, faster ones
    judged (a disturbance at w rad/s leaves ~w tau_b of its amplitude in e)."""
    reaction: Literal["yield_nullspace", "compliant", "stop", "none"] = "yield_nullspace"
    """yield_nullspace: the joint DOB fades out and the posture stiffness is scaled (the task
    DOB and ISMC keep the hand on its task); compliant: every observer and the ISMC fade out
    (plain impedance, the stiffness scaled); stop: gravity compensation and damping only,
    latched; none: detect and report."""
    reaction_time_constant: Positive = 0.01
    """[s] Over which the gated parts fade out (and back in at release)."""
    posture_stiffness_scale: Annotated[Float, Field(ge=0.0, le=1.0)] = 0.5
    """The posture stiffness's scale under yield_nullspace."""
    stiffness_scale: Annotated[Float, Field(ge=0.0, le=1.0)] = 0.3
    """The task stiffness's scale under compliant."""
    stop_damping: Optional[per_joint(NonNegative)] = None
    """[N m s/rad] Per joint, under stop; null: the null-space damping Kd (stable at the
    period), or 10 A_ii(q0) without a null space."""
    release: Optional[CollisionReleaseConfig] = field(default_factory=CollisionReleaseConfig)
    """When a detection ends; null: it latches to the end."""
    ft_wrench: Optional[StrictBool] = None
    """Subtract J^T F of a 6-D F/T wrench (input ``ft_wrench``); null: the scenario loader
    sets it when the scenario has a sensor."""


@schema
class ControllerConfig:
    """The robust impedance controller (RobustImpedanceController): the impedance law, the
    task DOB, the ISMC, the null space, and what it knows of the robot's limits and driver."""
    period: Positive = 0.001
    """[s] Sample period T of the digital controller (1 kHz)."""
    task_axes: Annotated[List[Literal[AXES]], Field(min_length=1)] = field(
        default_factory=lambda: ["x", "y"])
    """The controlled end-effector axes, a subset of x, y, z (position, m) and rx, ry, rz
    (rotation about the world axes, rad; the error is log(R R_d^T)), in any order."""
    model: ModelConfig = field(default_factory=ModelConfig)
    """The controller's model of the robot (its errors)."""
    impedance: ImpedanceConfig = field(default_factory=ImpedanceConfig)
    """The task impedance (the desired error dynamics)."""
    nullspace: Optional[NullspaceConfig] = field(default_factory=NullspaceConfig)
    """Posture control in the null space; null: none."""
    dob: Optional[DobConfig] = None
    """The task-space DOB; null: none."""
    ismc: Optional[IsmcConfig] = None
    """The integral sliding mode; null: none."""
    joint_damping_compensation: StrictBool = True
    """Compensate the model's URDF joint damping D q' where that is discretely stable (D_i T
    / A_ii(q0) < 0.5); the other joints are left to the DOB and listed in
    ``RobustImpedanceController.uncompensated_damping``."""
    torque_limits: Optional[per_joint(Positive, word="urdf")] = None
    """[N m] Per-joint |tau| limits (one value or one per joint; urdf: the URDF's <limit
    effort>); the controller clips its command to them. null: ideal actuators."""
    anti_windup: AntiWindupConfig = field(default_factory=AntiWindupConfig)
    """The robust parts under clipping (only with torque_limits)."""
    external_force: ExternalForceConfig = field(default_factory=ExternalForceConfig)
    """Force awareness of the DOB and the ISMC."""
    robot_compensates_gravity: StrictBool = False
    """The robot adds its own gravity compensation to the command (libfranka, the KUKA FRI
    in torque mode), so the controller sends tau - g(q) with g(q) from its model."""
    driver_model: Optional[DriverModelConfig] = None
    """The robot driver's torque path as the controller knows it; null: the torque acts as
    commanded."""
    collision: Optional[CollisionConfig] = None
    """The collision monitor and its reaction; null: off."""
    limits: Optional[LimitsConfig] = None
    """The joint-limit guard, its hold and the task-error clip; null: off."""
    implementation: Optional[Literal["fast", "reference", "fused"]] = None
    """The controller's form: fast (the paper's blocks on Drake's C++ primitives), reference
    (all-Python blocks) or fused (one LeafSystem, the same math). null: each tool's own
    default, the blocks for run, graph and inspect, the fused form for control, sweep,
    dmax-study and tune wherever it covers the case. A command line's --implementation
    overrides it."""


def per_item(values: Vector, size: int) -> np.ndarray:
    """A scalar or a 1-or-``size`` list as ``size`` floats (raises ValueError otherwise)."""
    arr = np.atleast_1d(np.asarray(values, dtype=float))
    if arr.ndim != 1 or len(arr) not in (1, size):
        raise ValueError(f"needs 1 or {size} values, got {len(arr)}")
    return np.broadcast_to(arr, (size,)).copy()


class GainsError(ValueError):
    """A task-space gain that cannot be used: ``key`` (relative to the controller) and why."""

    def __init__(self, key: str, why: str):
        super().__init__(f"{key}: {why}")
        self.key, self.why = key, why


@dataclass(frozen=True)
class ImpedanceAxes:
    """The impedance resolved for m task axes: per-axis stiffness K (m) [1/s^2] and damping
    B (m) [1/s] along the columns of ``frame`` V (m x m orthonormal, task coordinates; None:
    the task axes), so that the law's matrices are V diag(K) V^T and V diag(B) V^T."""
    K: np.ndarray
    B: np.ndarray
    frame: Optional[np.ndarray]

    def matrices(self):
        """(K, B) as m x m matrices in task coordinates."""
        from drake_imp.control.control_math import gain_matrices
        return gain_matrices(self.K, self.B, self.frame)


def _symmetric(key: str, M: np.ndarray, m: int) -> np.ndarray:
    if M.shape != (m, m):
        raise GainsError(key, f"a matrix must be {m} x {m} (one row per task axis), got "
                         f"{' x '.join(map(str, M.shape))}")
    scale = max(float(np.abs(M).max()), 1e-300)
    if np.abs(M - M.T).max() > 1e-9 * scale:
        raise GainsError(key, "the matrix must be symmetric")
    return 0.5 * (M + M.T)


def _frame_matrix(frame, axes) -> Optional[np.ndarray]:
    """The frame key as an m x m orthonormal matrix (columns: the axes), or None."""
    m = len(axes)
    if frame is None:
        return None
    if isinstance(frame, FrameRpy):
        from pydrake.math import RollPitchYaw
        R = RollPitchYaw(np.asarray(frame.rpy, dtype=float)).ToRotationMatrix().matrix()
        V = np.eye(m)
        for group in (("x", "y", "z"), ("rx", "ry", "rz")):
            present = [a in axes for a in group]
            if any(present) and not all(present):
                raise GainsError("impedance.frame", f"rpy turns {', '.join(group)} together: "
                                 f"the task axes {list(axes)} have only some of them (give the "
                                 f"frame as a {m} x {m} matrix)")
            if all(present):
                idx = [axes.index(a) for a in group]
                V[np.ix_(idx, idx)] = R
        return V
    V = np.asarray(frame, dtype=float)
    if V.shape != (m, m):
        raise GainsError("impedance.frame", f"must be {m} x {m} (one column per impedance "
                         f"axis, in task coordinates), got {' x '.join(map(str, V.shape))}")
    if np.abs(V.T @ V - np.eye(m)).max() > 1e-9:
        raise GainsError("impedance.frame", "must be orthonormal (V^T V = I)")
    return V


def _common_frame(K: np.ndarray, B: Optional[np.ndarray]):
    """(V, diag of V^T K V, diag of V^T B V or None): an orthonormal frame that diagonalises
    the symmetric K and B (which must commute), from the eigenvectors of a generic
    combination of the two, checked on each (raises GainsError)."""
    mix = K if B is None else K + (0.7548776662 * np.abs(K).max() /
                                   max(np.abs(B).max(), 1e-300)) * B
    _, V = np.linalg.eigh(mix)
    diagonals = []
    for M in (K, B):
        if M is None:
            diagonals.append(None)
            continue
        Md = V.T @ M @ V
        if np.abs(Md - np.diag(np.diag(Md))).max() > 1e-9 * max(float(np.abs(M).max()),
                                                                1e-300):
            raise GainsError("impedance.damping", "the damping matrix must share the "
                             "stiffness's principal axes (K B = B K), or give "
                             "impedance.damping_ratio")
        diagonals.append(np.diag(Md).copy())
    return V, diagonals[0], diagonals[1]


def impedance_axes(imp: ImpedanceConfig, axes) -> ImpedanceAxes:
    """Resolve the impedance keys (ImpedanceConfig) for the task ``axes``: per-axis K and B
    and their frame (raises GainsError naming the key)."""
    m = len(axes)
    K = np.asarray(imp.stiffness, dtype=float)
    B = np.asarray(imp.damping, dtype=float)
    V = _frame_matrix(imp.frame, list(axes))
    if B.ndim == 2:                 # checked even where damping_ratio replaces it
        _symmetric("impedance.damping", B, m)
    elif len(B) not in (1, m):
        raise GainsError("impedance.damping", f"needs 1 or {m} values (one per task axis), "
                         f"or a {m} x {m} matrix, got {len(B)}")
    if K.ndim == 2:
        if V is not None:
            raise GainsError("impedance.frame", "a matrix stiffness is its own frame: give "
                             "per-axis stiffness with a frame, or the matrix alone")
        if imp.schedule is not None:
            raise GainsError("impedance.stiffness", "a schedule changes per-axis values: give "
                             "them with impedance.frame instead of a matrix")
        K = _symmetric("impedance.stiffness", K, m)
        if np.count_nonzero(K - np.diag(np.diag(K))) == 0 and (
                B.ndim == 1 or np.count_nonzero(B - np.diag(np.diag(B))) == 0):
            K = np.diag(K).copy()                   # diagonal: the task axes themselves
            B = np.diag(B).copy() if B.ndim == 2 else B
            return impedance_axes(ImpedanceConfig(stiffness=K.tolist(), damping=B.tolist(),
                                                  damping_ratio=imp.damping_ratio), axes)
        Bm = None
        if imp.damping_ratio is None:
            if B.ndim == 2:
                Bm = _symmetric("impedance.damping", B, m)
            elif len(B) == 1 or np.all(B == B[0]):
                Bm = float(B[0]) * np.eye(m)
            else:
                raise GainsError("impedance.damping", "with a matrix stiffness give one "
                                 "value, a matrix, or impedance.damping_ratio")
        V, K, Bd = _common_frame(K, Bm)
        if Bd is not None:
            B = Bd
        K[np.abs(K) <= 1e-12 * max(float(np.abs(K).max()), 1e-300)] = 0.0
        if np.any(K < 0.0):
            raise GainsError("impedance.stiffness", f"must be positive semidefinite, its "
                             f"eigenvalues are {np.round(K, 6).tolist()}")
    else:
        if len(K) not in (1, m):
            raise GainsError("impedance.stiffness", f"needs 1 or {m} values (one per task "
                             f"axis), or a {m} x {m} matrix, got {len(K)}")
        K = np.broadcast_to(K, (m,)).copy()
        if imp.damping_ratio is None:
            if B.ndim == 2:
                if V is not None:
                    raise GainsError("impedance.damping", "give per-axis damping in the frame")
                raise GainsError("impedance.damping", "a matrix damping needs a matrix "
                                 "stiffness (or per-axis values)")
    if imp.damping_ratio is not None:
        B = 2.0 * float(imp.damping_ratio) * np.sqrt(K)
    elif B.ndim == 1:
        B = np.broadcast_to(B, (m,)).copy()
    if np.any(B < 0.0):
        raise GainsError("impedance.damping", f"must be positive semidefinite, its "
                         f"eigenvalues are {np.round(B, 6).tolist()}")
    if V is not None and np.abs(V - np.eye(m)).max() == 0.0:
        V = None
    return ImpedanceAxes(K, B, V)


def check_controller_config(c: ControllerConfig, n: int,
                            bad: Callable[[str, str], None]) -> None:
    """What the schema cannot check: distinct task axes and the lengths per task axis and
    per joint, for a robot with ``n`` joints. ``bad(key, msg)`` is called (and must raise)
    for the first problem, with the key path relative to the controller."""
    axes = list(c.task_axes)
    if c.implementation == "fused":
        from drake_imp.control.fused import unsupported
        missing = unsupported(c)
        if missing:
            bad("implementation", f"the fused form does not cover {', '.join(missing)}; "
                "use fast (the block diagram)")
    if len(set(axes)) != len(axes):
        bad("task_axes", f"must be distinct axes out of {', '.join(AXES)}, got {axes}")
    m = len(axes)
    try:
        impedance_axes(c.impedance, axes)
    except GainsError as e:
        bad(e.key, e.why)
    lengths = {"impedance.inertia": (c.impedance.inertia, (1, m), "task axis"),
               "torque_limits": (c.torque_limits, (1, n), "joint")}
    if c.collision is not None:
        lengths["collision.thresholds"] = (c.collision.thresholds, (1, n), "joint")
        lengths["collision.stop_damping"] = (c.collision.stop_damping, (1, n), "joint")
    if c.limits is not None:
        lengths["limits.task_error"] = (c.limits.task_error, (1, m), "task axis")
        if c.limits.task_error is not None and c.impedance.tank is not None:
            bad("limits.task_error", "cannot be combined with impedance.tank (the tank's "
                "storage is the unclipped spring's 1/2 e^T K e)")
    if c.driver_model is not None:
        lengths["driver_model.torque_rate_limit"] = (c.driver_model.torque_rate_limit, (1, n),
                                                     "joint")
    if c.nullspace is not None:
        lengths.update({f"nullspace.{k}": (getattr(c.nullspace, k), (1, n), "joint")
                        for k in ("stiffness", "damping")})
        lengths["nullspace.posture"] = (c.nullspace.posture, (n,), "joint")
    for key, (values, sizes, what) in lengths.items():
        if isinstance(values, (dict, str)):
            bad(key, f"{values!r} is resolved against the robot by the scenario loader; "
                f"give a list (one per {what})")
        if values is not None and len(values) not in sizes:
            bad(key, f"needs {' or '.join(map(str, sizes))} values (one per {what}), got "
                f"{len(values)}")
    _check_variable_impedance(c.impedance, m, bad)


def _check_variable_impedance(imp: ImpedanceConfig, m: int,
                              bad: Callable[[str, str], None]) -> None:
    """A schedule is points or a sinusoid, its stiffness never negative; a tank's bounds
    hold its initial energy."""
    sc = imp.schedule
    if sc is not None:
        key = "impedance.schedule"
        points = sc.times is not None or sc.stiffness is not None
        if points == (sc.mean is not None):
            bad(key, "give either times and stiffness (points) or mean and amplitude (a "
                "sinusoid)")
        if points:
            if sc.times is None or sc.stiffness is None or len(sc.times) != len(sc.stiffness) \
                    or not sc.times:
                bad(key, "times and stiffness need the same number of entries (one row of "
                    "stiffness per time)")
            if any(b <= a for a, b in zip(sc.times, sc.times[1:])):
                bad(f"{key}.times", f"must increase, got {sc.times}")
            for i, row in enumerate(sc.stiffness):
                if len(row) not in (1, m):
                    bad(f"{key}.stiffness[{i}]", f"needs 1 or {m} values (one per task "
                        f"axis), got {len(row)}")
        else:
            amp = sc.amplitude or [0.0]
            for k, v in (("mean", sc.mean), ("amplitude", amp)):
                if len(v) not in (1, m):
                    bad(f"{key}.{k}", f"needs 1 or {m} values (one per task axis), got "
                        f"{len(v)}")
            low = np.broadcast_to(np.asarray(sc.mean, float), (m,)) - \
                np.broadcast_to(np.asarray(amp, float), (m,))
            if np.any(low < 0.0):
                bad(f"{key}.amplitude", f"mean - amplitude = {low.tolist()}: the stiffness "
                    "would be negative")
    tank = imp.tank
    if tank is not None and not tank.min <= tank.initial <= tank.max:
        bad("impedance.tank", f"needs min <= initial <= max, got {tank.min}, {tank.initial}, "
            f"{tank.max}")
