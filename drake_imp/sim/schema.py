"""The scenario schema: pydantic dataclasses of every key of an experiment file (the
controller's part is ``drake_imp.control.config``, the classes a Python caller builds).

Types, bounds, finiteness, fixed lengths, unknown keys and tagged variants (disturbance kinds,
reference types, environment shapes, contact models: a key that does not apply to the variant
is refused) are checked here; ``drake_imp.sim.scenario`` loads files against these classes and
runs the checks that need the robot. Units are SI.
"""

import dataclasses
import math
import typing
from dataclasses import field
from pathlib import Path
from typing import Annotated, Any, Dict, List, Literal, Optional, Union

import pydantic
from pydantic import (
    AfterValidator,
    BeforeValidator,
    Field,
    StrictBool,
    StrictInt,
    StrictStr,
    model_validator,
)
from pydantic.dataclasses import dataclass as _pydantic_dataclass
from pydantic_core import ArgsKwargs, PydanticCustomError
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

from drake_imp.control.config import (  # noqa: F401 - IsmcConfig, CollisionConfig re-exported
    SCHEMA,
    CollisionConfig,
    ControllerConfig,
    Float,
    IsmcConfig,
    NonNegative,
    NonNegatives,
    Positive,
    Vec3,
    Vector,
    per_joint,
    schema,
    tagged,
)
from drake_imp.sim.models import MODELS_DIR, generated_model


def variant(cls):
    """A tagged variant's class (keyword-only: its required keys follow common defaults)."""
    return _pydantic_dataclass(cls, config=SCHEMA, kw_only=True)


def _refuse(key: str, msg: str):
    """Raise a schema error at ``key`` below the object being validated."""
    raise PydanticCustomError("at_key", "{msg}", {"key": key, "msg": msg})


# --------------------------------------------------------------------------- schema
@schema
class PoseConfig:
    position: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])   # m
    rpy: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])        # rad


@schema
class JointLimitsConfig:
    """A joint's limits where the robot's differ from its URDF's (each key: the URDF's when
    left out): position [rad or m], velocity [rad/s or m/s], effort [N m or N]."""
    lower: Optional[Float] = None
    upper: Optional[Float] = None
    velocity: Optional[Positive] = None
    effort: Optional[Positive] = None


@variant
class PayloadConfig:
    """A point mass welded to ``body`` in the simulated plant only (unmodelled payload)."""
    body: StrictStr
    mass: Positive                      # kg
    com: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])   # m, in the body frame


@schema
class FrictionConfig:
    """Joint friction of the simulated plant only: tau_f = -(b q' + c tanh(q' / v_s))."""
    viscous: per_joint(NonNegative) = field(default_factory=lambda: [0.0])  # b [N m s/rad]
    coulomb: per_joint(NonNegative) = field(default_factory=lambda: [0.0])  # c [N m]
    stribeck_velocity: Positive = 0.01                                      # v_s [rad/s]


@variant
class PointContact:
    """A contact material (environment objects, the tool, the links), on Drake's own property
    functions. ``model: point``: Drake point contact, ``stiffness`` [N/m] (two geometries'
    stiffnesses combine in series). For every model: ``dissipation``: Hunt-Crossley [s/m]
    (default 2; TAMSI, similar, lagged and continuous plants), ``relaxation_time`` [s] (SAP's
    dissipation; Drake's default when unset), ``friction``: Coulomb coefficient (static =
    dynamic). ``stiffness`` also serves a hydroelastic geometry in a pair that falls back to
    point contact (``contact_model: hydroelastic_with_fallback``)."""
    model: Literal["point"] = "point"
    stiffness: Positive = 1.0e5
    dissipation: Optional[NonNegative] = None      # None = 2.0 s/m
    relaxation_time: Optional[NonNegative] = None  # None = Drake's default
    friction: NonNegative = 0.0


@variant
class HydroelasticContact(PointContact):
    """Compliant hydroelastic: ``hydroelastic_modulus`` [Pa], and a ``resolution_hint`` [m]
    for spheres and cylinders or a ``slab_thickness`` [m] for a halfspace."""
    model: Literal["hydroelastic"] = "hydroelastic"
    hydroelastic_modulus: Positive
    resolution_hint: Optional[Positive] = None
    slab_thickness: Optional[Positive] = None


@variant
class RigidHydroelasticContact(PointContact):
    """Rigid hydroelastic (``resolution_hint`` [m] for spheres and cylinders)."""
    model: Literal["rigid_hydroelastic"] = "rigid_hydroelastic"
    resolution_hint: Optional[Positive] = None


ContactConfig = tagged("model", {"point": PointContact, "hydroelastic": HydroelasticContact,
                                 "rigid_hydroelastic": RigidHydroelasticContact}, "point")


@schema
class ForceSensorConfig:
    """The F/T sensor at the tool: held over each period; optional noise and low-pass."""
    noise_std: NonNegatives = field(default_factory=lambda: [0.0])  # N (N m), per task axis
    seed: StrictInt = 0
    time_constant: NonNegative = 0.0    # s; first-order low-pass, 0 = none


Periods = Annotated[StrictInt, Field(ge=0)]     # whole controller periods


@schema
class VelocityEstimateConfig:
    """What the driver reports as v: the true v plus ``noise`` [rad/s], or with
    ``differentiate`` [Hz] the backward difference of the measured q through a first-order
    low-pass at that cutoff."""
    noise: NonNegatives = field(default_factory=lambda: [0.0])
    differentiate: Optional[Positive] = None


@schema
class DriverConfig:
    """The robot's driver between the controller and the plant (sim/systems/driver.py):
    every key off by default. Torques: libfranka's low-pass (``torque_filter_hz``), then its
    rate limit (``torque_rate_limit`` [N m/s], one value or per joint; or franky's step limit
    before the low-pass, ``rate_limiter: franky``), then the transport delay
    (``command_delay`` periods). Sensors: encoders (``encoder_resolution`` [rad],
    ``position_noise`` [rad] added before quantization), the velocity estimate, and
    ``measurement_delay`` periods. Noise is drawn from ``seed``. ``reflexes``: the robot's
    own checks on every cycle (sim/systems/reflexes.py): ``franka`` for all of a Franka
    arm's (torque range and rate, joint velocity envelope, position limits), or a list of
    their libfranka names; the first that fails stops the motion (no torque, brakes) and the
    run reports it."""
    command_delay: Periods = 0
    measurement_delay: Periods = 0
    torque_filter_hz: Optional[Positive] = None
    torque_rate_limit: Optional[per_joint(Positive)] = None
    # Where the rate limit acts: "libfranka" (its limitRate, on the filtered torque) or
    # "franky" (SimpleTorqueMotion's max_delta_tau: the command clipped against the last
    # filtered torque before the low-pass), control/blocks/driver_model.py.
    rate_limiter: Literal["libfranka", "franky"] = "libfranka"
    encoder_resolution: Optional[Positive] = None
    position_noise: NonNegatives = field(default_factory=lambda: [0.0])
    velocity: VelocityEstimateConfig = field(default_factory=VelocityEstimateConfig)
    # N (N m) per task axis, Gaussian, on the F/T reading (the sensor's own noise, drawn from
    # this seed; robot.ft_sensor.noise_std is the same noise without a driver)
    force_torque_noise: NonNegatives = field(default_factory=lambda: [0.0])
    seed: StrictInt = 0
    reflexes: Optional[Union[Literal["franka"], List[Literal[
        "tau_J_range_violation", "controller_torque_discontinuity",
        "joint_velocity_violation", "joint_position_limits_violation"]]]] = None

    def reflex_names(self) -> tuple:
        """The reflexes that run (empty: none)."""
        from drake_imp.results.reflexes import REFLEXES
        if self.reflexes is None:
            return ()
        return REFLEXES if self.reflexes == "franka" else tuple(self.reflexes)

    def torque_path(self) -> bool:
        return bool(self.command_delay or self.torque_filter_hz is not None
                    or self.torque_rate_limit is not None)

    def sensor_path(self) -> bool:
        return bool(self.measurement_delay or self.encoder_resolution is not None
                    or any(self.position_noise) or any(self.velocity.noise)
                    or self.velocity.differentiate is not None)


@schema
class ToolConfig:
    """A collision sphere at the end-effector point. Flat keys: the point-contact shorthand;
    ``contact`` (a contact material) replaces them when given (e.g. a hydroelastic tool)."""
    frame: Optional[StrictStr] = None   # default: the end-effector frame
    radius: Positive = 0.05             # m
    stiffness: Positive = 1.0e9         # N/m (much stiffer than the environment: series springs)
    dissipation: Optional[NonNegative] = None     # s/m, None = 2.0
    friction: NonNegative = 0.0
    contact: Optional[ContactConfig] = None

    @model_validator(mode="before")
    @classmethod
    def _contact_or_flat_keys(cls, data):
        keys = data.kwargs or {} if isinstance(data, ArgsKwargs) else data
        if isinstance(keys, dict) and keys.get("contact") is not None:
            for k in ("stiffness", "dissipation", "friction"):
                if k in keys:
                    _refuse(k, "does not apply when contact is given (set it in contact)")
        return data


@schema
class RobotConfig:
    urdf: StrictStr = "models/planar_8link.urdf"   # path (relative to the scenario file, or
    #                                                the repo) or package:// URI
    end_effector_frame: StrictStr = "ee"
    gravity: Vec3 = field(default_factory=lambda: [0.0, -9.81, 0.0])   # m/s^2
    initial_positions: Optional[per_joint()] = None   # rad; default: the octagon (n links)
    initial_velocities: Optional[per_joint()] = None  # rad/s; default zeros
    packages: Dict[str, StrictStr] = field(default_factory=dict)   # package name -> folder
    base_pose: PoseConfig = field(default_factory=PoseConfig)   # where a floating root is welded
    locked_joints: Dict[str, Float] = field(default_factory=dict)  # joint -> fixed position
    # joint -> its limits where the robot's differ from the URDF's (plant and model): the
    # robot's reflexes, the joint-limit guard and the load checks use them
    joint_limits: Dict[StrictStr, JointLimitsConfig] = field(default_factory=dict)
    effort_limits: Optional[Literal["urdf"]] = None   # "urdf": the plant clamps at them too
    payload: Optional[PayloadConfig] = None        # plant only: unknown to the controller
    joint_friction: Optional[FrictionConfig] = None    # plant only
    tool: Optional[ToolConfig] = None
    ft_sensor: ForceSensorConfig = field(default_factory=ForceSensorConfig)
    # What of the robot collides with the environment: "tool" (only the tool sphere) or
    # "links" (the URDF's collision geometry too, with ``link_contact``; the links never
    # collide with each other). Contact on links before the F/T sensor is not measured.
    collision: Literal["tool", "links"] = "tool"
    link_contact: ContactConfig = field(default_factory=PointContact)
    # true: Drake's strict parser only (the lenient pass that mends authoring slips is off)
    urdf_strict: StrictBool = False
    driver: DriverConfig = field(default_factory=DriverConfig)   # delays, filter, sensors
    # The motors' reflected inertia (armature) [kg m^2 or kg] per joint, in the plant and the
    # controller's model alike (Drake's rotor inertia with gear ratio 1); a URDF may leave it
    # out (the FR3's served model does: its wrist is then 600 times lighter than the arm's).
    rotor_inertia: Optional[per_joint(NonNegative)] = None


@variant
class _Object:
    """A static object welded to the world (visual + contact geometry)."""
    name: StrictStr = "object"
    pose: PoseConfig = field(default_factory=PoseConfig)   # halfspace: its +z is the normal
    contact: ContactConfig = field(default_factory=PointContact)


@variant
class Box(_Object):
    shape: Literal["box"] = "box"
    size: Annotated[List[Positive], Field(min_length=3, max_length=3)]        # m


@variant
class Sphere(_Object):
    shape: Literal["sphere"] = "sphere"
    radius: Positive                                                         # m


@variant
class Cylinder(_Object):
    shape: Literal["cylinder"] = "cylinder"
    radius: Positive                                                         # m
    length: Positive                                                         # m


@variant
class Halfspace(_Object):
    shape: Literal["halfspace"] = "halfspace"


EnvironmentObject = tagged("shape", {"box": Box, "sphere": Sphere, "cylinder": Cylinder,
                                     "halfspace": Halfspace}, "box")


@schema
class OrientationReferenceConfig:
    """R_d(t) = Rot(axis, amplitude sin(angular_frequency t)) R(rpy) for rotation task axes."""
    rpy: Optional[Vec3] = None           # rad; default: the hand orientation at q0
    axis: Vec3 = field(default_factory=lambda: [0.0, 0.0, 1.0])   # world axes
    amplitude: Float = 0.0               # rad (0: hold)
    angular_frequency: Float = 1.0       # rad/s


@variant
class _Reference:
    """Position reference (lists: one value per *linear* task axis, or one for all) and,
    for rotation task axes, ``orientation``. ``anchor`` (on a robot, drake-imp control):
    shift the position reference so that it starts where the hand is at the first status."""
    anchor: StrictBool = False
    orientation: OrientationReferenceConfig = field(default_factory=OrientationReferenceConfig)


@variant
class Lissajous(_Reference):
    type: Literal["lissajous"] = "lissajous"
    amplitude: Vector = field(default_factory=lambda: [2.5, 2.5])         # m
    angular_frequency: Vector = field(default_factory=lambda: [0.2, 0.37])  # rad/s
    phase: Vector = field(default_factory=lambda: [0.0])                  # rad
    center: Vector = field(default_factory=lambda: [0.0])                 # m
    # T [s] > 0: the curve starts at rest and is on it (T / 2 behind) from T on (a time warp
    # with a smooth speed-up: a hand at rest is not asked to jump to the curve's speed).
    start_from_rest: NonNegative = 0.0


@variant
class Setpoint(_Reference):
    type: Literal["setpoint"] = "setpoint"
    position: Vector                                                      # m


@variant
class MinimumJerk(_Reference):
    type: Literal["minimum_jerk"] = "minimum_jerk"
    start: Vector                                                         # m
    goal: Vector                                                          # m
    start_time: Float = 0.0                                                    # s
    end_time: Float = 1.0                                                      # s


ReferenceConfig = tagged("type", {"lissajous": Lissajous, "setpoint": Setpoint,
                                  "minimum_jerk": MinimumJerk}, "lissajous")

Stop = Annotated[float, pydantic.Strict(), Field(allow_inf_nan=True), AfterValidator(
    lambda v: v if not math.isnan(v) else _refuse("", "must be a number or .inf, got nan"))]


@variant
class Sinusoid:
    """Joint torques at every joint (scalar or one per joint) [N m]."""
    type: Literal["sinusoid"] = "sinusoid"
    amplitude: per_joint()
    angular_frequency: Float = 1.0       # rad/s
    phase: Float = 0.0                   # rad


@variant
class Step:
    type: Literal["step"] = "step"
    value: per_joint()                   # N m
    start: Float = 0.0                   # s


@variant
class Pulse:
    type: Literal["pulse"] = "pulse"
    value: per_joint()                   # N m
    start: Float                         # s
    stop: Stop                           # s


@variant
class Noise:
    type: Literal["noise"] = "noise"
    std: per_joint(NonNegative)          # N m; held over each controller period
    seed: StrictInt = 0                  # reproducible


@variant
class Wrench:
    """A wrench at the end-effector point, in world axes; ``measured``: behind the F/T
    sensor (a push on the handle)."""
    type: Literal["wrench"] = "wrench"
    force: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])    # N
    moment: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])   # N m
    start: Float = 0.0                   # s
    stop: Stop = math.inf                # s
    measured: StrictBool = False


DisturbanceConfig = tagged("type", {"sinusoid": Sinusoid, "step": Step, "pulse": Pulse,
                                    "noise": Noise, "wrench": Wrench}, "sinusoid")


def drake_config(default, positive=(), non_negative=(), choices=None):
    """A Drake config dataclass (MultibodyPlantConfig, SimulatorConfig) in the schema: a
    pydantic mirror of its fields (defaults from ``default``) that validates into it."""
    cls = type(default)
    kinds = {float: Float, int: StrictInt, bool: StrictBool, str: StrictStr}
    fields = {}
    for f in cls.__fields__:
        tp = kinds[f.type]
        if f.name in positive or f.name in non_negative:
            tp = Annotated[tp, Field(gt=0.0) if f.name in positive else Field(ge=0.0)]
        if f.name in (choices or {}):
            tp = Literal[tuple(choices[f.name])]
        fields[f.name] = (tp, getattr(default, f.name))
    mirror = pydantic.create_model(cls.__name__, __config__=SCHEMA, **fields)

    def fields_of(value):
        return {f.name: getattr(value, f.name) for f in cls.__fields__} \
            if isinstance(value, cls) else value
    return Annotated[mirror, BeforeValidator(fields_of),
                     AfterValidator(lambda m: cls(**m.model_dump()))]


def _default_plant_config() -> MultibodyPlantConfig:
    return MultibodyPlantConfig(time_step=0.001, use_sampled_output_ports=False)


def _default_simulator_config() -> SimulatorConfig:
    return SimulatorConfig(integration_scheme="runge_kutta3", max_step_size=0.001)


def _one_term(value):
    return [value] if isinstance(value, dict) else value


@schema
class Scenario:
    name: StrictStr = "scenario"
    duration: Positive = 10.0       # s
    robot: RobotConfig = field(default_factory=RobotConfig)
    plant_config: drake_config(
        _default_plant_config(), non_negative=("time_step", "penetration_allowance",
                                               "stiction_tolerance", "sap_near_rigid_threshold")
    ) = field(default_factory=_default_plant_config)   # time_step 0: continuous
    simulator_config: drake_config(
        _default_simulator_config(), positive=("max_step_size", "accuracy"),
        non_negative=("target_realtime_rate",),
        choices={"integration_scheme": GetIntegrationSchemes()},
    ) = field(default_factory=_default_simulator_config)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    reference: ReferenceConfig = field(default_factory=Lissajous)
    environment: List[EnvironmentObject] = field(default_factory=list)
    disturbance: Annotated[Optional[List[DisturbanceConfig]], BeforeValidator(_one_term)] = None
    #                              terms that add up (a mapping in YAML is one term)
    # A planted fault: joint-torque terms (step, pulse, sinusoid, noise) [N m] added to the
    # torque the controller sends, ahead of the robot's command path. Unlike ``disturbance``
    # (the plant's, which no real robot receives) it reaches every robot: the station's,
    # and a Franka through libfranka, whose reflexes then answer it.
    command_fault: Annotated[Optional[List[DisturbanceConfig]],
                             BeforeValidator(_one_term)] = None


# --------------------------------------------------------------------------- introspection
def _unwrap(tp):
    """Annotated[X, ...] -> X, Optional[X] -> X (a tagged union stays a union)."""
    while True:
        if typing.get_origin(tp) is Annotated:
            tp = typing.get_args(tp)[0]
        elif typing.get_origin(tp) is typing.Union and type(None) in typing.get_args(tp):
            rest = [a for a in typing.get_args(tp) if a is not type(None)]
            tp = rest[0] if len(rest) == 1 else typing.Union[tuple(rest)]
        else:
            return tp


def _members(tp) -> Dict[str, Any]:
    """A tagged union's variants by tag (``key=name``), else {}."""
    if typing.get_origin(tp) is not typing.Union:
        return {}
    return {m.tag: typing.get_args(a)[0] for a in typing.get_args(tp)
            for m in typing.get_args(a)[1:] if isinstance(m, pydantic.Tag)}


def takes_mapping(tp) -> bool:
    """Whether a schema type takes a {name: value} mapping (``com_offset``, a per-joint map)."""
    tp = _unwrap(tp)
    if typing.get_origin(tp) is typing.Union:
        return any(takes_mapping(a) for a in typing.get_args(tp))
    return typing.get_origin(tp) is dict


def schema_fields(tp) -> Dict[str, Any]:
    """The keys of a schema type (a list's items; a tagged union's variants together)."""
    tp = _unwrap(tp)
    if typing.get_origin(tp) is list:
        return schema_fields(typing.get_args(tp)[0])
    if _members(tp):
        return {k: v for member in _members(tp).values() for k, v in
                schema_fields(member).items()}
    if dataclasses.is_dataclass(tp):
        return typing.get_type_hints(tp, include_extras=True)
    if isinstance(tp, type) and issubclass(tp, pydantic.BaseModel):
        return {k: f.annotation for k, f in tp.model_fields.items()}
    return {}


def schema_at(loc) -> Any:
    """The schema type at a pydantic error location (keys, list indices, variant tags)."""
    tp: Any = Scenario
    for step in loc:
        tp = _unwrap(tp)
        if isinstance(step, int):
            tp = typing.get_args(tp)[0]
        elif step in _members(tp):
            tp = _members(tp)[step]
        elif typing.get_origin(tp) is dict:
            tp = typing.get_args(tp)[1]
        else:
            tp = schema_fields(tp).get(step)
    return tp


# ----------------------------------------------------------------- from the schema to parts
def resolve_urdf(urdf: str, base_dir: Path) -> Path:
    """A URDF path relative to the scenario file's folder, the working directory or the repo."""
    p = Path(urdf)
    candidates = [p] if p.is_absolute() else [base_dir / p, Path.cwd() / p,
                                              MODELS_DIR.parent / p, MODELS_DIR / p]
    for c in candidates:
        if c.is_file():
            return c.resolve()
    generated = generated_model(p.name)     # an installed package has no models/ folder
    if generated is not None and (p.parent == Path("models") or not p.parent.parts):
        return generated
    raise FileNotFoundError(urdf)


def tool_material(tool: ToolConfig) -> ContactConfig:
    """The tool's material: its ``contact`` mapping, or the flat point-contact keys."""
    if tool.contact is not None:
        return tool.contact
    return PointContact(stiffness=tool.stiffness, dissipation=tool.dissipation,
                        friction=tool.friction)


def robot_description(robot: RobotConfig):
    """The scenario's robot keys as robot.RobotDescription (urdf must be resolved)."""
    from drake_imp.sim.robot import RobotDescription
    payload = None
    if robot.payload is not None:
        payload = (robot.payload.body, float(robot.payload.mass), tuple(robot.payload.com))
    return RobotDescription(urdf=robot.urdf, gravity=tuple(robot.gravity),
                            packages=dict(robot.packages), payload=payload,
                            effort_limits=robot.effort_limits == "urdf",
                            base_position=tuple(robot.base_pose.position),
                            base_rpy=tuple(robot.base_pose.rpy),
                            locked_joints=dict(robot.locked_joints),
                            rotor_inertia=tuple(robot.rotor_inertia or ()),
                            joint_limits=tuple((name, j.lower, j.upper, j.velocity, j.effort)
                                               for name, j in robot.joint_limits.items()),
                            strict=robot.urdf_strict,
                            link_collision=robot.collision == "links")


def broadcast(values: List[float], size: int) -> List[float]:
    """A validated 1-or-size list as a list of ``size`` floats."""
    return [float(values[0])] * size if len(values) == 1 else [float(v) for v in values]
