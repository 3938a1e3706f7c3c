"""Loading and validation of experiment YAML files against the schema (``schema.py``).

An experiment file is a base scenario plus named ``cases`` that override parts of it (merged key
by key; ``null`` disables a part; lists replace) and a ``baseline`` case that deviations are
measured against. Each merged case is validated against the schema, then by one domain check
per section against the robot. An error is one line naming the file and the key path, e.g.
``paper.yaml: cases.proposed.controller.ismc.d_max: expected a number, got 'abc'``.
"""

import copy
import dataclasses
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import pydantic
import yaml

from drake_imp.control.config import check_controller_config
from drake_imp.sim.models import octagon_configuration
from drake_imp.sim.schema import (
    ContactConfig,
    Scenario,
    broadcast,
    resolve_urdf,
    robot_description,
    schema_at,
    schema_fields,
    tool_material,
)


class ScenarioError(ValueError):
    """A scenario file is invalid; the message names the file and the key path."""


@dataclass
class Experiment:
    """A base scenario and its named cases (each a full, merged Scenario)."""
    name: str
    path: Optional[Path]
    cases: Dict[str, Scenario]
    baseline: str
    raw: Dict[str, Any]             # the file's data, for writing "scenario as run"


# --------------------------------------------------------------------------- schema errors
_EXPECTED = {"float_type": "a number", "int_type": "an integer", "bool_type": "true or false",
             "string_type": "a string", "list_type": "a list", "dict_type": "a mapping",
             "dataclass_type": "a mapping of fields", "model_type": "a mapping of fields",
             "model_attributes_type": "a mapping of fields"}


def _describe(value) -> str:
    return repr(value) if not isinstance(value, (dict, list)) else type(value).__name__


def schema_error(e: pydantic.ValidationError, data: Any) -> Tuple[str, str]:
    """(key path, message) of the first error of a validation of ``data``."""
    errors = e.errors()
    er = errors[0]
    kind, ctx, value = er["type"], er.get("ctx") or {}, er.get("input")
    loc = list(er["loc"])
    tag = loc[-2].split("=")[1] if len(loc) > 1 and "=" in str(loc[-2]) else None
    steps = [s for s in loc if "=" not in str(s)]
    if kind in ("missing_argument", "missing"):
        names = [x["loc"][-1] for x in errors if x["type"] == kind
                 and list(x["loc"][:-1]) == loc[:-1]]
        steps.pop()
        msg = f"a {tag} needs {', '.join(names)}" if tag else f"needs {', '.join(names)}"
    elif kind in ("unexpected_keyword_argument", "extra_forbidden"):
        known = ", ".join(schema_fields(schema_at(loc[:-1])))
        msg = (f"does not apply to a {tag} (a {tag} takes {known})" if tag else
               f"unknown key (known: {known})")
    elif kind == "union_tag_invalid":
        key, name = ctx["tag"].split("=")
        steps.append(key)
        known = ", ".join(t.split("=")[1] for t in re.findall(r"'([^']+)'",
                                                               ctx["expected_tags"]))
        msg = f"unknown {name!r} (known: {known})"
    elif kind in _EXPECTED:
        msg = f"expected {_EXPECTED[kind]}, got {_describe(value)}"
    elif kind == "finite_number":
        msg = f"must be finite, got {value}"
    elif kind in ("greater_than", "greater_than_equal"):
        bound = ctx.get("gt", ctx.get("ge"))
        word = {("greater_than", 0): "must be positive",
                ("greater_than_equal", 0): "must not be negative"}.get(
            (kind, bound), f"must be {'>' if kind == 'greater_than' else '>='} {bound}")
        msg = f"{word}, got {float(value)}"
    elif kind in ("too_short", "too_long"):
        bound = ctx.get("min_length") if kind == "too_short" else ctx.get("max_length")
        msg = (f"needs {'at least' if kind == 'too_short' else 'at most'} {bound} "
               f"value{'s' * (bound != 1)}, got {ctx.get('actual_length')}")
    elif kind == "literal_error":
        msg = f"must be {ctx['expected'].replace(chr(39), '')}, got {_describe(value)}"
    else:                                   # a validator's own message (at_key, value_error)
        steps += [s for s in str(ctx.get("key", "")).split(".") if s]
        msg = er["msg"].removeprefix("Value error, ")
    if steps and steps[-1] == 0 and not isinstance(_lookup(data, steps[:-1]), list):
        steps.pop()                         # a scalar given for a list: no index
    path = "".join(f"[{s}]" if isinstance(s, int) else f".{s}" for s in steps).lstrip(".")
    return path, msg


# --------------------------------------------------------------------------- loading
class _Loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    """The safe loader, libyaml's parser where PyYAML has it (7x faster than the Python
    parser on a scenario file, the same values); YAML 1.2 floats: PyYAML (YAML 1.1) reads
    ``1e9`` (no dot, no exponent sign) as a string."""


_Loader.add_implicit_resolver("tag:yaml.org,2002:float", re.compile(
    r"^[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+$"), list("-+0123456789."))


def _steps(path: str) -> List[Any]:
    """``a.b[2].c`` -> ["a", "b", 2, "c"]: mapping keys (or attributes) and list indices."""
    return [int(t) if t.isdigit() else t for t in re.findall(r"[^.\[\]]+", path)]


_MISSING = object()


def _lookup(data: Any, steps: List[Any]) -> Any:
    """The value at ``steps`` in nested mappings, lists and objects (attributes), or
    _MISSING."""
    for step in steps:
        if isinstance(step, int):
            data = data[step] if isinstance(data, list) and step < len(data) else _MISSING
        elif isinstance(data, dict):
            data = data.get(step, _MISSING)
        else:
            data = getattr(data, step, _MISSING) if dataclasses.is_dataclass(data) \
                else _MISSING
        if data is _MISSING:
            return _MISSING
    return data


#: Tagged mappings (key path -> (tag key, default tag)): a case that changes the tag
#: replaces the mapping instead of merging into it (a step's keys are not a sinusoid's).
TAGGED = {"reference": ("type", "lissajous"), "disturbance": ("type", "sinusoid"),
          "command_fault": ("type", "sinusoid"),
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


def load_experiment(path: "str | Path | None" = None, *, text: Optional[str] = None,
                    duration: Optional[float] = None, base_dir: "str | Path | None" = None,
                    label: Optional[str] = None, check_loop: bool = True) -> Experiment:
    """Load and validate an experiment file (or YAML ``text``, whose relative paths resolve
    against ``base_dir``, default the working directory); raise ScenarioError. ``label``
    names the source in error messages. ``check_loop``: refuse a case whose linear loop is
    unstable behind the robot's driver (driver_loop_verdict); a study explores such points
    on purpose and only notes them."""
    label = label or (str(path) if path is not None else "<scenario>")

    def err(key: str, msg: str, override: Any = None, case: str = ""):
        if case and _lookup(override, _steps(key)) is not _MISSING:
            key = f"cases.{case}.{key}"             # the case's own key
        for term in single_term:    # ``disturbance: {...}`` is read as a list of one term
            key = re.sub(rf"^((?:cases\.[^.]+\.)?){term}\[0\]", rf"\1{term}", key)
        raise ScenarioError(f"{label}: {key}: {msg}" if key else f"{label}: {msg}")

    def validated(data: Dict[str, Any], override: Any, case: str, partial: bool = False):
        try:
            return pydantic.TypeAdapter(Scenario).validate_python(data)
        except pydantic.ValidationError as e:
            if partial and all(x["type"] == "missing_argument" for x in e.errors()):
                return None                 # a base that its cases complete
            err(*schema_error(e, data), override, case)

    single_term: tuple = ()
    try:
        raw = yaml.load(Path(path).read_text() if text is None else text, Loader=_Loader)
    except FileNotFoundError:
        err("", "no such file")
    except (OSError, UnicodeDecodeError) as e:
        err("", f"cannot read: {e}")
    except yaml.YAMLError as e:
        err("", "not valid YAML: " + " ".join(str(e).split()))
    raw = {} if raw is None else raw
    if not isinstance(raw, dict):
        err("", f"expected a mapping at the top level, got {_describe(raw)}")
    base = {k: v for k, v in raw.items() if k not in ("cases", "baseline")}
    cases_raw = raw.get("cases") or {"main": {}}
    if not isinstance(cases_raw, dict):
        err("cases", f"expected a mapping of case names to overrides, got {_describe(cases_raw)}")
    single_term = tuple(term for term in TERMS if isinstance(base.get(term), dict) or any(
        isinstance(o, dict) and isinstance(o.get(term), dict) for o in cases_raw.values()))
    validated(base, None, "", partial=True)
    folder = Path(path).parent if path else Path(base_dir or Path.cwd())
    cases: Dict[str, Scenario] = {}
    for case_name, override in cases_raw.items():
        override = override or {}
        if not isinstance(override, dict):
            err(f"cases.{case_name}", f"expected a mapping of overrides, got "
                f"{_describe(override)}")
        merged = _merge(base, override)
        if duration is not None:
            merged["duration"] = float(duration)
        scenario = validated(merged, override, case_name)
        def case_bad(k, m, _o=override, _c=case_name):
            err(k, m, _o, _c)
        _validate(scenario, case_bad, folder)
        if check_loop:
            verdict = driver_loop_verdict(scenario)
            if verdict is not None and not verdict.stable:
                case_bad(f"controller.{verdict.key}" if verdict.key else "robot.driver",
                         driver_loop_message(scenario, verdict))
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


# --------------------------------------------------------------------------- domain checks
def driver_loop_verdict(s: Scenario):
    """The linear loop (impedance + DOB + the driver's delay and low-pass, one decoupled
    task axis: control/stability.py) of a case behind a driver with a torque path; None
    without one."""
    from drake_imp.control.config import nullspace_gains
    from drake_imp.control.stability import check_linear_loop, check_posture_loop
    from drake_imp.sim.robot import shared_model_plant
    dr, c = s.robot.driver, s.controller
    # A measurement delay adds to the command's: the loop's delay is their sum.
    delay = dr.command_delay + dr.measurement_delay
    fv = dr.velocity.differentiate
    if not (delay or dr.torque_filter_hz is not None or fv):
        return None
    aware = c.driver_model is not None
    from drake_imp.control.config import impedance_axes
    imp = impedance_axes(c.impedance, c.task_axes)     # the loop per axis of its frame
    verdict = check_linear_loop(imp.K, imp.B, c.period,
                                delay, dr.torque_filter_hz,
                                None if c.dob is None else c.dob.time_constant,
                                2 if c.dob is None else c.dob.order, aware=aware,
                                differentiate_hz=fv)
    ns = c.nullspace
    if not verdict.stable or ns is None:
        return verdict
    model = shared_model_plant(robot_description(s.robot))
    ctx = model.CreateDefaultContext()
    model.SetPositions(ctx, np.asarray(s.robot.initial_positions, dtype=float))
    A = model.CalcMassMatrix(ctx)
    Kp, Kd = nullspace_gains(ns, A)
    posture = check_posture_loop(A, Kp, Kd, c.period, delay, dr.torque_filter_hz,
                                 ns.dob_time_constant, aware=aware, differentiate_hz=fv)
    if posture.stable or posture.key != "nullspace" or not posture.fix:
        return posture
    scale = float(posture.fix)          # a setting that passes, in the scenario's own terms
    if ns.natural_frequency is not None:
        posture.key, posture.fix = "nullspace.natural_frequency", (
            f"nullspace: {{natural_frequency: {float(ns.natural_frequency) / scale:.3g}}}")
    else:
        posture.key, posture.fix = "nullspace", (
            f"nullspace: {{stiffness: {float(np.max(Kp)) / scale ** 2:.4g}, damping: "
            f"{float(np.max(Kd)) / scale:.4g}}}")
    return posture


def driver_loop_message(s: Scenario, verdict) -> str:
    dr = s.robot.driver
    parts = [f"{dr.command_delay}-period delay" if not dr.measurement_delay else
             f"{dr.command_delay}-period command and {dr.measurement_delay}-period "
             "measurement delay"]
    if dr.torque_filter_hz:
        parts.append(f"{dr.torque_filter_hz:g} Hz low-pass")
    if dr.velocity.differentiate:
        parts.append(f"velocity differentiated through {dr.velocity.differentiate:g} Hz")
    what = "the driver's " + (" and ".join(parts) if len(parts) < 3 else
                              ", ".join(parts[:-1]) + " and " + parts[-1])
    fix = f"; stable with {verdict.fix}" if verdict.fix else ""
    part = "the null-space posture loop (its fastest mode of A(q0))" if \
        verdict.part == "posture" else "the linear loop (impedance + DOB, one decoupled " \
        "task axis)"
    return (f"{part} is unstable behind {what} at T = {s.controller.period:g} s (spectral "
            f"radius {verdict.radius:.4f}){fix}")


def _validate(s: Scenario, bad, base_dir: Path) -> None:
    """The checks the schema cannot express (it has checked types, finiteness, bounds, fixed
    lengths and tagged variants), one function per section; ``bad(key, msg)`` raises. Loads
    the URDF once."""
    _check_timing(s, bad)
    _check_drake_configs(s, bad)
    info = _check_robot(s, bad, base_dir)
    _resolve_joint_maps(s, info, bad)
    _check_controller(s, info, bad)
    _check_robot_at_q0(s, info, bad)
    _check_reference(s, bad)
    _check_environment(s, info, bad)
    _check_disturbances(s, info, bad)


def _check_timing(s: Scenario, bad) -> None:
    ts, period = s.plant_config.time_step, s.controller.period
    if ts > 0:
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
    if r.effort_limits == "urdf" and not np.all(np.isfinite(info.robot.effort_limits)):
        bad("robot.effort_limits", "the URDF does not give an effort limit for every joint")
    if r.payload is not None and r.payload.body not in info.bodies:
        bad("robot.payload.body", f"no link named {r.payload.body!r} (links: "
            f"{', '.join(info.bodies)})")
    if r.tool is not None and r.tool.frame is not None and r.tool.frame not in info.frames:
        bad("robot.tool.frame", f"no frame {r.tool.frame!r}")
    return info


def _check_controller(s: Scenario, info, bad) -> None:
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
    def controller_bad(key: str, msg: str):
        if "per joint" in msg:          # say which order a per-joint list is read in
            msg = msg.replace("(one per joint)", f"({order})")
        bad(f"controller.{key}", msg)
    check_controller_config(c, n, controller_bad)
    if c.torque_limits is not None:
        c.torque_limits = broadcast(c.torque_limits, n)
    if isinstance(c.model.mass_scale, dict):            # {link: scale} -> one per body
        scales = [1.0] * info.num_bodies
        for link, scale in c.model.mass_scale.items():
            if link not in info.bodies:
                bad(f"controller.model.mass_scale.{link}", f"no link named {link!r} (links: "
                    f"{', '.join(info.bodies)})")
            scales[info.bodies.index(link)] = float(scale)
        c.model.mass_scale = scales
    if len(c.model.mass_scale) not in (1, info.num_bodies):
        bad("controller.model.mass_scale", f"needs 1 or {info.num_bodies} positive values")
    for link in c.model.com_offset:
        if link not in info.bodies:
            bad(f"controller.model.com_offset.{link}", f"no link named {link!r}")
    fr = s.robot.joint_friction
    if fr is not None:
        for k in ("viscous", "coulomb"):
            if len(getattr(fr, k)) not in (1, n):
                bad(f"robot.joint_friction.{k}", f"needs 1 or {n} values ({order}), got "
                    f"{getattr(fr, k)}")
    dr = s.robot.driver
    dm = c.driver_model
    if dm is not None and dm.mirror:
        if dm.command_delay or dm.measurement_delay or dm.torque_filter_hz is not None or \
                dm.torque_rate_limit is not None or dm.rate_limiter != "libfranka":
            bad("controller.driver_model.mirror", "takes the robot's driver values "
                "(robot.driver); give mirror or the values, not both")
        dm.command_delay, dm.torque_filter_hz = dr.command_delay, dr.torque_filter_hz
        dm.rate_limiter = dr.rate_limiter
        dm.measurement_delay = dr.measurement_delay
        dm.torque_rate_limit = None if dr.torque_rate_limit is None else \
            list(dr.torque_rate_limit)
    for key, vec in (("torque_rate_limit", dr.torque_rate_limit),
                     ("position_noise", dr.position_noise), ("velocity.noise", dr.velocity.noise)):
        if vec is not None and len(vec) not in (1, n):
            bad(f"robot.driver.{key}", f"needs 1 or {n} values ({order}), got {vec}")
    if dr.velocity.differentiate is not None and any(dr.velocity.noise):
        bad("robot.driver.velocity", "noise (the driver's own estimate) and differentiate "
            "(v from the measured q) exclude each other: give one")
    if len(s.robot.ft_sensor.noise_std) not in (1, len(c.task_axes)):
        bad("robot.ft_sensor.noise_std", "needs 1 value or one per task axis")
    if len(dr.force_torque_noise) not in (1, len(c.task_axes)):
        bad("robot.driver.force_torque_noise", "needs 1 value or one per task axis")
    if any(dr.force_torque_noise) and any(s.robot.ft_sensor.noise_std):
        bad("robot.driver.force_torque_noise", "and robot.ft_sensor.noise_std are the same "
            "sensor's noise: give one")
    sensed = has_force_sensor(s)
    cc = c.collision
    if cc is not None:
        if cc.ft_wrench is None:
            cc.ft_wrench = sensed
        elif cc.ft_wrench and not sensed:
            bad("controller.collision.ft_wrench", "needs a force sensor: give robot.tool "
                "(contact) or a measured wrench disturbance")
    if (c.external_force.dob or c.external_force.ismc or c.impedance.inertia is not None) \
            and s.robot.tool is None and not any(d.type == "wrench" and d.measured
                                                 for d in (s.disturbance or [])):
        bad("controller.external_force", "needs a force sensor: give robot.tool (contact) or "
            "a measured wrench disturbance")


def has_force_sensor(s: Scenario) -> bool:
    """The scenario's robot has an F/T sensor at the hand (a tool, or a measured push)."""
    return s.robot.tool is not None or any(d.type == "wrench" and d.measured
                                           for d in (s.disturbance or []))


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
    if r.type == "minimum_jerk" and len(linear) != len(s.controller.task_axes):
        bad("reference.type", "minimum_jerk moves position axes only; the task has rotation "
            f"axes {[a for a in s.controller.task_axes if a not in linear]} (use lissajous or "
            "setpoint with reference.orientation, or a task of x, y, z)")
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
    if s.robot.collision == "links":
        _check_material(s.robot.link_contact, "mesh", "robot.link_contact", bad)
    _check_contact_model(s, bad)


def _check_disturbances(s: Scenario, info, bad) -> None:
    """Per-joint lists of each term, and a pulse's or wrench's interval; a command fault is
    a joint torque (no wrench)."""
    n = info.num_velocities
    order = joint_order(info.robot.joint_names)
    for name, i, d in _terms(s):
        key = name if len(getattr(s, name)) == 1 else f"{name}[{i}]"
        if name == "command_fault" and d.type == "wrench":
            bad(f"{key}.type", "a command fault is a joint torque the controller sends "
                "(step, pulse, sinusoid or noise), not a wrench on the hand")
            continue
        for k in {"sinusoid": ("amplitude",), "step": ("value",), "pulse": ("value",),
                  "noise": ("std",), "wrench": ()}[d.type]:
            if len(getattr(d, k)) not in (1, n):
                bad(f"{key}.{k}", f"needs 1 or {n} values ({order}), got {getattr(d, k)}")
        if d.type in ("pulse", "wrench") and not d.stop > d.start:
            bad(f"{key}.stop", f"must be after start ({d.start}), got {d.stop}")


def _check_material(ct: ContactConfig, shape: str, key: str, bad) -> None:
    """One contact material on one shape (sphere, cylinder, box, halfspace, or "mesh" for
    a URDF's link geometry)."""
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
    """The plant config's enumerations: what Drake would refuse later, refused now."""
    pc = s.plant_config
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


#: Keys that take one value per joint (a list in velocity order, or {joint: value}), and
#: what a joint that a mapping leaves out gets: a number, "q0" (its initial position),
#: "urdf" (its URDF effort limit) or None (every joint must be named).
PER_JOINT_KEYS = {
    "robot.initial_positions": 0.0,
    "robot.initial_velocities": 0.0,
    "robot.joint_friction.viscous": 0.0,
    "robot.joint_friction.coulomb": 0.0,
    "robot.driver.torque_rate_limit": None,
    "controller.torque_limits": "urdf",
    "controller.nullspace.stiffness": None,
    "controller.nullspace.damping": None,
    "controller.nullspace.posture": "q0",
    "controller.collision.thresholds": None,
    "controller.collision.stop_damping": None,
    "disturbance[].amplitude": 0.0,
    "disturbance[].value": 0.0,
    "disturbance[].std": 0.0,
    "command_fault[].amplitude": 0.0,
    "command_fault[].value": 0.0,
    "command_fault[].std": 0.0,
}

#: The scenario keys that hold lists of joint-torque terms.
TERMS = ("disturbance", "command_fault")


def _terms(s: Scenario):
    """(key, index, term) of every disturbance and command-fault term."""
    return [(name, i, d) for name in TERMS for i, d in enumerate(getattr(s, name) or [])]


def joint_order(joint_names: List[str]) -> str:
    """How a per-joint list is read, for error messages."""
    return (f"one per joint in Drake's velocity order ({', '.join(joint_names)}; the tree's "
            f"order, not necessarily the URDF's), or a mapping {{joint: value}}")


def _resolve_joint_maps(s: Scenario, info, bad) -> None:
    """{joint: value} mappings (and ``torque_limits: urdf``) of the PER_JOINT_KEYS -> lists in
    velocity order (PER_JOINT_KEYS says what the joints a mapping leaves out get)."""
    joints, limits = info.robot.joint_names, info.robot.effort_limits
    def terms(path: str):
        return range(len(getattr(s, path.split("[")[0]) or [])) if "[]" in path else [0]
    for path in [p.replace("[]", f"[{i}]") for p in PER_JOINT_KEYS for i in terms(p)]:
        *parent, key = _steps(path)
        holder = _lookup(s, parent)
        mapping = getattr(holder, key, None) if holder is not _MISSING else None
        default = PER_JOINT_KEYS[re.sub(r"\[\d+\]", "[]", path)]
        if mapping == "urdf":
            missing = [j for j, v in zip(joints, limits) if not math.isfinite(v)]
            if missing:
                bad(path, f"the URDF gives no <limit effort> for {', '.join(missing)}; give "
                    f"one limit per joint [N m] instead")
            mapping = {}
        if not isinstance(mapping, dict):
            continue
        for name in mapping:
            if name not in joints:
                bad(f"{path}.{name}", f"no joint named {name!r} (joints, in velocity order: "
                    f"{', '.join(joints)})")
        if default is None and set(mapping) != set(joints):
            bad(path, f"a mapping must name every joint; missing: "
                f"{', '.join(j for j in joints if j not in mapping)}")
        q0 = s.robot.initial_positions or [0.0] * len(joints)
        values = []
        for i, joint in enumerate(joints):
            if joint in mapping:
                values.append(mapping[joint])
            elif default == "urdf":
                if not math.isfinite(limits[i]):
                    bad(path, f"joint {joint!r} is not named and its URDF gives no <limit "
                        f"effort>")
                values.append(float(limits[i]))
            else:
                values.append(float(q0[i]) if default == "q0" else default)
        setattr(holder, key, values)


def _check_q0_in_limits(model, q0: np.ndarray, bad) -> None:
    """q0 inside every joint's position limits (the URDF's <limit lower upper>): a q0 beyond
    one is thrown back at t = 0 by a discrete plant's joint limits (a kinova below its joint
    5's limit moved the hand 49 mm in the first step)."""
    lo, hi = model.GetPositionLowerLimits(), model.GetPositionUpperLimits()
    for index in model.GetJointIndices():         # the model's joints (locked ones removed)
        joint = model.get_joint(index)
        for k in range(joint.num_positions()):
            p = joint.position_start() + k
            if not lo[p] - 1e-9 <= q0[p] <= hi[p] + 1e-9:
                bad("robot.initial_positions", f"joint {joint.name()!r} at {q0[p]:.6g} is "
                    f"outside its position limits [{lo[p]:.6g}, {hi[p]:.6g}] (the URDF's "
                    f"<limit>, or robot.joint_limits)")


def _check_robot_at_q0(s: Scenario, info, bad) -> None:
    """The controller's model at q0 (check_model_at_q0), its keys as the scenario's."""
    from drake_imp.control.controller import check_model_at_q0
    from drake_imp.control.model_errors import apply_model_errors
    from drake_imp.sim.robot import shared_model_plant
    c = s.controller
    model = shared_model_plant(robot_description(s.robot))
    ctx = model.CreateDefaultContext()
    apply_model_errors(model, ctx, c.model.mass_scale, c.model.payload_mass,
                       s.robot.end_effector_frame, c.model.com_offset)
    q0 = np.asarray(s.robot.initial_positions, dtype=float)
    _check_q0_in_limits(model, q0, bad)
    model.SetPositions(ctx, q0)
    robot_keys = {"end_effector_frame": "robot.end_effector_frame",
                  "model_plant": "robot.urdf", "initial_positions": "robot.initial_positions"}
    check_model_at_q0(model, ctx, c, s.robot.end_effector_frame,
                      lambda k, m: bad(robot_keys.get(k, f"controller.{k}"), m))


