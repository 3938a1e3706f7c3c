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
    described,
    per_joint,
    schema,
    tagged,
)
from drake_imp.sim.models import MODELS_DIR, generated_model


def variant(cls):
    """A tagged variant's class (keyword-only: its required keys follow common defaults)."""
    return _pydantic_dataclass(described(cls), config=SCHEMA, kw_only=True)


def _refuse(key: str, msg: str):
    """Raise a schema error at ``key`` below the object being validated."""
    raise PydanticCustomError("at_key", "{msg}", {"key": key, "msg": msg})


# --------------------------------------------------------------------------- schema
@schema
class PoseConfig:
    """A pose in the world: position and roll-pitch-yaw (Drake's RollPitchYaw)."""
    position: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    """[m] Position in the world."""
    rpy: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    """[rad] Roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""


@schema
class JointLimitsConfig:
    """A joint's limits where the robot's differ from its URDF's (each key: the URDF's when
    left out)."""
    lower: Optional[Float] = None
    """[rad or m] Lower position limit."""
    upper: Optional[Float] = None
    """[rad or m] Upper position limit."""
    velocity: Optional[Positive] = None
    """[rad/s or m/s] Velocity limit."""
    effort: Optional[Positive] = None
    """[N m or N] Effort limit."""


@variant
class PayloadConfig:
    """A point mass welded to ``body`` in the simulated plant only (unmodelled payload)."""
    body: StrictStr
    """The link the payload is welded to."""
    mass: Positive
    """[kg] The payload's mass."""
    com: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    """[m] Its position in the body frame."""


@schema
class FrictionConfig:
    """Joint friction of the simulated plant only: tau_f = -(b q' + c tanh(q' / v_s))."""
    viscous: per_joint(NonNegative) = field(default_factory=lambda: [0.0])
    """[N m s/rad] Viscous coefficient b, one value or one per joint (or {joint: b})."""
    coulomb: per_joint(NonNegative) = field(default_factory=lambda: [0.0])
    """[N m] Coulomb friction c, one value or one per joint (or {joint: c})."""
    stribeck_velocity: Positive = 0.01
    """[rad/s] v_s: the speed over which the Coulomb term rises (tanh)."""


@variant
class PointContact:
    """A contact material (environment objects, the tool, the links), on Drake's own property
    functions. ``model: point``: Drake point contact (two geometries' stiffnesses combine in
    series)."""
    model: Literal["point"] = "point"
    """The contact model: point, hydroelastic or rigid_hydroelastic."""
    stiffness: Positive = 1.0e5
    """[N/m] Point-contact stiffness (also for a hydroelastic geometry in a pair that falls
    back to point contact, ``contact_model: hydroelastic_with_fallback``)."""
    dissipation: Optional[NonNegative] = None
    """[s/m] Hunt-Crossley dissipation (TAMSI, similar, lagged and continuous plants); null:
    2.0."""
    relaxation_time: Optional[NonNegative] = None
    """[s] SAP's dissipation; null: Drake's default."""
    friction: NonNegative = 0.0
    """Coulomb friction coefficient (static = dynamic)."""


@variant
class HydroelasticContact(PointContact):
    """Compliant hydroelastic contact."""
    model: Literal["hydroelastic"] = "hydroelastic"
    """The contact model: hydroelastic (compliant)."""
    hydroelastic_modulus: Positive
    """[Pa] Hydroelastic modulus."""
    resolution_hint: Optional[Positive] = None
    """[m] Mesh resolution of a sphere or cylinder."""
    slab_thickness: Optional[Positive] = None
    """[m] Slab thickness of a halfspace."""


@variant
class RigidHydroelasticContact(PointContact):
    """Rigid hydroelastic contact."""
    model: Literal["rigid_hydroelastic"] = "rigid_hydroelastic"
    """The contact model: rigid_hydroelastic."""
    resolution_hint: Optional[Positive] = None
    """[m] Mesh resolution of a sphere or cylinder."""


ContactConfig = tagged("model", {"point": PointContact, "hydroelastic": HydroelasticContact,
                                 "rigid_hydroelastic": RigidHydroelasticContact}, "point")


@schema
class ForceSensorConfig:
    """The F/T sensor at the tool: held over each period; optional noise and low-pass."""
    noise_std: NonNegatives = field(default_factory=lambda: [0.0])
    """[N or N m] Gaussian noise per task axis (one value for all)."""
    seed: StrictInt = 0
    """Seed of the noise."""
    time_constant: NonNegative = 0.0
    """[s] First-order low-pass of the reading; 0: none."""


Periods = Annotated[StrictInt, Field(ge=0)]     # whole controller periods


@schema
class VelocityEstimateConfig:
    """What the driver reports as v: the true v plus ``noise``, or with ``differentiate``
    the backward difference of the measured q through a first-order low-pass."""
    noise: NonNegatives = field(default_factory=lambda: [0.0])
    """[rad/s] Gaussian noise on v, one value or one per joint."""
    differentiate: Optional[Positive] = None
    """[Hz] Cutoff of the low-pass on the differentiated q; null: v is measured."""


@schema
class DriverConfig:
    """The robot's driver between the controller and the plant (sim/systems/driver.py):
    every key off by default. Torques: libfranka's low-pass, then its rate limit (or franky's
    step limit before the low-pass), then the transport delay. Sensors: encoders, the
    velocity estimate, a measurement delay. ``reflexes``: the robot's own checks on every
    cycle; the first that fails stops the motion (no torque, brakes) and the run reports
    it."""
    command_delay: Periods = 0
    """[periods] Transport delay of the torque command, in controller periods."""
    measurement_delay: Periods = 0
    """[periods] Delay of the measured state, in controller periods."""
    torque_filter_hz: Optional[Positive] = None
    """[Hz] Cutoff of libfranka's first-order low-pass of the command; null: none."""
    torque_rate_limit: Optional[per_joint(Positive)] = None
    """[N m/s] Rate limit of the torque, one value or one per joint; null: none."""
    rate_limiter: Literal["libfranka", "franky"] = "libfranka"
    """Where the rate limit acts: libfranka (its limitRate, on the filtered torque) or franky
    (SimpleTorqueMotion's max_delta_tau: the command clipped against the last filtered torque
    before the low-pass)."""
    encoder_resolution: Optional[Positive] = None
    """[rad] Quantization of the measured positions; null: exact."""
    position_noise: NonNegatives = field(default_factory=lambda: [0.0])
    """[rad] Gaussian noise on q before quantization, one value or one per joint."""
    velocity: VelocityEstimateConfig = field(default_factory=VelocityEstimateConfig)
    """The velocity the driver reports."""
    force_torque_noise: NonNegatives = field(default_factory=lambda: [0.0])
    """[N or N m] Gaussian noise on the F/T reading, per task axis (drawn from ``seed``;
    robot.ft_sensor.noise_std is the same noise without a driver)."""
    seed: StrictInt = 0
    """Seed of the driver's noise."""
    reflexes: Optional[Union[Literal["franka"], List[Literal[
        "tau_J_range_violation", "controller_torque_discontinuity",
        "joint_velocity_violation", "joint_position_limits_violation"]]]] = None
    """The robot's reflexes: franka (all of a Franka arm's: torque range and rate, joint
    velocity envelope, position limits) or a list of their libfranka names; null: none."""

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
    frame: Optional[StrictStr] = None
    """The frame the sphere is centred on; null: the end-effector frame."""
    radius: Positive = 0.05
    """[m] Radius of the sphere."""
    stiffness: Positive = 1.0e9
    """[N/m] Point-contact stiffness (much stiffer than the environment: series springs)."""
    dissipation: Optional[NonNegative] = None
    """[s/m] Hunt-Crossley dissipation; null: 2.0."""
    friction: NonNegative = 0.0
    """Coulomb friction coefficient."""
    contact: Optional[ContactConfig] = None
    """A contact material instead of the flat keys."""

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
    """The simulated robot: its URDF and what the plant has that the controller's model may
    not (payload, friction, driver)."""
    urdf: StrictStr = "models/planar_8link.urdf"
    """Path (relative to the scenario file, or the repo) or package:// URI of the URDF."""
    end_effector_frame: StrictStr = "ee"
    """The frame whose position (and orientation) is the task."""
    gravity: Vec3 = field(default_factory=lambda: [0.0, -9.81, 0.0])
    """[m/s^2] Gravity in the world."""
    initial_positions: Optional[per_joint()] = None
    """[rad] q(0), one per joint (or {joint: q}); null: the octagon of the planar arm."""
    initial_velocities: Optional[per_joint()] = None
    """[rad/s] v(0); null: zeros."""
    packages: Dict[str, StrictStr] = field(default_factory=dict)
    """Extra package:// roots: package name -> folder (Drake's PackageMap)."""
    base_pose: PoseConfig = field(default_factory=PoseConfig)
    """Where a floating root is welded to the world."""
    locked_joints: Dict[str, Float] = field(default_factory=dict)
    """[rad or m] Joints held fixed: joint -> position (a gripper's fingers)."""
    joint_limits: Dict[StrictStr, JointLimitsConfig] = field(default_factory=dict)
    """Joint -> its limits where the robot's differ from the URDF's (plant and model): the
    robot's reflexes, the joint-limit guard and the load checks use them."""
    effort_limits: Optional[Literal["urdf"]] = None
    """urdf: the plant clamps the torque at the URDF's effort limits too (a real drive);
    null: ideal actuators."""
    payload: Optional[PayloadConfig] = None
    """A payload in the plant only: unknown to the controller."""
    joint_friction: Optional[FrictionConfig] = None
    """Joint friction in the plant only."""
    tool: Optional[ToolConfig] = None
    """A contact sphere at the hand; null: no tool geometry."""
    ft_sensor: ForceSensorConfig = field(default_factory=ForceSensorConfig)
    """The F/T sensor at the tool."""
    collision: Literal["tool", "links"] = "tool"
    """What of the robot collides with the environment: tool (only the tool sphere) or links
    (the URDF's collision geometry too, with ``link_contact``; the links never collide with
    each other). Contact on links before the F/T sensor is not measured."""
    link_contact: ContactConfig = field(default_factory=PointContact)
    """The links' contact material (with ``collision: links``)."""
    urdf_strict: StrictBool = False
    """true: Drake's strict parser only (the lenient pass that mends authoring slips is
    off)."""
    driver: DriverConfig = field(default_factory=DriverConfig)
    """The robot's driver: delays, filter, rate limit, sensors, reflexes."""
    rotor_inertia: Optional[per_joint(NonNegative)] = None
    """[kg m^2 or kg] The motors' reflected inertia (armature) per joint, in the plant and the
    controller's model alike (Drake's rotor inertia with gear ratio 1); a URDF may leave it
    out (the FR3's served model does: its wrist is then 600 times lighter than the arm's)."""


@variant
class _Object:
    """A static object welded to the world (visual + contact geometry)."""
    name: StrictStr = "object"
    """The object's name (its body and geometry)."""
    pose: PoseConfig = field(default_factory=PoseConfig)
    """Its pose in the world (a halfspace: its +z is the normal)."""
    contact: ContactConfig = field(default_factory=PointContact)
    """Its contact material."""


@variant
class Box(_Object):
    """A box."""
    shape: Literal["box"] = "box"
    """The shape: box, sphere, cylinder or halfspace."""
    size: Annotated[List[Positive], Field(min_length=3, max_length=3)]
    """[m] Side lengths along its x, y, z."""


@variant
class Sphere(_Object):
    """A sphere."""
    shape: Literal["sphere"] = "sphere"
    """The shape: sphere."""
    radius: Positive
    """[m] Radius."""


@variant
class Cylinder(_Object):
    """A cylinder along its z."""
    shape: Literal["cylinder"] = "cylinder"
    """The shape: cylinder."""
    radius: Positive
    """[m] Radius."""
    length: Positive
    """[m] Length along its z."""


@variant
class Halfspace(_Object):
    """A halfspace below its pose's xy plane."""
    shape: Literal["halfspace"] = "halfspace"
    """The shape: halfspace."""


EnvironmentObject = tagged("shape", {"box": Box, "sphere": Sphere, "cylinder": Cylinder,
                                     "halfspace": Halfspace}, "box")


@schema
class OrientationReferenceConfig:
    """R_d(t) = Rot(axis, amplitude sin(angular_frequency t)) R(rpy) for rotation task axes."""
    rpy: Optional[Vec3] = None
    """[rad] The mean orientation R(rpy); null: the hand's orientation at q0."""
    axis: Vec3 = field(default_factory=lambda: [0.0, 0.0, 1.0])
    """Axis of the oscillation, in world axes."""
    amplitude: Float = 0.0
    """[rad] Amplitude of the oscillation (0: hold)."""
    angular_frequency: Float = 1.0
    """[rad/s] Its angular frequency."""


@variant
class _Reference:
    """Position reference (lists: one value per *linear* task axis, or one for all) and,
    for rotation task axes, ``orientation``."""
    anchor: StrictBool = False
    """On a robot (drake-imp control): shift the position reference so that it starts where
    the hand is at the first status."""
    orientation: OrientationReferenceConfig = field(default_factory=OrientationReferenceConfig)
    """The orientation reference (rotation task axes)."""


@variant
class Lissajous(_Reference):
    """x_d = center + amplitude sin(angular_frequency t + phase), per axis (paper Eq. 23)."""
    type: Literal["lissajous"] = "lissajous"
    """The reference: lissajous, setpoint or minimum_jerk."""
    amplitude: Vector = field(default_factory=lambda: [2.5, 2.5])
    """[m] Amplitude per linear task axis."""
    angular_frequency: Vector = field(default_factory=lambda: [0.2, 0.37])
    """[rad/s] Angular frequency per axis."""
    phase: Vector = field(default_factory=lambda: [0.0])
    """[rad] Phase per axis."""
    center: Vector = field(default_factory=lambda: [0.0])
    """[m] Centre per axis."""
    start_from_rest: NonNegative = 0.0
    """[s] T > 0: the curve starts at rest and is on it (T / 2 behind) from T on (a time warp
    with a smooth speed-up: a hand at rest is not asked to jump to the curve's speed)."""


@variant
class Setpoint(_Reference):
    """A fixed goal."""
    type: Literal["setpoint"] = "setpoint"
    """The reference: setpoint."""
    position: Vector
    """[m] The goal per linear task axis."""


@variant
class MinimumJerk(_Reference):
    """A minimum-jerk move from ``start`` to ``goal`` between the two times."""
    type: Literal["minimum_jerk"] = "minimum_jerk"
    """The reference: minimum_jerk."""
    start: Vector
    """[m] Where the move starts."""
    goal: Vector
    """[m] Where it ends."""
    start_time: Float = 0.0
    """[s] When it starts."""
    end_time: Float = 1.0
    """[s] When it ends."""


ReferenceConfig = tagged("type", {"lissajous": Lissajous, "setpoint": Setpoint,
                                  "minimum_jerk": MinimumJerk}, "lissajous")

Stop = Annotated[float, pydantic.Strict(), Field(allow_inf_nan=True), AfterValidator(
    lambda v: v if not math.isnan(v) else _refuse("", "must be a number or .inf, got nan"))]


@variant
class Sinusoid:
    """Joint torques amplitude sin(angular_frequency t + phase) at every joint (paper: 500
    sin t N m)."""
    type: Literal["sinusoid"] = "sinusoid"
    """The term: sinusoid, step, pulse, noise or wrench."""
    amplitude: per_joint()
    """[N m] One value or one per joint (or {joint: value})."""
    angular_frequency: Float = 1.0
    """[rad/s] Angular frequency."""
    phase: Float = 0.0
    """[rad] Phase."""


@variant
class Step:
    """Joint torques that switch on at ``start``."""
    type: Literal["step"] = "step"
    """The term: step."""
    value: per_joint()
    """[N m] One value or one per joint (or {joint: value})."""
    start: Float = 0.0
    """[s] When it switches on."""


@variant
class Pulse:
    """Joint torques from ``start`` to ``stop``."""
    type: Literal["pulse"] = "pulse"
    """The term: pulse."""
    value: per_joint()
    """[N m] One value or one per joint (or {joint: value})."""
    start: Float
    """[s] When it switches on."""
    stop: Stop
    """[s] When it switches off (.inf: never)."""


@variant
class Noise:
    """Gaussian joint torques, held over each controller period."""
    type: Literal["noise"] = "noise"
    """The term: noise."""
    std: per_joint(NonNegative)
    """[N m] Standard deviation, one value or one per joint."""
    seed: StrictInt = 0
    """Seed of the draws (reproducible)."""


@variant
class Wrench:
    """A wrench at the end-effector point, in world axes."""
    type: Literal["wrench"] = "wrench"
    """The term: wrench."""
    force: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    """[N] Force."""
    moment: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    """[N m] Moment."""
    start: Float = 0.0
    """[s] When it starts."""
    stop: Stop = math.inf
    """[s] When it stops (.inf: never)."""
    measured: StrictBool = False
    """true: behind the F/T sensor (a push on the handle), so the sensor measures it."""


DisturbanceConfig = tagged("type", {"sinusoid": Sinusoid, "step": Step, "pulse": Pulse,
                                    "noise": Noise, "wrench": Wrench}, "sinusoid")

#: The Drake config fields in a scenario: what each does (Drake's own names).
DRAKE_FIELDS = {
    "time_step": "[s] The plant's discrete time step; 0: a continuous plant "
                 "(MultibodyPlantConfig).",
    "use_sampled_output_ports": "Drake's sampled output ports (false here: the controller "
                                "reads the state the torque acts on, with no extra step).",
    "penetration_allowance": "[m] Point contact's penetration allowance "
                             "(set_penetration_allowance).",
    "stiction_tolerance": "[m/s] Regularized friction's stiction tolerance "
                          "(set_stiction_tolerance).",
    "contact_model": "point, hydroelastic, hydroelastic_with_fallback (Drake's ContactModel).",
    "discrete_contact_approximation": "tamsi, sap, similar or lagged (Drake's "
                                      "DiscreteContactApproximation); empty: Drake's default.",
    "sap_near_rigid_threshold": "SAP's near-rigid regime threshold (dimensionless, 0-1).",
    "contact_surface_representation": "triangle or polygon (hydroelastic contact surfaces).",
    "adjacent_bodies_collision_filters": "Filter collisions between bodies joined by a "
                                         "joint.",
    "integration_scheme": "The Simulator's integrator (SimulatorConfig; with a discrete plant "
                          "it steps only the controller's continuous parts).",
    "max_step_size": "[s] The integrator's largest step.",
    "accuracy": "The integrator's target accuracy (error-controlled schemes).",
    "use_error_control": "Error control of the integrator's step.",
    "start_time": "[s] The simulation's start time.",
    "target_realtime_rate": "Pace the simulation at this multiple of real time; 0: as fast "
                            "as it goes.",
    "publish_every_time_step": "Publish at every step (Drake's, deprecated).",
}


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
        fields[f.name] = (tp, Field(getattr(default, f.name),
                                    description=DRAKE_FIELDS.get(f.name)))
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


Terms = Annotated[Optional[List[DisturbanceConfig]], BeforeValidator(
    _one_term, json_schema_input_type=Optional[Union[DisturbanceConfig,
                                                     List[DisturbanceConfig]]])]


@schema
class Scenario:
    """One scenario: the robot, the controller, the reference, the environment and the
    disturbance; a run's duration."""
    name: StrictStr = "scenario"
    """The experiment's name (its results folder)."""
    duration: Positive = 10.0
    """[s] Simulated time."""
    robot: RobotConfig = field(default_factory=RobotConfig)
    """The simulated robot."""
    plant_config: drake_config(
        _default_plant_config(), non_negative=("time_step", "penetration_allowance",
                                               "stiction_tolerance", "sap_near_rigid_threshold")
    ) = field(default_factory=_default_plant_config)
    """Drake's MultibodyPlantConfig (time_step 0: a continuous plant)."""
    simulator_config: drake_config(
        _default_simulator_config(), positive=("max_step_size", "accuracy"),
        non_negative=("target_realtime_rate",),
        choices={"integration_scheme": GetIntegrationSchemes()},
    ) = field(default_factory=_default_simulator_config)
    """Drake's SimulatorConfig."""
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    """The robust impedance controller."""
    reference: ReferenceConfig = field(default_factory=Lissajous)
    """The task reference x_d(t), by ``type``."""
    environment: List[EnvironmentObject] = field(default_factory=list)
    """Static objects welded to the world, by ``shape``."""
    disturbance: Terms = None
    """Joint-torque and wrench terms at the plant that add up (a mapping is one term); the
    controller never sees them."""
    command_fault: Terms = None
    """A planted fault: joint-torque terms (step, pulse, sinusoid, noise) [N m] added to the
    torque the controller sends, ahead of the robot's command path. Unlike ``disturbance``
    (the plant's, which no real robot receives) it reaches every robot: the station's, and a
    Franka through libfranka, whose reflexes then answer it."""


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
