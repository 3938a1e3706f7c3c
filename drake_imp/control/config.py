"""Typed configuration of the controller, usable from Python without any YAML.

    from drake_imp import ControllerConfig, DobConfig, IsmcConfig
    config = ControllerConfig(task_axes=["x", "y"], dob=DobConfig(time_constant=0.005),
                              ismc=IsmcConfig(d_max=92.0, boundary_layer=0.1))

Every vector option takes one value (used for every axis or joint) or one per axis or joint;
a plain float is accepted too. Units are SI: task accelerations (u, d_hat, d_max) in m/s^2,
gains per unit task error, torques in N m. ``check_controller_config`` reports the first bad
option as ``(key path, message)``; the scenario loader and RobustImpedanceController both use it.
"""

import math
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional

import numpy as np

#: Task axes: the position of the end-effector frame along the world axes (m) and its
#: rotation about them (rx, ry, rz: SO(3) error, rad).
AXES = ("x", "y", "z", "rx", "ry", "rz")

#: A list of floats in the schema (YAML); Python callers may also pass a plain float.
Vector = List[float]


@dataclass
class ModelConfig:
    """The controller's model of the robot, as a perturbation of the model plant's default
    parameters (applied in the controller's own context; the plant itself is not changed).

    mass_scale: every body's mass and rotational inertia is multiplied by this (1 value, or one
        per body in body-index order, world excluded). Default 1.0 (exact model).
    payload_mass: a point mass [kg] the model believes sits at the end-effector frame.
        Default 0.
    com_offset: {link: [dx, dy, dz]} [m]: the model puts that link's centre of mass off by
        this (body frame), keeping its central inertia. Default none.
    (In YAML, ``mass_scale`` may also be ``{link: scale}``.)
    """
    mass_scale: Vector = field(default_factory=lambda: [1.0])
    payload_mass: float = 0.0
    com_offset: Dict[str, list[float]] = field(default_factory=dict)


@dataclass
class ImpedanceConfig:
    """Desired error dynamics e'' + B e' + K e = 0 per task axis (paper Eq. 5).

    stiffness: K [1/s^2], default 400 (omega_n = 20 rad/s). damping: B [1/s], default 40
    (critically damped with K = 400). inertia: target inertia M_d [kg or kg m^2] per task
    axis; None (default) keeps the natural Lambda(q) (the paper). With it, u gains
    (M_d^-1 - Lambda^-1) F_ext (the measured external wrench), so that
    M_d e'' + M_d B e' + M_d K e = F_ext."""
    stiffness: Vector = field(default_factory=lambda: [400.0])
    damping: Vector = field(default_factory=lambda: [40.0])
    inertia: Optional[list[float]] = None


@dataclass
class NullspaceConfig:
    """Posture PD projected by N^T: tau0 = -Kp sat(q - q_post) - Kd q' [N m] (docs/paper.md).

    stiffness: Kp [N m/rad], one value or one per joint, default 100.
    damping: Kd [N m s/rad], one value or one per joint, default 20.
    natural_frequency: w [rad/s]; when set, Kp_i = w^2 A_ii(q0) and Kd_i = 2 zeta w A_ii(q0)
        from the controller's model at the initial posture (stiffness/damping are ignored).
    damping_ratio: zeta, default 1 (used with natural_frequency).
        Discrete-time stability needs max eig(A(q0)^-1 Kd) T < 2 (checked when a scenario is
        loaded; real arms have light wrists, so prefer natural_frequency there).
    posture: q_post [rad], default None = the controller's initial positions.
    dob_time_constant: tau [s] of a joint-space DOB acting only through the null space;
        None (default) = off.
    """
    stiffness: Vector = field(default_factory=lambda: [100.0])
    damping: Vector = field(default_factory=lambda: [20.0])
    natural_frequency: Optional[float] = None
    damping_ratio: float = 1.0
    posture: Optional[list[float]] = None
    dob_time_constant: Optional[float] = None


def nullspace_gains(ns: NullspaceConfig, A: np.ndarray):
    """(Kp, Kd) per joint [N m/rad, N m s/rad] for the joint inertia ``A`` = A(q0)."""
    n = A.shape[0]
    if ns.natural_frequency is not None:
        a = np.diag(A)
        w = float(ns.natural_frequency)
        return w * w * a, 2.0 * float(ns.damping_ratio) * w * a
    return per_item(ns.stiffness, n), per_item(ns.damping, n)


@dataclass
class DobConfig:
    """Task-space disturbance observer d_hat = Q(s) (x'' - u), Q(s) = 1/(tau s + 1)^order.

    time_constant: tau [s], default 0.005. order: relative degree r >= 2, default 2."""
    time_constant: float = 0.005
    order: int = 2


@dataclass
class IsmcConfig:
    """Integral sliding mode u_ismc = -d_max s2 / max(|s2|, phi) (paper Eq. 21).

    d_max: gain [m/s^2], default 92. boundary_layer: phi [m/s], default 0 = the paper's pure
    unit-vector control; keep phi >= ~3 d_max T under model error."""
    d_max: float = 92.0
    boundary_layer: float = 0.0


@dataclass
class AntiWindupConfig:
    """What the robust parts do when the torque is clipped (only with torque_limits).

    dob: feed the DOBs the acceleration the *clipped* torque produces,
        J A^-1 (tau - C q' - g) + J' q', instead of the command u (default True).
    ismc: "reset" (default) re-seats the sliding surface (s = 0) on every clipped sample;
        "freeze" holds the integral; "none" lets it wind up."""
    dob: bool = True
    ismc: str = "reset"


@dataclass
class ExternalForceConfig:
    """Force-aware robust control with a measured external wrench (input external_wrench).

    dob: the task DOB subtracts Lambda^-1 F_ext from its residual, so it does not cancel the
        measured force (default False = the paper: it does).
    ismc: the sliding surface is that of e'' + B e' + K e = Lambda^-1 F_ext (or M_d^-1 F_ext
        with a target inertia), so the ISMC does not fight it either (default False)."""
    dob: bool = False
    ismc: bool = False


@dataclass
class ControllerConfig:
    """The robust impedance controller (RobustImpedanceController).

    period: sample period T [s] of the digital controller, default 0.001 (1 kHz).
    task_axes: which end-effector axes are controlled, a subset of x, y, z (position, m) and
        rx, ry, rz (rotation about the world axes, rad; the error is log(R R_d^T)) in any
        order; default [x, y].
    torque_limits: per-joint |tau| limits [N m] (one value or one per joint); the controller
        clips its command to them. None (default) = ideal actuators. YAML: ``urdf`` = the
        URDF's <limit effort>.
    anti_windup: AntiWindupConfig (used only with torque_limits).
    external_force: ExternalForceConfig (force awareness of the DOB and the ISMC).
    joint_damping_compensation: compensate the model's URDF joint damping D q' where that is
        discretely stable (D_i T / A_ii(q0) < 0.5); the other joints are left to the DOB and
        listed in ``RobustImpedanceController.uncompensated_damping``. Default True.
    robot_compensates_gravity: the robot adds its own gravity compensation to the command
        (libfranka, the KUKA FRI in torque mode), so the controller sends tau - g(q) with
        g(q) from its model (default False: the command is the whole torque).
    model, impedance, nullspace: see their classes; nullspace None = no posture control.
    dob: None (default) = no task-space DOB. ismc: None (default) = no sliding mode.
    """
    period: float = 0.001
    task_axes: List[str] = field(default_factory=lambda: ["x", "y"])
    model: ModelConfig = field(default_factory=ModelConfig)
    impedance: ImpedanceConfig = field(default_factory=ImpedanceConfig)
    nullspace: Optional[NullspaceConfig] = field(default_factory=NullspaceConfig)
    dob: Optional[DobConfig] = None
    ismc: Optional[IsmcConfig] = None
    joint_damping_compensation: bool = True
    torque_limits: Optional[list[float]] = None
    anti_windup: AntiWindupConfig = field(default_factory=AntiWindupConfig)
    external_force: ExternalForceConfig = field(default_factory=ExternalForceConfig)
    robot_compensates_gravity: bool = False


def per_item(values: Vector, size: int) -> np.ndarray:
    """A scalar or a 1-or-``size`` list as ``size`` floats (raises ValueError otherwise)."""
    arr = np.atleast_1d(np.asarray(values, dtype=float))
    if arr.ndim != 1 or len(arr) not in (1, size):
        raise ValueError(f"needs 1 or {size} values, got {len(arr)}")
    return np.broadcast_to(arr, (size,)).copy()


def _finite(x) -> bool:
    return all(math.isfinite(v) for v in np.atleast_1d(np.asarray(x, dtype=float)))


def check_controller_config(c: ControllerConfig, n: int,
                            bad: Callable[[str, str], None]) -> None:
    """Semantic checks of ``c`` for a robot with ``n`` joints; ``bad(key, msg)`` is called
    (and must raise) for the first problem, with the key path relative to the controller
    (``controller.`` is prefixed by the caller's ``bad`` if it wants)."""
    if not (_finite(c.period) and c.period > 0):
        bad("period", f"must be positive, got {c.period}")
    axes = list(c.task_axes)
    if not axes or len(set(axes)) != len(axes) or any(a not in AXES for a in axes):
        bad("task_axes", f"must be distinct axes out of {', '.join(AXES)}, got {axes}")
    m = len(axes)

    def vector(key: str, values, size: int, what: str, positive=False):
        try:
            arr = per_item(values, size)
        except (TypeError, ValueError):
            bad(key, f"needs 1 or {size} values (one per {what}), got "
                f"{len(np.atleast_1d(values))}")
        if not _finite(arr):
            bad(key, f"must be finite, got {list(arr)}")
        if positive and arr.min() <= 0:
            bad(key, f"must be positive, got {list(arr)}")
        if arr.min() < 0:
            bad(key, f"must not be negative, got {list(arr)}")

    vector("impedance.stiffness", c.impedance.stiffness, m, "task axis")
    if c.impedance.inertia is not None:
        vector("impedance.inertia", c.impedance.inertia, m, "task axis", positive=True)
    vector("impedance.damping", c.impedance.damping, m, "task axis")
    ns = c.nullspace
    if ns is not None:
        for k in ("stiffness", "damping"):
            v = np.atleast_1d(np.asarray(getattr(ns, k), dtype=float))
            if len(v) not in (1, n) and n:
                bad(f"nullspace.{k}", f"needs 1 or {n} values (one per joint), got {len(v)}")
            if not (_finite(v) and v.min() >= 0):
                bad(f"nullspace.{k}", f"must be finite and not negative, got {list(v)}")
        for k in ("natural_frequency", "damping_ratio"):
            v = getattr(ns, k)
            if v is not None and not (_finite(v) and v >= 0):
                bad(f"nullspace.{k}", f"must be finite and not negative, got {v}")
        tc = ns.dob_time_constant
        if tc is not None and not (_finite(tc) and tc > 0):
            bad("nullspace.dob_time_constant", f"must be positive, got {tc}")
        if ns.posture is not None and (len(ns.posture) != n or not _finite(ns.posture)):
            bad("nullspace.posture", f"needs {n} finite values (one per joint), got "
                f"{len(ns.posture)}")
    if c.dob is not None:
        if not (_finite(c.dob.time_constant) and c.dob.time_constant > 0):
            bad("dob.time_constant", f"must be positive, got {c.dob.time_constant}")
        if c.dob.order < 2:
            bad("dob.order", f"must be >= 2 so that s^2 Q(s) is proper, got {c.dob.order}")
    if c.ismc is not None:
        for k in ("d_max", "boundary_layer"):
            v = getattr(c.ismc, k)
            if not (_finite(v) and v >= 0):
                bad(f"ismc.{k}", f"must be finite and not negative, got {v}")
    if c.torque_limits is not None and n:
        lim = np.atleast_1d(np.asarray(c.torque_limits, dtype=float))
        if len(lim) not in (1, n) or not _finite(lim) or lim.min() <= 0:
            bad("torque_limits", f"needs 1 or {n} positive values [N m] (one per joint), got "
                f"{len(lim)}")
    if c.anti_windup.ismc not in ("none", "freeze", "reset"):
        bad("anti_windup.ismc", f"must be none, freeze or reset, got {c.anti_windup.ismc!r}")
    if not (_finite(c.model.payload_mass) and c.model.payload_mass >= 0):
        bad("model.payload_mass", f"must not be negative, got {c.model.payload_mass}")
