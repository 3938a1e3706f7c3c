"""Scenario schema (typed dataclasses) and loading/validation of experiment YAML files.

An experiment file is a base scenario plus named ``cases`` that override parts of it (merged key
by key; ``null`` disables a part; lists replace) and a ``baseline`` case that deviations are
measured against. Loading goes through pydrake's ``yaml_load_typed``; before that, every key is
checked against the schema so that an error names the file and the key path, e.g.
``paper.yaml: cases.proposed.controller.ismc.d_max: expected a number, got 'abc'``.
"""

import copy
import dataclasses
import math
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Dict, List, Optional

import numpy as np
import yaml
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

# The controller's dataclasses live in config.py (usable without YAML); re-exported here.
from drake_imp.control.config import (  # noqa: F401
    AXES,
    ControllerConfig,
    DobConfig,
    ImpedanceConfig,
    IsmcConfig,
    ModelConfig,
    NullspaceConfig,
    check_controller_config,
)
from drake_imp.sim.models import MODELS_DIR, generated_model, octagon_configuration


class ScenarioError(ValueError):
    """A scenario file is invalid; the message names the file and the key path."""


# --------------------------------------------------------------------------- schema
@dataclass(frozen=True)
class Rule:
    """Schema metadata (``typing.Annotated``) that the key pass (_check) applies: a list's
    length, and a bound on a number or on every number of a list."""
    length: Optional[int] = None
    gt: Optional[float] = None
    ge: Optional[float] = None


Vec3 = Annotated[List[float], Rule(length=3)]              # x, y, z (or roll, pitch, yaw)
Positive = Annotated[float, Rule(gt=0.0)]
NonNegative = Annotated[float, Rule(ge=0.0)]
NonNegatives = Annotated[List[float], Rule(ge=0.0)]

@dataclass
class PoseConfig:
    position: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])   # m
    rpy: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])        # rad


@dataclass
class PayloadConfig:
    """A point mass welded to ``body`` in the simulated plant only (unmodelled payload)."""
    body: str = ""
    mass: float = 0.0                   # kg (required: > 0)
    com: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])   # m, in the body frame


@dataclass
class FrictionConfig:
    """Joint friction of the simulated plant only: tau_f = -(b q' + c tanh(q' / v_s))."""
    viscous: NonNegatives = field(default_factory=lambda: [0.0])    # b [N m s/rad]
    coulomb: NonNegatives = field(default_factory=lambda: [0.0])    # c [N m]
    stribeck_velocity: Positive = 0.01                              # v_s [rad/s]


@dataclass
class ContactConfig:
    """A contact material (environment objects, the tool, the links), on Drake's own property
    functions:
    - ``model``: point (Drake point contact: ``stiffness`` [N/m]; two geometries' stiffnesses
      combine in series), hydroelastic (compliant: ``hydroelastic_modulus`` [Pa], and a
      ``resolution_hint`` [m] for spheres and cylinders or a ``slab_thickness`` [m] for a
      halfspace) or rigid_hydroelastic (``resolution_hint`` for spheres and cylinders);
    - ``dissipation``: Hunt-Crossley [s/m] (default 2; TAMSI, similar, lagged and continuous
      plants), ``relaxation_time``: [s] (SAP's dissipation; Drake's default when unset);
    - ``friction``: Coulomb coefficient (static = dynamic).
    ``stiffness`` also serves a hydroelastic geometry in a pair that falls back to point
    contact (``contact_model: hydroelastic_with_fallback``)."""
    VARIANT_KEY: typing.ClassVar[str] = "model"
    VARIANTS: typing.ClassVar[Dict[str, tuple]] = {
        "point": ((), ()),
        "hydroelastic": (("hydroelastic_modulus",), ("resolution_hint", "slab_thickness")),
        "rigid_hydroelastic": ((), ("resolution_hint",))}
    COMMON_KEYS: typing.ClassVar[tuple] = ("stiffness", "dissipation", "relaxation_time",
                                          "friction")
    model: str = "point"
    stiffness: Positive = 1.0e5
    hydroelastic_modulus: Optional[Positive] = None
    resolution_hint: Optional[Positive] = None
    slab_thickness: Optional[Positive] = None
    dissipation: Optional[NonNegative] = None   # None = 2.0 s/m
    relaxation_time: Optional[NonNegative] = None   # None = Drake's default
    friction: NonNegative = 0.0


@dataclass
class ForceSensorConfig:
    """The F/T sensor at the tool: held over each period; optional noise and low-pass."""
    noise_std: NonNegatives = field(default_factory=lambda: [0.0])  # N (N m), per task axis
    seed: int = 0
    time_constant: NonNegative = 0.0    # s; first-order low-pass, 0 = none


@dataclass
class ToolConfig:
    """A collision sphere at the end-effector point. Flat keys: the point-contact shorthand;
    ``contact`` (a ContactConfig) replaces them when given (e.g. a hydroelastic tool)."""
    EXCLUSIVE: typing.ClassVar[Dict[str, tuple]] = {
        "contact": ("stiffness", "dissipation", "friction")}
    frame: Optional[str] = None      # default: the end-effector frame
    radius: Positive = 0.05          # m
    stiffness: Positive = 1.0e9         # N/m (much stiffer than the environment: series springs)
    dissipation: Optional[NonNegative] = None     # s/m, None = 2.0
    friction: NonNegative = 0.0
    contact: Optional[ContactConfig] = None


@dataclass
class RobotConfig:
    urdf: str = "models/planar_8link.urdf"   # path (relative to the scenario file, or the
    #                                          repo) or package:// URI
    end_effector_frame: str = "ee"
    gravity: Vec3 = field(default_factory=lambda: [0.0, -9.81, 0.0])   # m/s^2
    initial_positions: Optional[list[float]] = None    # rad; default: the octagon (n links)
    initial_velocities: Optional[list[float]] = None   # rad/s; default zeros
    packages: Dict[str, str] = field(default_factory=dict)   # package name -> folder
    base_pose: PoseConfig = field(default_factory=PoseConfig)   # where a floating root is welded
    locked_joints: Dict[str, float] = field(default_factory=dict)  # joint -> fixed position
    effort_limits: Optional[str] = None    # "urdf": the plant clamps at the URDF limits too
    payload: Optional[PayloadConfig] = None        # plant only: unknown to the controller
    joint_friction: Optional[FrictionConfig] = None    # plant only
    tool: Optional[ToolConfig] = None
    ft_sensor: ForceSensorConfig = field(default_factory=ForceSensorConfig)
    # What of the robot collides with the environment: "tool" (only the tool sphere) or
    # "links" (the URDF's collision geometry too, with ``link_contact``; the links never
    # collide with each other). Contact on links before the F/T sensor is not measured.
    collision: str = "tool"
    link_contact: ContactConfig = field(default_factory=ContactConfig)


@dataclass
class EnvironmentObject:
    """A static object welded to the world (visual + contact geometry)."""
    VARIANT_KEY: typing.ClassVar[str] = "shape"
    VARIANTS: typing.ClassVar[Dict[str, tuple]] = {
        "box": (("size",), ()), "sphere": (("radius",), ()),
        "cylinder": (("radius", "length"), ()), "halfspace": ((), ())}
    COMMON_KEYS: typing.ClassVar[tuple] = ("name", "pose", "contact")
    name: str = "object"
    shape: str = "box"               # box | sphere | cylinder | halfspace
    size: Annotated[List[float], Rule(length=3, gt=0.0)] = field(
        default_factory=lambda: [0.1, 0.1, 0.1])   # m (box)
    radius: Positive = 0.1           # m (sphere, cylinder)
    length: Positive = 0.1           # m (cylinder)
    pose: PoseConfig = field(default_factory=PoseConfig)   # halfspace: its +z is the normal
    contact: ContactConfig = field(default_factory=ContactConfig)


@dataclass
class OrientationReferenceConfig:
    """R_d(t) = Rot(axis, amplitude sin(angular_frequency t)) R(rpy) for rotation task axes."""
    rpy: Optional[Vec3] = None           # rad; default: the hand orientation at q0
    axis: Vec3 = field(default_factory=lambda: [0.0, 0.0, 1.0])   # world axes
    amplitude: float = 0.0               # rad (0: hold)
    angular_frequency: float = 1.0       # rad/s


@dataclass
class ReferenceConfig:
    """Position reference (lists: one value per *linear* task axis, or one for all) and,
    for rotation task axes, ``orientation``."""
    VARIANT_KEY: typing.ClassVar[str] = "type"
    VARIANTS: typing.ClassVar[Dict[str, tuple]] = {
        "lissajous": ((), ("amplitude", "angular_frequency", "phase", "center")),
        "setpoint": (("position",), ()),
        "minimum_jerk": (("start", "goal"), ("start_time", "end_time"))}
    COMMON_KEYS: typing.ClassVar[tuple] = ("orientation", "anchor")
    type: str = "lissajous"         # lissajous | setpoint | minimum_jerk
    # On a robot (drake-imp control): shift the position reference so that it starts where
    # the hand is at the first status (a robot that does not start at q0 gets no step).
    anchor: bool = False
    amplitude: List[float] = field(default_factory=lambda: [2.5, 2.5])         # m
    angular_frequency: List[float] = field(default_factory=lambda: [0.2, 0.37])  # rad/s
    phase: List[float] = field(default_factory=lambda: [0.0])                  # rad
    center: List[float] = field(default_factory=lambda: [0.0])                 # m
    position: List[float] = field(default_factory=lambda: [0.0])               # m (setpoint)
    start: List[float] = field(default_factory=lambda: [0.0])                  # m (min. jerk)
    goal: List[float] = field(default_factory=lambda: [0.0])                   # m
    start_time: float = 0.0                                                    # s
    end_time: float = 1.0                                                      # s
    orientation: OrientationReferenceConfig = field(default_factory=OrientationReferenceConfig)


@dataclass
class DisturbanceConfig:
    """One disturbance term; ``disturbance:`` is one term or a list of terms that add up.
    Joint torques at every joint (scalar or one per joint) unless ``type: wrench``."""
    VARIANT_KEY: typing.ClassVar[str] = "type"
    VARIANTS: typing.ClassVar[Dict[str, tuple]] = {
        "sinusoid": (("amplitude",), ("angular_frequency", "phase")),
        "step": (("value",), ("start",)), "pulse": (("value", "start", "stop"), ()),
        "noise": (("std",), ("seed",)),
        "wrench": ((), ("force", "moment", "start", "stop", "measured"))}
    type: str = "sinusoid"          # sinusoid | step | pulse | noise | wrench
    amplitude: List[float] = field(default_factory=lambda: [0.0])  # N m (sinusoid)
    angular_frequency: float = 1.0  # rad/s (sinusoid)
    phase: float = 0.0              # rad (sinusoid)
    value: List[float] = field(default_factory=lambda: [0.0])      # N m (step, pulse)
    start: float = 0.0              # s (step, pulse, wrench)
    stop: float = math.inf          # s (pulse, wrench)
    std: NonNegatives = field(default_factory=lambda: [0.0])       # N m (noise)
    seed: int = 0                   # noise: held over each controller period, reproducible
    force: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])    # N, world (wrench)
    moment: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])   # N m, world
    measured: bool = False          # wrench: behind the F/T sensor (a push on the handle)


def _default_plant_config() -> MultibodyPlantConfig:
    return MultibodyPlantConfig(time_step=0.001, use_sampled_output_ports=False)


def _default_simulator_config() -> SimulatorConfig:
    return SimulatorConfig(integration_scheme="runge_kutta3", max_step_size=0.001)


@dataclass
class Scenario:
    name: str = "scenario"
    duration: Positive = 10.0       # s
    robot: RobotConfig = field(default_factory=RobotConfig)
    plant_config: MultibodyPlantConfig = field(default_factory=_default_plant_config)
    simulator_config: SimulatorConfig = field(default_factory=_default_simulator_config)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    environment: list[EnvironmentObject] = field(default_factory=list)
    disturbance: Optional[list[DisturbanceConfig]] = None   # terms that add up (a mapping in
    #                                                         YAML is one term)


@dataclass
class Experiment:
    """A base scenario and its named cases (each a full, merged Scenario)."""
    name: str
    path: Optional[Path]
    cases: Dict[str, Scenario]
    baseline: str
    raw: Dict[str, Any]             # the file's data, for writing "scenario as run"


# --------------------------------------------------------------------------- key checking
def _fields(schema) -> Dict[str, Any]:
    if dataclasses.is_dataclass(schema):
        hints = typing.get_type_hints(schema, include_extras=True)
        return {f.name: hints[f.name] for f in dataclasses.fields(schema)}
    return {f.name: f.type for f in schema.__fields__}


def _is_config(tp) -> bool:
    return dataclasses.is_dataclass(tp) or hasattr(tp, "__fields__")


def _describe(value) -> str:
    return repr(value) if not isinstance(value, (dict, list)) else type(value).__name__


_FLOAT_RE = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def _as_number(data) -> Optional[float]:
    """A YAML number as float, or None. Also takes '1e9'-style strings: PyYAML (YAML 1.1)
    reads an exponent without a sign or dot as a string."""
    if isinstance(data, bool):
        return None
    if isinstance(data, (int, float)):
        return float(data)
    if isinstance(data, str) and _FLOAT_RE.match(data.strip()):
        return float(data)
    return None


#: Float keys where infinity means something (generic paths, list indices as []).
INFINITE_OK = ("disturbance[].stop",)


def _generic(path: str) -> str:
    """``cases.x.disturbance[1].stop`` -> ``disturbance[].stop`` (for INFINITE_OK)."""
    path = re.sub(r"\[\d+\]", "[]", path)
    return re.sub(r"^cases\.[^.]+\.", "", path)


def _check_variant(data: dict, tp, path: str, err) -> None:
    """A schema class with ``VARIANTS`` (tagged by the field ``VARIANT_KEY``): the keys a
    variant requires must be there, and a key that does not apply to it is refused.
    VARIANTS maps each tag to (required keys, optional keys); COMMON_KEYS apply to all."""
    key = tp.VARIANT_KEY
    default = {f.name: f for f in dataclasses.fields(tp)}[key].default
    tag = data.get(key, default)
    if tag not in tp.VARIANTS:
        err(f"{path}.{key}" if path else key,
            f"unknown {tag!r} (known: {', '.join(tp.VARIANTS)})")
    required, optional = tp.VARIANTS[tag]
    missing = [k for k in required if k not in data]
    if missing:
        err(path or "(top level)", f"a {tag} needs {', '.join(missing)}")
    allowed = {key, *required, *optional, *getattr(tp, "COMMON_KEYS", ())}
    extra = [k for k in data if k not in allowed]
    if extra:
        err(f"{path}.{extra[0]}" if path else extra[0],
            f"does not apply to a {tag} (a {tag} takes {', '.join(sorted(allowed))})")


def _apply_rule(rule: Rule, value, path: str, err) -> None:
    values = value if isinstance(value, list) else [value]
    if rule.length is not None and isinstance(value, list) and len(value) != rule.length:
        err(path, f"needs {rule.length} values, got {len(value)}")
    for v in values:
        if rule.gt is not None and not v > rule.gt:
            err(path, "must be positive, got " + str(v) if rule.gt == 0 else
                f"must be > {rule.gt}, got {v}")
        if rule.ge is not None and not v >= rule.ge:
            err(path, "must not be negative, got " + str(v) if rule.ge == 0 else
                f"must be >= {rule.ge}, got {v}")


def _check(data, tp, path: str, err, complete: bool = True) -> Any:
    """Check ``data`` against type ``tp``; return it normalised (scalars -> 1-element lists for
    list-of-number fields). ``err(path, msg)`` raises. Every number must be finite, except
    at INFINITE_OK keys. ``complete``: ``data`` is a whole scenario (not a case's partial
    override), so tagged variants are checked for their required keys too."""
    origin = typing.get_origin(tp)
    if origin is Annotated:
        inner, *rules = typing.get_args(tp)
        out = _check(data, inner, path, err, complete)
        for rule in rules:
            _apply_rule(rule, out, path, err)
        return out
    if origin is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if data is None:
            return None
        return _check(data, args[0], path, err, complete)
    if data is None:
        err(path, "may not be null here")
    if _is_config(tp):
        if not isinstance(data, dict):
            err(path, f"expected a mapping of fields, got {_describe(data)}")
        fields = _fields(tp)
        out = {}
        for key, value in data.items():
            sub = f"{path}.{key}" if path else str(key)
            if key not in fields:
                err(sub, f"unknown key (known: {', '.join(fields)})")
            out[key] = _check(value, fields[key], sub, err, complete)
        if complete and hasattr(tp, "VARIANTS"):
            _check_variant(data, tp, path, err)
        for key, excluded in getattr(tp, "EXCLUSIVE", {}).items():
            clash = [k for k in excluded if key in data and k in data]
            if clash:
                err(f"{path}.{clash[0]}" if path else clash[0],
                    f"does not apply when {key} is given (set it in {key})")
        return out
    if origin is dict:
        key_tp, item = typing.get_args(tp)
        if not isinstance(data, dict):
            err(path, f"expected a mapping, got {_describe(data)}")
        return {str(k): _check(v, item, f"{path}.{k}", err, complete) for k, v in data.items()}
    if origin is list:
        (item,) = typing.get_args(tp)
        if not isinstance(data, list):
            if item is float and _as_number(data) is not None:    # a scalar for the list
                return [_check(data, item, path, err, complete)]
            err(path, f"expected a list, got {_describe(data)}")
        return [_check(v, item, f"{path}[{i}]", err, complete) for i, v in enumerate(data)]
    if tp is float:
        number = _as_number(data)
        if number is None:
            err(path, f"expected a number, got {_describe(data)}")
        if math.isnan(number) or (math.isinf(number) and _generic(path) not in INFINITE_OK):
            err(path, f"must be finite, got {number}")
        return number
    if tp is int:
        if isinstance(data, bool) or not isinstance(data, int):
            err(path, f"expected an integer, got {_describe(data)}")
        return data
    if tp is bool:
        if not isinstance(data, bool):
            err(path, f"expected true or false, got {_describe(data)}")
        return data
    if tp is str:
        if not isinstance(data, str):
            err(path, f"expected a string, got {_describe(data)}")
        return data
    return data


def _build(tp, data, default=None):
    """The typed object of checked ``data`` (the output of _check): dataclasses and Drake's
    config classes from their defaults with the given keys set, lists and mappings of
    typed items, numbers as they are. No YAML round trip."""
    origin = typing.get_origin(tp)
    if origin is Annotated:
        return _build(typing.get_args(tp)[0], data, default)
    if origin is typing.Union:
        if data is None:
            return None
        tp = next(a for a in typing.get_args(tp) if a is not type(None))
        origin = typing.get_origin(tp)
        if origin is Annotated:
            return _build(typing.get_args(tp)[0], data, default)
    if _is_config(tp):
        out = copy.deepcopy(default) if default is not None else tp()
        fields = _fields(tp)
        for key, value in data.items():
            setattr(out, key, _build(fields[key], value, getattr(out, key, None)
                                     if _is_config(fields[key]) else None))
        return out
    if origin is list:
        (item,) = typing.get_args(tp)
        return [_build(item, v) for v in data]
    if origin is dict:
        item = typing.get_args(tp)[1]
        return {k: _build(item, v) for k, v in data.items()}
    return data


def _normalize(data: Dict[str, Any]):
    """YAML shorthands the typed schema cannot hold, rewritten before it is checked:
    ``disturbance: {...}`` (one term) -> a list of one; ``controller.torque_limits: urdf`` and
    ``controller.model.mass_scale: {link: scale}`` are resolved against the robot in
    _validate (returned as ``deferred``)."""
    deferred: Dict[str, Any] = {}
    if not isinstance(data, dict):
        return data, deferred
    if isinstance(data.get("disturbance"), dict):
        data["disturbance"] = [data["disturbance"]]
    # Per-joint lists given as {joint: value}: resolved against the robot's joints.
    maps: Dict[str, Dict[str, Any]] = {}
    for path in _per_joint_paths(data):
        parent, key = _parent(data, path)
        if isinstance(parent, dict) and isinstance(parent.get(key), dict):
            maps[path] = parent[key]
            parent[key] = [0.0]                 # placeholder, replaced in _validate
    if maps:
        deferred["joint_maps"] = maps
    ctrl = data.get("controller")
    if isinstance(ctrl, dict):
        if ctrl.get("torque_limits") == "urdf":
            deferred["torque_limits"] = "urdf"
            ctrl["torque_limits"] = []
        model = ctrl.get("model")
        if isinstance(model, dict) and isinstance(model.get("mass_scale"), dict):
            deferred["mass_scale"] = model["mass_scale"]
            model["mass_scale"] = [1.0]
    return data, deferred


#: Keys that take one value per joint (a list in velocity order, or {joint: value}), and
#: what a joint that a mapping leaves out gets: a number, "q0" (its initial position),
#: "urdf" (its URDF effort limit) or None (every joint must be named).
PER_JOINT_KEYS = {
    "robot.initial_positions": 0.0,
    "robot.initial_velocities": 0.0,
    "robot.joint_friction.viscous": 0.0,
    "robot.joint_friction.coulomb": 0.0,
    "controller.torque_limits": "urdf",
    "controller.nullspace.stiffness": None,
    "controller.nullspace.damping": None,
    "controller.nullspace.posture": "q0",
    "disturbance[].amplitude": 0.0,
    "disturbance[].value": 0.0,
    "disturbance[].std": 0.0,
}


def _per_joint_paths(data: Dict[str, Any]) -> List[str]:
    """The PER_JOINT_KEYS present in ``data``, disturbance terms numbered."""
    out = []
    terms = data.get("disturbance")
    for key in PER_JOINT_KEYS:
        if key.startswith("disturbance[]."):
            if isinstance(terms, list):
                out += [key.replace("[]", f"[{i}]") for i in range(len(terms))]
        else:
            out.append(key)
    return out


_MISSING = object()


def _steps(path: str) -> List[Any]:
    """``a.b[2].c`` -> ["a", "b", 2, "c"]: mapping keys (or attributes) and list indices."""
    return [int(t) if t.isdigit() else t for t in re.findall(r"[^.\[\]]+", path)]


def _lookup(data: Any, steps: List[Any]) -> Any:
    """The value at ``steps`` in nested mappings, lists and objects (attributes), or
    _MISSING."""
    for step in steps:
        if isinstance(step, int):
            if not isinstance(data, list) or step >= len(data):
                return _MISSING
            data = data[step]
        elif isinstance(data, dict):
            data = data.get(step, _MISSING)
        elif _is_config(type(data)):
            data = getattr(data, step, _MISSING)
        else:
            return _MISSING
        if data is _MISSING:
            return _MISSING
    return data


def _parent(data: Any, path: str):
    """(the mapping that holds the last key of ``path``, that key), or (None, key)."""
    *parents, key = _steps(path)
    holder = _lookup(data, parents)
    return (None if holder is _MISSING else holder), key


def joint_order(joint_names: List[str]) -> str:
    """How a per-joint list is read, for error messages."""
    return (f"one per joint in Drake's velocity order ({', '.join(joint_names)}; the tree's "
            f"order, not necessarily the URDF's), or a mapping {{joint: value}}")


#: Tagged mappings (key path -> (tag key, default tag)): a case that changes the tag
#: replaces the mapping instead of merging into it (a step's keys are not a sinusoid's).
TAGGED = {"reference": ("type", "lissajous"), "disturbance": ("type", "sinusoid"),
          "robot.tool.contact": ("model", "point"), "robot.link_contact": ("model", "point")}


def _merge(base: Any, override: Any, path: str = "") -> Any:
    """Key-by-key merge of mappings; ``None`` and non-mappings replace, and so does a tagged
    mapping (TAGGED) whose tag the override changes."""
    if isinstance(base, dict) and isinstance(override, dict):
        if path in TAGGED:
            tag, default = TAGGED[path]
            if tag in override and override[tag] != base.get(tag, default):
                return copy.deepcopy(override)
        out = copy.deepcopy(base)
        for k, v in override.items():
            sub = f"{path}.{k}" if path else str(k)
            out[k] = _merge(base.get(k), v, sub) if k in base else copy.deepcopy(v)
        return out
    return copy.deepcopy(override)


# --------------------------------------------------------------------------- loading
def load_experiment(path: "str | Path | None" = None, *, text: Optional[str] = None,
                    duration: Optional[float] = None, base_dir: "str | Path | None" = None,
                    label: Optional[str] = None) -> Experiment:
    """Load and validate an experiment file (or YAML ``text``, whose relative paths resolve
    against ``base_dir``, default the working directory); raise ScenarioError. ``label``
    names the source in error messages."""
    label = label or (str(path) if path is not None else "<scenario>")

    def err(key: str, msg: str):
        if single_term:         # ``disturbance: {...}`` is read as a list of one term
            key = re.sub(r"^((?:cases\.[^.]+\.)?)disturbance\[0\]", r"\1disturbance", key)
        raise ScenarioError(f"{label}: {key}: {msg}" if key else f"{label}: {msg}")

    single_term = False
    try:
        if text is None:
            text = Path(path).read_text()
        raw = yaml.safe_load(text)
    except FileNotFoundError:
        err("", "no such file")
    except (OSError, UnicodeDecodeError) as e:
        err("", f"cannot read: {e}")
    except yaml.YAMLError as e:
        err("", "not valid YAML: " + " ".join(str(e).split()))
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        err("", f"expected a mapping at the top level, got {_describe(raw)}")

    base = {k: v for k, v in raw.items() if k not in ("cases", "baseline")}
    cases_raw = raw.get("cases") or {}
    single_term = isinstance(base.get("disturbance"), dict) or any(
        isinstance(o, dict) and isinstance(o.get("disturbance"), dict)
        for o in (cases_raw.values() if isinstance(cases_raw, dict) else ()))
    if not isinstance(cases_raw, dict):
        err("cases", f"expected a mapping of case names to overrides, got {_describe(cases_raw)}")
    if not cases_raw:
        cases_raw = {"main": {}}
    _check(_normalize(copy.deepcopy(base))[0], Scenario, "", err, complete=False)
    cases: Dict[str, Scenario] = {}
    for case_name, override in cases_raw.items():
        override = override or {}
        prefix = f"cases.{case_name}"
        if not isinstance(override, dict):
            err(prefix, f"expected a mapping of overrides, got {_describe(override)}")
        merged, deferred = _normalize(_merge(base, override))
        normalized = _normalize(copy.deepcopy(override))[0]
        _check(normalized, Scenario, prefix, err, complete=False)

        def case_err(key: str, msg: str, _o=normalized, _p=prefix):
            err(f"{_p}.{key}" if _has_path(_o, key) else key, msg)

        merged = _check(merged, Scenario, "", case_err)
        if duration is not None:
            merged["duration"] = float(duration)
        scenario = _build(Scenario, merged)

        _validate(scenario, case_err, Path(path).parent if path else Path(base_dir or Path.cwd()),
                  deferred)
        cases[str(case_name)] = scenario
    baseline = raw.get("baseline", next(iter(cases)))
    if not isinstance(baseline, str):
        err("baseline", f"expected a case name, got {_describe(baseline)}")
    if baseline not in cases:
        err("baseline", f"no case named {baseline!r} (cases: {', '.join(cases)})")
    name = next(iter(cases.values())).name if "name" in raw else (
        Path(path).stem if path else "scenario")
    return Experiment(name=name, path=Path(path) if path else None, cases=cases,
                      baseline=str(baseline), raw=raw)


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


def _has_path(data: Any, key: str) -> bool:
    """Whether mappings ``data`` hold the key path ``key`` (``a.b[2].c``)."""
    return isinstance(data, dict) and _lookup(data, _steps(key)) is not _MISSING


def _validate(s: Scenario, bad, base_dir: Path, deferred: Optional[Dict[str, Any]] = None
              ) -> None:
    """The checks the schema cannot express (the key pass has checked types, finiteness,
    bounds, lengths of 3-vectors and tagged variants), one function per section;
    ``bad(key, msg)`` raises. Loads the URDF once."""
    deferred = deferred or {}
    _check_timing(s, bad)
    _check_drake_configs(s, bad)
    info = _check_robot(s, bad, base_dir)
    _resolve_joint_maps(s, deferred.get("joint_maps", {}), info, bad)
    _check_controller(s, info, bad, deferred)
    _check_robot_at_q0(s, info, bad)
    _check_reference(s, bad)
    _check_environment(s, info, bad)
    _check_disturbances(s, info, bad)


def _check_timing(s: Scenario, bad) -> None:
    ts, period = s.plant_config.time_step, s.controller.period
    if not ts >= 0:
        bad("plant_config.time_step", f"must be >= 0 (0 = continuous), got {ts}")
    if ts > 0 and period > 0:
        ratio = period / ts
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            bad("controller.period", f"must be an integer multiple of plant_config.time_step "
                f"({ts}), got {period}")


def _check_robot(s: Scenario, bad, base_dir: Path):
    """The URDF (resolved, parsed with geometry), packages, frames and plant-side keys;
    returns the robot's ModelInfo."""
    from drake_imp.sim.robot import RobotModelError, load_model_info
    r = s.robot
    if not r.urdf.startswith("package://"):
        try:
            r.urdf = str(resolve_urdf(r.urdf, base_dir))
        except FileNotFoundError:
            bad("robot.urdf", f"file not found: {r.urdf}")
    for name, folder in list(r.packages.items()):
        folder_path = Path(folder) if Path(folder).is_absolute() else base_dir / folder
        if not folder_path.is_dir():
            bad(f"robot.packages.{name}", f"no folder {folder_path}")
        r.packages[name] = str(folder_path.resolve())
    try:
        info = load_model_info(robot_description(r))
    except RobotModelError as e:
        bad(f"robot.{e.key}", e.reason)
    except Exception as e:  # noqa: BLE001 - Drake's parser raises RuntimeError
        bad("robot.urdf", f"cannot parse {r.urdf}: " + " ".join(str(e).split())[:300])
    if r.end_effector_frame not in info.frames:
        bad("robot.end_effector_frame", f"no frame {r.end_effector_frame!r} in "
            f"{Path(r.urdf).name} (frames: "
            f"{', '.join(f for f in info.frames if not f.endswith('_parent'))})")
    if r.effort_limits not in (None, "urdf"):
        bad("robot.effort_limits", f"must be urdf or null, got {r.effort_limits!r}")
    if r.effort_limits == "urdf" and not np.all(np.isfinite(info.robot.effort_limits)):
        bad("robot.effort_limits", "the URDF does not give an effort limit for every joint")
    if r.payload is not None:
        if r.payload.body not in info.bodies:
            bad("robot.payload.body", f"no link named {r.payload.body!r} (links: "
                f"{', '.join(info.bodies)})")
        if not r.payload.mass > 0:
            bad("robot.payload.mass", f"must be positive [kg], got {r.payload.mass}")
    if r.tool is not None and r.tool.frame is not None and r.tool.frame not in info.frames:
        bad("robot.tool.frame", f"no frame {r.tool.frame!r}")
    return info


def _check_controller(s: Scenario, info, bad, deferred: Dict[str, Any]) -> None:
    """The controller's keys against the robot: check_controller_config with the robot's n
    (one check for YAML and Python), URDF limits, per-link model errors, initial state."""
    c, n = s.controller, info.num_velocities
    order = joint_order(info.robot.joint_names)
    if s.robot.initial_positions is None:
        s.robot.initial_positions = [float(v) for v in octagon_configuration(n)]
    for key, vec in (("robot.initial_positions", s.robot.initial_positions),
                     ("robot.initial_velocities", s.robot.initial_velocities)):
        if vec is not None and len(vec) != n:
            bad(key, f"needs {n} values ({order}), got {len(vec)}")
    if deferred.get("torque_limits") == "urdf":
        limits = info.robot.effort_limits
        if not np.all(np.isfinite(limits)):
            missing = [j for j, v in zip(info.robot.joint_names, limits) if not math.isfinite(v)]
            bad("controller.torque_limits", f"the URDF gives no <limit effort> for "
                f"{', '.join(missing)}; give one limit per joint [N m] instead")
        c.torque_limits = [float(v) for v in limits]

    def controller_bad(key: str, msg: str):
        if "per joint" in msg:          # say which order a per-joint list is read in
            msg = msg.replace("(one per joint)", f"({order})")
        bad(f"controller.{key}", msg)
    check_controller_config(c, n, controller_bad)
    if c.torque_limits is not None:
        c.torque_limits = broadcast(c.torque_limits, n)
    if "mass_scale" in deferred:            # {link: scale} -> one per body
        scales = [1.0] * info.num_bodies
        for link, scale in deferred["mass_scale"].items():
            if link not in info.bodies:
                bad(f"controller.model.mass_scale.{link}", f"no link named {link!r} (links: "
                    f"{', '.join(info.bodies)})")
            scales[info.bodies.index(link)] = float(scale)
        c.model.mass_scale = scales
    if len(c.model.mass_scale) not in (1, info.num_bodies) or min(c.model.mass_scale) <= 0:
        bad("controller.model.mass_scale", f"needs 1 or {info.num_bodies} positive values")
    for link, offset in c.model.com_offset.items():
        if link not in info.bodies:
            bad(f"controller.model.com_offset.{link}", f"no link named {link!r}")
        if len(offset) != 3:
            bad(f"controller.model.com_offset.{link}", f"needs 3 values, got {offset}")
    fr = s.robot.joint_friction
    if fr is not None:
        for k in ("viscous", "coulomb"):
            if len(getattr(fr, k)) not in (1, n):
                bad(f"robot.joint_friction.{k}", f"needs 1 or {n} values ({order}), got "
                    f"{getattr(fr, k)}")
    if len(s.robot.ft_sensor.noise_std) not in (1, len(c.task_axes)):
        bad("robot.ft_sensor.noise_std", "needs 1 value or one per task axis")
    if (c.external_force.dob or c.external_force.ismc or c.impedance.inertia is not None) \
            and s.robot.tool is None and not any(d.type == "wrench" and d.measured
                                                 for d in (s.disturbance or [])):
        bad("controller.external_force", "needs a force sensor: give robot.tool (contact) or "
            "a measured wrench disturbance")


def _check_reference(s: Scenario, bad) -> None:
    """Per-axis lists have 1 value or one per linear task axis."""
    r = s.reference
    linear = [a for a in s.controller.task_axes if a in ("x", "y", "z")]
    keys = {"lissajous": ("amplitude", "angular_frequency", "phase", "center"),
            "setpoint": ("position",), "minimum_jerk": ("start", "goal")}[r.type]
    for k in keys:
        values = getattr(r, k)
        if linear and len(values) not in (1, len(linear)):
            bad(f"reference.{k}", f"needs 1 or {len(linear)} values (one per linear task axis "
                f"{', '.join(linear)}), got {len(values)}")
    if r.type == "minimum_jerk" and not r.end_time > r.start_time:
        bad("reference.end_time", f"must be after start_time ({r.start_time}), got "
            f"{r.end_time}")
    if not np.any(r.orientation.axis):
        bad("reference.orientation.axis", f"needs 3 finite values, not all 0, got "
            f"{r.orientation.axis}")


def _check_environment(s: Scenario, info, bad) -> None:
    """Object names, every contact material on its shape, and the contact model."""
    names = set()
    for i, obj in enumerate(s.environment):
        if obj.name in names:
            bad(f"environment[{i}].name", f"duplicate object name {obj.name!r}")
        names.add(obj.name)
        _check_material(obj.contact, obj.shape, f"environment[{i}].contact", bad)
    tool = s.robot.tool
    if tool is not None:
        _check_material(tool_material(tool), "sphere",
                        "robot.tool.contact" if tool.contact else "robot.tool", bad)
    if s.robot.collision not in ("tool", "links"):
        bad("robot.collision", f"must be tool or links, got {s.robot.collision!r}")
    if s.robot.collision == "links":
        _check_material(s.robot.link_contact, "mesh", "robot.link_contact", bad)
    _check_contact_model(s, bad)


def _check_disturbances(s: Scenario, info, bad) -> None:
    """Per-joint lists of each term, and a pulse's or wrench's interval."""
    n = info.num_velocities
    order = joint_order(info.robot.joint_names)
    for i, d in enumerate(s.disturbance or []):
        key = "disturbance" if len(s.disturbance) == 1 else f"disturbance[{i}]"
        for k in {"sinusoid": ("amplitude",), "step": ("value",), "pulse": ("value",),
                  "noise": ("std",), "wrench": ()}[d.type]:
            if len(getattr(d, k)) not in (1, n):
                bad(f"{key}.{k}", f"needs 1 or {n} values ({order}), got {getattr(d, k)}")
        if d.type in ("pulse", "wrench") and not d.stop > d.start:
            bad(f"{key}.stop", f"must be after start ({d.start}), got {d.stop}")


def tool_material(tool: ToolConfig) -> ContactConfig:
    """The tool's material: its ``contact`` mapping, or the flat point-contact keys."""
    if tool.contact is not None:
        return tool.contact
    return ContactConfig(model="point", stiffness=tool.stiffness, dissipation=tool.dissipation,
                         friction=tool.friction)


def _check_material(ct: ContactConfig, shape: str, key: str, bad) -> None:
    """One contact material on one shape (sphere, cylinder, box, halfspace, or "mesh" for
    a URDF's link geometry)."""
    if ct.model not in ContactConfig.VARIANTS:
        bad(f"{key}.model", f"unknown {ct.model!r} (known: {', '.join(ContactConfig.VARIANTS)})")
    if ct.model == "point":
        return
    if ct.model == "hydroelastic" and shape == "halfspace" and ct.slab_thickness is None:
        bad(f"{key}.slab_thickness", "a compliant hydroelastic halfspace needs a slab "
            "thickness [m] (the depth of its compliant layer)")
    if shape in ("sphere", "cylinder") and ct.resolution_hint is None:
        bad(f"{key}.resolution_hint", f"a hydroelastic {shape} needs a resolution_hint [m] "
            f"(its mesh's edge length; the forces depend on it)")
    if shape == "mesh":
        bad(f"{key}.model", "the links' URDF geometry takes point contact only here (use "
            "model: point and plant_config.contact_model: hydroelastic_with_fallback)")


def _check_contact_model(s: Scenario, bad) -> None:
    """Combinations Drake would refuse at the first contact, refused at load."""
    if s.plant_config.contact_model != "hydroelastic":
        return
    robot = []
    if s.robot.tool is not None:
        robot.append(("robot.tool", tool_material(s.robot.tool)))
    if s.robot.collision == "links":
        robot.append(("robot.link_contact", s.robot.link_contact))
    world = [(f"environment[{i}].contact", o.contact) for i, o in enumerate(s.environment)]
    for key, ct in robot + world:
        if ct.model == "point":
            bad("plant_config.contact_model", f"hydroelastic (strict) needs hydroelastic "
                f"properties on every contact geometry; {key} is point contact (use "
                f"hydroelastic_with_fallback, or give it model: hydroelastic)")
    for rkey, rct in robot:
        for wkey, wct in world:
            if rct.model == wct.model == "rigid_hydroelastic":
                bad("plant_config.contact_model", f"hydroelastic (strict) cannot make contact "
                    f"between two rigid geometries ({rkey}, {wkey}); make one compliant")


def _check_drake_configs(s: Scenario, bad) -> None:
    """Drake's own config dataclasses: what Drake would refuse later, refused now."""
    sc = s.simulator_config
    if sc.integration_scheme not in GetIntegrationSchemes():
        bad("simulator_config.integration_scheme", f"unknown {sc.integration_scheme!r} "
            f"(known: {', '.join(GetIntegrationSchemes())})")
    for key in ("max_step_size", "accuracy"):
        if not getattr(sc, key) > 0:
            bad(f"simulator_config.{key}", f"must be positive, got {getattr(sc, key)}")
    if not sc.target_realtime_rate >= 0:
        bad("simulator_config.target_realtime_rate", "must not be negative")
    pc = s.plant_config
    for key in ("penetration_allowance", "stiction_tolerance", "sap_near_rigid_threshold"):
        if not getattr(pc, key) >= 0:
            bad(f"plant_config.{key}", f"must not be negative, got {getattr(pc, key)}")
    from pydrake.multibody.plant import AddMultibodyPlant
    from pydrake.systems.framework import DiagramBuilder
    try:                        # Drake checks its enumerations when it builds the plant
        AddMultibodyPlant(pc, DiagramBuilder())[0].Finalize()
    except Exception as e:  # noqa: BLE001 - Drake raises RuntimeError / ValueError
        msg = " ".join(str(e).split())
        key = next((k for k in ("contact_model", "discrete_contact_approximation",
                                "contact_surface_representation") if k in msg
                    or str(getattr(pc, k)) in msg), "")
        bad(f"plant_config.{key}" if key else "plant_config", msg[:300])


def _resolve_joint_maps(s: Scenario, maps: Dict[str, Dict[str, Any]], info, bad) -> None:
    """{joint: value} mappings of per-joint keys -> lists in velocity order (PER_JOINT_KEYS
    says what the joints a mapping leaves out get)."""
    joints = info.robot.joint_names
    for path, mapping in maps.items():
        generic = re.sub(r"\[\d+\]", "[]", path)
        shown = path if not path.startswith("disturbance[") or len(s.disturbance or []) > 1 \
            else path.replace("disturbance[0]", "disturbance")
        default = PER_JOINT_KEYS[generic]
        values = []
        for name, value in mapping.items():
            if str(name) not in joints:
                bad(f"{shown}.{name}", f"no joint named {name!r} (joints, in velocity order: "
                    f"{', '.join(joints)})")
            number = _as_number(value)
            if number is None or not math.isfinite(number):
                bad(f"{shown}.{name}", f"expected a finite number, got {_describe(value)}")
        for i, joint in enumerate(joints):
            if joint in mapping:
                values.append(_as_number(mapping[joint]))
            elif default is None:
                bad(shown, f"a mapping must name every joint; missing: "
                    f"{', '.join(j for j in joints if j not in mapping)}")
            elif default == "q0":
                values.append(float(s.robot.initial_positions[i]) if s.robot.initial_positions
                              else 0.0)
            elif default == "urdf":
                limit = float(info.robot.effort_limits[i])
                if not math.isfinite(limit):
                    bad(shown, f"joint {joint!r} is not named and its URDF gives no <limit "
                        f"effort>")
                values.append(limit)
            else:
                values.append(float(default))
        holder, key = _parent(s, path)
        setattr(holder, key, values)


def _check_robot_at_q0(s: Scenario, info, bad) -> None:
    """The controller's model at q0: the end effector moves, the task Jacobian has full row
    rank, the mass matrix is not singular, and the posture loop is discretely stable (else
    gains that are)."""
    from pydrake.multibody.tree import JacobianWrtVariable

    from drake_imp.control.blocks.task_state import ROTATION_AXES, axis_rows
    from drake_imp.control.config import nullspace_gains
    from drake_imp.control.model_errors import apply_model_errors
    from drake_imp.sim.robot import shared_model_plant
    c = s.controller
    model = shared_model_plant(robot_description(s.robot))
    ctx = model.CreateDefaultContext()
    apply_model_errors(model, ctx, c.model.mass_scale, c.model.payload_mass,
                       s.robot.end_effector_frame, c.model.com_offset)
    joints = info.robot.joint_names
    q0 = np.asarray(s.robot.initial_positions, dtype=float)
    model.SetPositions(ctx, q0)
    ee = model.GetFrameByName(s.robot.end_effector_frame)
    moving = [i for i in model.GetJointIndices() if model.get_joint(i).num_velocities() > 0]
    if ee.body().index() not in set(model.GetBodiesKinematicallyAffectedBy(moving)):
        bad("robot.end_effector_frame", f"no joint moves frame {ee.name()!r} (it is on link "
            f"{ee.body().name()!r}, welded to the world)")
    A = model.CalcMassMatrix(ctx)
    eig, vec = np.linalg.eigh(A)
    if not eig[0] > 1e-7 * max(eig[-1], 1e-300):       # cond(A) > 1e7: singular
        names = [joints[i] for i in np.argsort(-np.abs(vec[:, 0])) if abs(vec[i, 0]) > 0.2]
        bad("robot.urdf", f"the mass matrix is singular at q0 (smallest eigenvalue "
            f"{eig[0]:.2g}, largest {eig[-1]:.3g}) along joints {', '.join(names)}: links "
            f"without mass or inertia; lock those joints (robot.locked_joints) or give the "
            f"links inertia")
    axes = list(c.task_axes)
    rows = axis_rows(axes)
    world = model.world_frame()
    if any(a in ROTATION_AXES for a in axes):
        J = model.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, ee, np.zeros(3),
                                              world, world)[rows, :]
    else:
        J = model.CalcJacobianTranslationalVelocity(ctx, JacobianWrtVariable.kV, ee,
                                                    np.zeros(3), world, world)[rows, :]
    dead = [a for a, row in zip(axes, J) if not np.any(np.abs(row) > 1e-12)]
    if dead:
        bad("controller.task_axes", f"no joint moves {ee.name()!r} along {', '.join(dead)} at "
            f"q0 (an axis the arm cannot move, or a singular pose); control fewer axes or "
            f"start elsewhere (robot.initial_positions)")
    sv = np.linalg.svd(J, compute_uv=False)
    if len(sv) < len(axes) or sv[-1] <= 1e-6 * sv[0]:
        bad("robot.initial_positions", f"the task Jacobian at q0 has rank < {len(axes)} "
            f"(singular values {', '.join(f'{v:.2g}' for v in sv)}): q0 is a singular pose "
            f"for the axes {', '.join(axes)}; start elsewhere or control fewer axes")
    ns = c.nullspace
    if ns is None:
        return
    kp, kd = nullspace_gains(ns, A)
    T = c.period
    ratio = float(np.max(np.linalg.eigvals(np.linalg.solve(A, np.diag(kd))).real)) * T
    if ratio >= 2.0:
        # Kd = 2 zeta w diag(A): ratio(w) = 2 zeta w T max eig(A^-1 diag(A)).
        zeta = float(ns.damping_ratio) if ns.natural_frequency is not None else 1.0
        lam = float(np.max(np.linalg.eigvals(np.linalg.solve(A, np.diag(np.diag(A)))).real))
        w_max = 2.0 / (2.0 * max(zeta, 1e-12) * T * lam)
        w = float(f"{0.8 * w_max:.2g}")
        bad("controller.nullspace.damping" if ns.natural_frequency is None else
            "controller.nullspace.natural_frequency",
            f"max eig(A(q0)^-1 Kd) T = {ratio:.3g} >= 2: the posture loop is unstable at this "
            f"period; gains that meet it: nullspace: {{natural_frequency: {w:g}, "
            f"damping_ratio: {zeta:g}}} (stable below {w_max:.3g} rad/s)")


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
                            locked_joints=dict(robot.locked_joints))


def broadcast(values: List[float], size: int) -> List[float]:
    """A validated 1-or-size list as a list of ``size`` floats."""
    return [float(values[0])] * size if len(values) == 1 else [float(v) for v in values]
