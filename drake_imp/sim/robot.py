"""URDF -> MultibodyPlant: the simulated plant, and the controller's own (perturbed) model.

Published URDFs are taken as they are (``parse_robot``):
- ``package://`` URIs resolve through Drake's PackageMap: package.xml folders above the file
  (Drake's parser finds those), the scenario's ``robot.packages``, and example-robot-data
  whenever it is installed;
- a floating root is welded to the world at ``base_pose``;
- ``locked_joints`` are replaced by welds at the given position (in the plant and the model);
- every remaining 1-DOF joint without an actuator gets one (URDF ``<limit effort>`` is kept as
  data, the plant applies no limit); any other joint is refused, naming it;
- the text is mended where Drake's strict parser refuses authoring slips that have nothing
  to do with control (``urdf_fixes``: collision meshes Drake cannot use for contact, twice
  defined materials, missing meshes, ...), with a notice naming file and line, unless
  ``strict``;
- self-collisions within the robot are filtered.
"""
from __future__ import annotations

import logging
import math
import xml.etree.ElementTree as ET
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.geometry import CollisionFilterDeclaration
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.parsing import PackageMap, Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import BodyIndex, FrameIndex, RotationalInertia, SpatialInertia
from pydrake.systems.framework import Context, DiagramBuilder

from drake_imp.control.model_errors import apply_model_errors
from drake_imp.sim.urdf_fixes import UrdfRefused, prepare_urdf

#: The URDF package of the example-robot-data wheel (found through importlib.metadata).
ERD_PACKAGE = "example-robot-data"


class RobotModelError(ValueError):
    """The URDF cannot be used as it is. ``key``: the RobotDescription key it concerns
    (``urdf``, ``locked_joints.<joint>``, ``packages.<name>``); ``reason``: one line naming the
    joint or link and the fix."""

    def __init__(self, key: str, reason: str):
        super().__init__(f"{key}: {reason}")
        self.key, self.reason = key, reason


@dataclass
class RobotDescription:
    """Where the robot comes from and how it is mounted (plain data; scenario: ``robot:``)."""
    urdf: str                                   # path or package:// URI
    gravity: Sequence[float] = (0.0, 0.0, -9.81)
    packages: Dict[str, str] = field(default_factory=dict)     # name -> folder
    base_position: Sequence[float] = (0.0, 0.0, 0.0)           # m
    base_rpy: Sequence[float] = (0.0, 0.0, 0.0)                # rad
    locked_joints: Dict[str, float] = field(default_factory=dict)   # joint -> rad or m
    # Reflected motor inertia per moving joint (one value: every joint) [kg m^2 or kg].
    rotor_inertia: Tuple[float, ...] = ()
    # The robot's own limits where they differ from the URDF's: (joint, lower, upper,
    # velocity, effort), None where the URDF's stands [rad or m, per s, N m or N].
    joint_limits: Tuple[Tuple[str, Optional[float], Optional[float], Optional[float],
                              Optional[float]], ...] = ()
    # Simulated plant only (parse_robot(..., simulated=True)); the model never has them:
    payload: Optional[Tuple[str, float, Tuple[float, float, float]]] = None  # body, kg, com
    effort_limits: bool = False             # the plant clamps actuation at the URDF limits
    strict: bool = False                    # Drake's strict parser only: no lenient fixes
    link_collision: bool = False            # the links' collision geometry is needed


def _override_limits(plant, joints: Dict[str, Any], overrides,
                     limits: Dict[str, tuple]) -> None:
    """robot.joint_limits: the position and velocity limits set on the joints (the plant's
    and the model's: the reflexes, the guard and the load checks read them there), velocity
    and effort in ``limits`` (joint -> (effort, velocity), what RobotInfo reports) and the
    effort on the joint's actuator, if the URDF gave it one."""
    for name, lower, upper, velocity, effort in overrides:
        joint = joints.get(name)
        if joint is None or joint.num_positions() != 1:
            raise RobotModelError(f"joint_limits.{name}", f"no moving joint named {name!r} "
                                  f"(joints: {', '.join(joints)})")
        lo = joint.position_lower_limits()[0] if lower is None else float(lower)
        hi = joint.position_upper_limits()[0] if upper is None else float(upper)
        if not lo < hi:
            raise RobotModelError(f"joint_limits.{name}", f"lower {lo:g} must be below "
                                  f"upper {hi:g}")
        joint.set_position_limits([lo], [hi])
        old_effort, old_velocity = limits.get(name, (math.inf, math.inf))
        limits[name] = (old_effort if effort is None else float(effort),
                        old_velocity if velocity is None else float(velocity))
        if velocity is not None:
            joint.set_velocity_limits([-float(velocity)], [float(velocity)])
        if effort is not None:
            for a in plant.GetJointActuatorIndices():
                if plant.get_joint_actuator(a).joint().index() == joint.index():
                    plant.get_mutable_joint_actuator(a).set_effort_limit(float(effort))


def _set_rotor_inertia(plant, moving_joints, values: List[float]) -> None:
    """Each moving joint's actuator gets rotor inertia ``values[i]`` with gear ratio 1: its
    reflected inertia, added to A(q)'s diagonal by MultibodyPlant."""
    if len(values) == 1:
        values = values * len(moving_joints)
    if len(values) != len(moving_joints):
        raise RobotModelError("rotor_inertia", f"{len(values)} values for "
                              f"{len(moving_joints)} moving joints")
    by_joint = {plant.get_joint_actuator(a).joint().index(): plant.get_joint_actuator(a)
                for a in plant.GetJointActuatorIndices()}
    for j, value in zip(moving_joints, values):
        by_joint[j.index()].set_default_gear_ratio(1.0)
        by_joint[j.index()].set_default_rotor_inertia(float(value))


@dataclass
class RobotInfo:
    """What parse_robot found, in the plant's velocity order (n actuated 1-DOF joints)."""
    joint_names: List[str]
    effort_limits: np.ndarray       # (n,) N m or N, inf where the URDF gives none
    velocity_limits: np.ndarray     # (n,) rad/s or m/s, inf where none
    notices: List[str] = field(default_factory=list)
    welded_root: Optional[str] = None
    model_instance: object = None


@contextmanager
def _quiet_parser():
    """Drake's parser warns about every URDF tag it ignores (safety_controller, ...)."""
    logger = logging.getLogger("drake")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def example_robot_data_root() -> Optional[Path]:
    """The example-robot-data package folder (with its package.xml), if the wheel is
    installed."""
    try:
        import importlib.metadata as md
        root = Path(md.distribution(ERD_PACKAGE).locate_file(
            "cmeel.prefix/share/example-robot-data"))
    except Exception:  # noqa: BLE001 - not installed
        return None
    return root if (root / "package.xml").is_file() else None


def configure_packages(package_map: PackageMap, packages: Dict[str, str]) -> None:
    for name, folder in packages.items():
        if not Path(folder, "package.xml").is_file() and not Path(folder).is_dir():
            raise RobotModelError(f"packages.{name}", f"no folder {folder}")
        if package_map.Contains(name):
            package_map.Remove(name)
        package_map.Add(name, str(folder))
    erd = example_robot_data_root()
    if erd is not None and not package_map.Contains(ERD_PACKAGE):
        package_map.Add(ERD_PACKAGE, str(erd))


def _add_upstream_packages(package_map: PackageMap, path: Path) -> None:
    """package.xml folders above ``path`` (what Drake's parser does for a file it opens; a
    model parsed from a string needs it done by hand)."""
    for folder in path.resolve().parents:
        xml = folder / "package.xml"
        if xml.is_file():
            try:
                name = ET.parse(xml).getroot().findtext("name")
            except ET.ParseError:
                continue
            if name and not package_map.Contains(name.strip()):
                package_map.AddPackageXml(str(xml))


def resolve_url(url: str, packages: Dict[str, str]) -> Path:
    """The file behind a path or package:// URI (raise RobotModelError naming what is
    missing)."""
    if not url.startswith("package://"):
        return Path(url)
    pm = PackageMap()
    configure_packages(pm, packages)
    name = url[len("package://"):].split("/", 1)[0]
    if not pm.Contains(name):
        hint = (" (pip install example-robot-data)" if name == ERD_PACKAGE else
                f" (add it with robot.packages: {{{name}: FOLDER}})")
        raise RobotModelError("urdf", f"unknown package {name!r}{hint}")
    try:
        return Path(pm.ResolveUrl(url))
    except RuntimeError as e:
        raise RobotModelError("urdf", f"{' '.join(str(e).split())}") from None


def urdf_joint_limits(text: str) -> Dict[str, Tuple[float, float]]:
    """joint name -> (effort, velocity) of the URDF ``<limit>`` tags (inf where absent)."""
    out = {}
    for joint in ET.fromstring(text).findall("joint"):
        lim = joint.find("limit")
        eff = float(lim.get("effort", "inf")) if lim is not None else math.inf
        vel = float(lim.get("velocity", "inf")) if lim is not None else math.inf
        out[joint.get("name")] = (eff if eff > 0 else math.inf, vel if vel > 0 else math.inf)
    return out


def _parser_message(error: Exception, path: Path) -> str:
    """Drake's parse error on one line, naming the user's file (the text parsed from a string
    keeps the file's line numbers, see urdf_fixes)."""
    msg = " ".join(str(error).split())
    return msg.replace("<literal-string>.urdf", str(path))[:400]


def _lock_transform(joint, position: float) -> RigidTransform:
    """X_FM of a revolute or prismatic joint at ``position``."""
    kind = joint.type_name()
    if kind == "revolute":
        return RigidTransform(RotationMatrix(AngleAxis(position, joint.revolute_axis())),
                              np.zeros(3))
    if kind == "prismatic":
        return RigidTransform(position * np.asarray(joint.translation_axis()))
    raise RobotModelError(f"locked_joints.{joint.name()}", f"only revolute and prismatic "
                          f"joints can be locked at a position (this one is {kind})")


def parse_robot(plant: MultibodyPlant, robot: RobotDescription,
                scene_graph=None, simulated: bool = False,
                before_finalize: Optional[Callable] = None) -> RobotInfo:
    """Add the robot to an unfinalized ``plant`` as published (see the module docstring) and
    finalize it. ``simulated``: this is the simulated robot, so the plant-only parts apply
    (payload, URDF effort limits). With ``scene_graph`` (the plant registered as its geometry
    source), collision
    geometry Drake cannot use is dropped and self-collisions are filtered. Raises
    RobotModelError with one line naming the joint or link."""
    path = resolve_url(robot.urdf, robot.packages)
    try:
        text = path.read_text()
    except OSError as e:
        raise RobotModelError("urdf", f"cannot read {path}: {e}") from None
    parser = Parser(plant)
    package_map = parser.package_map()
    configure_packages(package_map, robot.packages)
    _add_upstream_packages(package_map, path)
    try:
        usable, notices = prepare_urdf(
            text, path, lambda name: package_map.GetPath(name)
            if package_map.Contains(name) else None, geometry=scene_graph is not None,
            strict=robot.strict, link_collision=robot.link_collision)
    except UrdfRefused as e:
        raise RobotModelError("urdf", str(e)) from None
    except ValueError as e:             # not well-formed XML
        raise RobotModelError("urdf", f"cannot parse {path}: {e}") from None
    limits = urdf_joint_limits(usable)
    try:
        with _quiet_parser():
            if usable is not text:
                models = parser.AddModelsFromString(usable, "urdf")
            else:
                models = parser.AddModels(str(path))
    except RuntimeError as e:
        raise RobotModelError("urdf", "" + _parser_message(e, path)) from None
    if not models:
        raise RobotModelError("urdf", f"{path.name} holds no model")
    instance = models[0]
    joints = [plant.get_joint(i) for i in plant.GetJointIndices(instance)]
    # A URDF "floating" joint (Drake drops it, leaving a free body) is only a floating base.
    for j in ET.fromstring(text).findall("joint"):
        parent = j.find("parent")
        if j.get("type") == "floating" and (parent is None or parent.get("link") != "world"):
            raise RobotModelError(
                "urdf", f"joint {j.get('name')!r} is a floating joint (6 DOF) inside the "
                f"tree; only revolute/prismatic joints are supported")
    # Mimic joints (Drake: coupler constraints) are only supported locked, both of them.
    mimics = {j.get("name"): j.find("mimic").get("joint")
              for j in ET.fromstring(usable).findall("joint") if j.find("mimic") is not None}
    for follower, leader in mimics.items():
        for name in (follower, leader):
            if name not in robot.locked_joints:
                raise RobotModelError(
                    "locked_joints", f"joint {follower!r} mimics {leader!r} (a coupler "
                    f"constraint the controller does not model); lock both, e.g. "
                    f"robot.locked_joints: {{{leader}: 0.0, {follower}: 0.0}}")
    if mimics:
        for cid in plant.GetConstraintIds():
            plant.RemoveConstraint(cid)
    # Locked joints -> welds at the given position.
    names = {j.name(): j for j in joints}
    for name, position in robot.locked_joints.items():
        if name not in names:
            raise RobotModelError(f"locked_joints.{name}", f"no joint named {name!r} "
                                  f"(joints: {', '.join(names)})")
        joint = names.pop(name)
        X_FM = _lock_transform(joint, float(position))
        for a in plant.GetJointActuatorIndices():
            if plant.get_joint_actuator(a).joint().index() == joint.index():
                plant.RemoveJointActuator(plant.get_joint_actuator(a))
        F, M = joint.frame_on_parent(), joint.frame_on_child()
        plant.RemoveJoint(joint)
        plant.WeldFrames(F, M, X_FM)
    joints = [j for j in names.values()]
    _override_limits(plant, names, robot.joint_limits, limits)
    # A floating root (no joint to the world) is welded at base_pose.
    children = {plant.get_joint(i).child_body().index() for i in plant.GetJointIndices(instance)}
    roots = [plant.get_body(b) for b in plant.GetBodyIndices(instance) if b not in children]
    welded = None
    if len(roots) > 1:
        raise RobotModelError("urdf", f"{len(roots)} root links "
                              f"({', '.join(b.name() for b in roots)}); expected one tree")
    if roots:
        welded = roots[0].name()
        X_WB = RigidTransform(RollPitchYaw(np.asarray(robot.base_rpy, dtype=float)),
                              np.asarray(robot.base_position, dtype=float))
        plant.WeldFrames(plant.world_frame(), roots[0].body_frame(), X_WB)
    # Every moving joint must be a 1-DOF revolute/prismatic joint, actuated.
    actuated = {plant.get_joint_actuator(a).joint().index()
                for a in plant.GetJointActuatorIndices()}
    for j in joints:
        if j.num_velocities() == 0:
            continue
        if j.type_name() not in ("revolute", "prismatic"):
            raise RobotModelError(
                "urdf", f"joint {j.name()!r} is a {j.type_name()} joint "
                f"({j.num_velocities()} DOF); only revolute/prismatic joints are supported "
                f"(fix it with robot.locked_joints: {{{j.name()}: POSITION}} if it is 1-DOF)")
        if j.index() not in actuated:
            effort = limits.get(j.name(), (math.inf, math.inf))[0]
            plant.AddJointActuator(f"{j.name()}_actuator", j, effort_limit=effort)
    if robot.rotor_inertia:
        _set_rotor_inertia(plant, [j for j in joints if j.num_velocities() == 1],
                           list(robot.rotor_inertia))
    plant.mutable_gravity_field().set_gravity_vector(np.asarray(robot.gravity, dtype=float))
    if not (simulated and robot.effort_limits):
        plant.RemoveAllJointActuatorEffortLimits()   # limits are data (RobotInfo), not physics
    if simulated and robot.payload is not None:
        body_name, mass, com = robot.payload
        body = plant.GetBodyByName(body_name, instance)
        payload = plant.AddRigidBody("payload", instance, SpatialInertia.MakeFromCentralInertia(
            mass, np.zeros(3), RotationalInertia(0.0, 0.0, 0.0)))
        plant.WeldFrames(body.body_frame(), payload.body_frame(),
                         RigidTransform(np.asarray(com, dtype=float)))
    after_finalize = before_finalize(plant, instance) if before_finalize else None
    plant.Finalize()
    moving = sorted((j for j in (plant.get_joint(i) for i in plant.GetJointIndices(instance))
                     if j.num_velocities() == 1), key=lambda j: j.velocity_start())
    n = plant.num_velocities()
    if plant.num_positions() != n or len(moving) != n:
        raise RobotModelError("urdf", "only models with q' = v (revolute/prismatic "
                              "joints, no floating base) are supported")
    if n == 0:
        raise RobotModelError("urdf", f"{path.name} has no joint to control (no revolute "
                              f"or prismatic joint that is not fixed or locked)")
    pinned = [f"{j.name()} (at {j.position_lower_limits()[0]:g})" for j in moving
              if j.position_lower_limits()[0] == j.position_upper_limits()[0]]
    if pinned:
        notices.append(f"joint limits with lower = upper pin {', '.join(pinned)} in the "
                       f"simulated plant; to mean it, lock them with robot.locked_joints")
    if scene_graph is not None:
        bodies = [plant.get_body(b) for b in plant.GetBodyIndices(instance)]
        robot_geometry = plant.CollectRegisteredGeometries(bodies)
        scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeWithin(robot_geometry))
    if after_finalize is not None:
        after_finalize(plant, scene_graph, instance)
    return RobotInfo(
        joint_names=[j.name() for j in moving],
        effort_limits=np.array([limits.get(j.name(), (math.inf, math.inf))[0] for j in moving]),
        velocity_limits=np.array([limits.get(j.name(), (math.inf, math.inf))[1]
                                  for j in moving]),
        notices=notices, welded_root=welded, model_instance=instance)


@dataclass(frozen=True)
class ModelInfo:
    num_positions: int
    num_velocities: int
    num_actuators: int
    num_bodies: int               # bodies other than the world
    frames: Tuple[str, ...]
    robot: RobotInfo
    bodies: Tuple[str, ...] = ()  # their names, in body-index order


def _key(robot: RobotDescription) -> tuple:
    """Everything of ``robot`` that the model (not the simulated plant) depends on."""
    path = resolve_url(robot.urdf, robot.packages)
    return (robot.urdf, str(path.resolve()), path.stat().st_mtime,
            tuple(sorted(robot.packages.items())), tuple(robot.base_position),
            tuple(robot.base_rpy), tuple(sorted(robot.locked_joints.items())),
            tuple(robot.gravity), robot.strict, robot.link_collision,
            tuple(robot.rotor_inertia), tuple(robot.joint_limits))


def _from_key(key: tuple) -> RobotDescription:
    (urdf, _, _, packages, position, rpy, locked, gravity, strict, link_collision, rotor,
     joint_limits) = key
    return RobotDescription(urdf, gravity, dict(packages), position, rpy, dict(locked),
                            rotor_inertia=rotor, joint_limits=joint_limits,
                            strict=strict, link_collision=link_collision)


@lru_cache(maxsize=32)
def _model_info_cached(key: tuple) -> ModelInfo:
    # With geometry (a SceneGraph), so that every URDF error surfaces here, at load.
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0),
                                           DiagramBuilder())
    info = parse_robot(plant, _from_key(key), scene_graph)
    frames = tuple(plant.get_frame(FrameIndex(i)).name() for i in range(plant.num_frames()))
    bodies = tuple(plant.get_body(BodyIndex(i)).name() for i in range(1, plant.num_bodies()))
    return ModelInfo(plant.num_positions(), plant.num_velocities(), plant.num_actuators(),
                     plant.num_bodies() - 1, frames, info, bodies)


@lru_cache(maxsize=16)
def _model_plant_cached(key: tuple) -> MultibodyPlant:
    plant = MultibodyPlant(0.0)
    parse_robot(plant, _from_key(key))
    return plant


def shared_model_plant(robot: RobotDescription) -> MultibodyPlant:
    """make_model_plant, parsed once per file and mounting and shared: for read-only use
    through contexts of one's own (load-time checks). A controller gets a plant of its own."""
    return _model_plant_cached(_key(robot))


def load_model_info(robot: "RobotDescription | str | Path") -> ModelInfo:
    """Parse a robot once (cached by file, mtime and mounting) and report its sizes, frame
    names, joints and limits."""
    return _model_info_cached(_key(_as_description(robot, None)))


def add_simulated_plant(builder: DiagramBuilder, robot: "RobotDescription | str | Path",
                        plant_config: MultibodyPlantConfig, gravity=None,
                        before_finalize: Optional[Callable] = None):
    """The simulated robot: parse_robot into a MultibodyPlant (with SceneGraph) built from
    Drake's ``MultibodyPlantConfig``. Joint effort limits are removed so that a discrete plant
    never clips the actuation silently (ideal actuators, as in the paper). ``before_finalize``:
    f(plant, model_instance) adding geometry (environment, tool) before Finalize; it may return
    g(plant, scene_graph, model_instance), called after Finalize (collision filters). Returns
    (plant, scene_graph, RobotInfo)."""
    robot = _as_description(robot, gravity)
    plant, scene_graph = AddMultibodyPlant(plant_config, builder)
    info = parse_robot(plant, robot, scene_graph, simulated=True,
                       before_finalize=before_finalize)
    plant.set_name("plant")
    return plant, scene_graph, info


def _as_description(robot, gravity) -> RobotDescription:
    if isinstance(robot, RobotDescription):
        return robot
    return RobotDescription(urdf=str(robot), gravity=tuple(gravity if gravity is not None
                                                           else (0.0, 0.0, -9.81)))


def make_model_plant(robot: "RobotDescription | str | Path",
                     gravity: Optional[Sequence[float]] = None) -> MultibodyPlant:
    """A separate continuous MultibodyPlant parsed from the URDF (parse_robot, no geometry),
    for the controller's model (never the simulated plant, whose parameters may carry
    plant-only payloads)."""
    plant = MultibodyPlant(0.0)
    parse_robot(plant, _as_description(robot, gravity))
    return plant


def make_controller_model(urdf: "RobotDescription | str | Path",
                          gravity: Optional[Sequence[float]] = None,
                          mass_scale: List[float] | float = 1.0, payload_mass: float = 0.0,
                          end_effector_frame: str = "ee") -> Tuple[MultibodyPlant, Context]:
    """The controller's own model: make_model_plant + a context with apply_model_errors.
    Returns the plant and a context that the controller owns."""
    plant = make_model_plant(urdf, gravity)
    context = plant.CreateDefaultContext()
    apply_model_errors(plant, context, mass_scale, payload_mass, end_effector_frame)
    return plant, context
