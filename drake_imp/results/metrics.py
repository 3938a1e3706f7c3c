"""Metrics of a run, computed from Results only."""
from __future__ import annotations

from typing import Dict, Optional

import numpy as np

from drake_imp.results.result import Result


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x ** 2))) if len(x) else 0.0


def recovery_time(r: Result, baseline: Result, clipped: np.ndarray,
                  tolerance_m: float = 1e-3) -> float:
    """Time from the last clipped sample until the position deviation from the baseline
    stays below ``tolerance_m`` to the end of the run [s] (inf if it never does)."""
    k = min(len(r.t), len(baseline.t))
    axes = r.meta.get("task_axes") or ["x"] * r["x"].shape[1]
    lin = [i for i, a in enumerate(axes) if not a.startswith("r")]
    dev = np.linalg.norm(r["x"][:k, lin] - baseline["x"][:k, lin], axis=1)
    last = int(np.flatnonzero(clipped[:k])[-1])
    above = np.flatnonzero(dev[last:] >= tolerance_m)
    if len(above) == 0:
        return 0.0
    settle = last + int(above[-1]) + 1
    if settle >= k:
        return float("inf")
    return float(r.t[settle] - r.t[last])


def baseline_metrics(r: Result, baseline: Result) -> Dict[str, Optional[float]]:
    """What compares a case with the baseline case: rms/max_dev_m (linear axes), _rad
    (rotation axes), recovery_s (with torque limits) and max/rms_force_dev_N (with an F/T
    sensor). Needs only t, x (and saturated, ft_wrench) of both, so a study can compute it
    after the two runs, wherever they ran."""
    axes = r.meta.get("task_axes") or [f"a{i}" for i in range(r["x"].shape[1])]
    base_axes = baseline.meta.get("task_axes") or axes
    # The axes both control (a 6-D case against a 3-D baseline compares positions).
    shared = [a for a in axes if a in base_axes]
    lin = [a for a in shared if a not in ("rx", "ry", "rz")]
    ang = [a for a in shared if a in ("rx", "ry", "rz")]
    k = min(len(r.t), len(baseline.t))

    def columns(names):
        return (r["x"][:k, [axes.index(a) for a in names]]
                - baseline["x"][:k, [base_axes.index(a) for a in names]])
    out: Dict[str, Optional[float]] = {}
    dev = np.linalg.norm(columns(lin), axis=1)
    out["rms_dev_m"] = _rms(dev)
    out["max_dev_m"] = float(dev.max())
    if ang:
        dev_rad = np.linalg.norm(columns(ang), axis=1)
        out["rms_dev_rad"] = _rms(dev_rad)
        out["max_dev_rad"] = float(dev_rad.max())
    if "saturated" in r and r.meta.get("torque_limits") is not None:
        clipped = np.any(r["saturated"] > 0.5, axis=1)
        if clipped.any():
            rec = recovery_time(r, baseline, clipped)
            out["recovery_s"] = rec if np.isfinite(rec) else None     # null: never recovered
    if "ft_wrench" in r and "ft_wrench" in baseline:
        fdev = np.linalg.norm(r["ft_wrench"][:k, 3:] - baseline["ft_wrench"][:k, 3:], axis=1)
        out["max_force_dev_N"] = float(fdev.max())
        out["rms_force_dev_N"] = _rms(fdev)
    return out


def force_metrics(r: Result, impact_window_s: float = 0.1) -> Dict[str, float]:
    """Contact metrics from the F/T sensor's raw wrench (force rows, world axes):
    force_mean_N / force_max_N of |F| over the samples in contact (penetration > 0, or a
    hydroelastic contact area > 0), impact_peak_N (max |F| in the first ``impact_window_s``
    of contact), max_penetration_m (point pairs); with hydroelastic contact also
    max_contact_area_m2 and max_pressure_Pa."""
    F = r["ft_wrench"][:, 3:]
    mag = np.linalg.norm(F, axis=1)
    depth = r["penetration"][:, 0] if "penetration" in r else np.zeros(len(mag))
    touching = depth > 0
    out: Dict[str, float] = {"max_penetration_m": float(depth.max())}
    if "contact_area" in r:
        area = r["contact_area"][:, 0]
        touching = touching | (area > 0)
        out["max_contact_area_m2"] = float(area.max())
        out["max_pressure_Pa"] = float(r["peak_pressure"][:, 0].max())
    if touching.any():
        first = r.t[np.flatnonzero(touching)[0]]
        out["force_mean_N"] = float(mag[touching].mean())
        out["force_max_N"] = float(mag[touching].max())
        out["impact_peak_N"] = float(mag[(r.t >= first) & (r.t < first + impact_window_s)].max())
    return out


def case_metrics(r: Result, baseline: Optional[Result] = None) -> Dict[str, Optional[float]]:
    """Tracking, deviation-from-baseline, torque and DOB metrics of one case.

    - max_force_<object>_N, mean_force_<object>_N: max and mean (over the samples in
      contact) |F| the robot applies to each environment object (from Drake's contact
      results; the links' contact included)

    - rms_error_m / max_error_m: |x - x_d| (Euclidean, over the task axes) [m]
    - rms_dev_m / max_dev_m: |x - x_baseline| over the common samples [m]
    - peak_torque_Nm: max |tau| over joints and time
    - chatter_Nm_per_step: mean |tau[k+1] - tau[k]| over steps and joints
    - torque_tv_Nm_per_s: total variation sum |delta tau| over steps and joints, per second
    - net_chatter_Nm_per_step: mean |delta (tau + tau_dist)|: the torque variation beyond
      cancelling the disturbance (a controller that rejects 500 sin t must vary its torque by
      500 T 2/pi = 0.32 N m per step on average just to cancel it)
    - dob_rms_error_mps2 / dob_max_error_mps2: |d_hat - J A^-1 tau_dist| (true plant) [m/s^2]
    - with torque limits: clipped_fraction (samples with any joint clipped),
      peak_demand_ratio (max |tau_raw| / limit), recovery_s (recovery_time);
      max_joint_rate_ratio (max |q'| / URDF velocity limit, when the URDF has them)
    - max_torque_rate / p99_torque_rate: per joint, max and 99th percentile of
      |tau[k+1] - tau[k]| / T, the command's rate [N m/s] (the driver's rate limit is on
      it); peak_torque_rate_Nm_per_s: the max over joints; max_abs_torque: per joint, max
      |tau| [N m]
    - with a driver (robot.driver): rate_limited_ticks (per joint, ticks at which the rate
      limit changed the command), rate_limited_fraction (ticks with any joint limited),
      applied_torque_rate_Nm_per_s (max rate of the torque that acted)
    - with rotation task axes: the ``_m`` metrics are over the linear axes only, and
      rms_error_rad / max_error_rad / rms_dev_rad / max_dev_rad over the rotation axes
      (x - x_d there is the SO(3) error log(R R_d^T); deviations compare those errors)
    - with a variable impedance: impedance_energy_metrics
    """
    axes = r.meta.get("task_axes") or ["x"] * r["x"].shape[1]
    lin = [i for i, a in enumerate(axes) if not a.startswith("r")]
    ang = [i for i, a in enumerate(axes) if a.startswith("r")]
    if not ang:
        lin = slice(None)
    err = np.linalg.norm(r["x"][:, lin] - r["xd"][:, lin], axis=1)
    tau = r["tau"]
    dtau = np.abs(np.diff(tau, axis=0))
    duration = float(r.t[-1] - r.t[0]) if len(r.t) > 1 else 0.0
    dnet = np.abs(np.diff(tau + r["tau_dist"], axis=0))
    out: Dict[str, float] = {
        "rms_error_m": _rms(err),
        "max_error_m": float(err.max()),
        "peak_torque_Nm": float(np.abs(tau).max()),
        "chatter_Nm_per_step": float(dtau.mean()) if dtau.size else 0.0,
        "torque_tv_Nm_per_s": float(dtau.sum() / duration) if duration > 0 else 0.0,
        "net_chatter_Nm_per_step": float(dnet.mean()) if dnet.size else 0.0,
        "wall_s": float(r.wall_s),
        "realtime_factor": float(duration / r.wall_s) if r.wall_s > 0 else 0.0,
    }
    if ang:
        err_rad = np.linalg.norm(r["x"][:, ang] - r["xd"][:, ang], axis=1)
        out["rms_error_rad"] = _rms(err_rad)
        out["max_error_rad"] = float(err_rad.max())
    if "d_hat" in r:
        derr = np.linalg.norm(r["d_hat"] - r["d_true"], axis=1)
        out["dob_rms_error_mps2"] = _rms(derr)
        out["dob_max_error_mps2"] = float(derr.max())
        out["true_disturbance_rms_mps2"] = _rms(np.linalg.norm(r["d_true"], axis=1))
    if "u_ismc" in r:
        out["peak_u_ismc_mps2"] = float(np.linalg.norm(r["u_ismc"], axis=1).max())
    if "d_hat" in r:
        out["peak_d_hat_mps2"] = float(np.linalg.norm(r["d_hat"], axis=1).max())
    if "s" in r:
        out["peak_s_mps"] = float(np.linalg.norm(r["s"], axis=1).max())
    out.update(torque_rate_metrics(r))
    out["max_joint_rate_radps"] = float(np.abs(r["v"]).max())
    vel = r.meta.get("velocity_limits")
    if vel is not None and np.all(np.isfinite(vel)):
        out["max_joint_rate_ratio"] = float((np.abs(r["v"]) / np.asarray(vel)).max())
    out.update(limit_margins(r))
    if "reflex" in r:                   # robot.driver.reflexes: which stopped the motion
        from drake_imp.results.reflexes import reflex_report
        out["reflex"] = reflex_report(r["reflex"], r.meta.get("joint_names") or [],
                                      float(r.meta.get("period") or 0.001))
    if "held" in r:                     # controller.limits.hold
        out["limit_hold"] = limit_hold_report(r)
    limits = r.meta.get("torque_limits")
    if "tau_raw" in r and limits is not None:
        limits = np.asarray(limits, dtype=float)
        clipped = np.any(r["saturated"] > 0.5, axis=1)
        out["clipped_fraction"] = float(clipped.mean())
        out["peak_demand_ratio"] = float((np.abs(r["tau_raw"]) / limits).max())
    if "ft_wrench" in r:
        out.update(force_metrics(r))
    if "f_objects" in r:
        names = r.meta.get("objects") or [str(i) for i in range(r["f_objects"].shape[1] // 3)]
        for i, name in enumerate(names):
            mag = np.linalg.norm(r["f_objects"][:, 3 * i:3 * i + 3], axis=1)
            out[f"max_force_{name}_N"] = float(mag.max())
            if np.any(mag > 0):
                out[f"mean_force_{name}_N"] = float(mag[mag > 0].mean())
    out.update(collision_metrics(r))
    out.update(impedance_energy_metrics(r))
    if baseline is not None:
        out.update(baseline_metrics(r, baseline))
    for key, value in out.items():
        if key in ("collision_joints", "position_margin_joint", "limit_hold"):  # names
            continue
        if key == "reflex":             # name, joint: the numbers are the logged state's
            value = None if value is None else [value["t"], value["value"], value["limit"]]
        if value is not None and not np.all(np.isfinite(value)):
            raise ValueError(f"metric {key} of case {r.case!r} is not finite")
    return out


def limit_margins(r: Result) -> Dict[str, object]:
    """How close the run came to the robot's envelope: min_position_margin_rad (the closest
    approach of any joint to its position limit, negative beyond it) and that joint's name
    (position_margin_joint), where the URDF gives finite limits; peak_torque_rate_ratio
    (the command's peak rate over the driver's rate limit) with a driver rate limit."""
    out: Dict[str, object] = {}
    lim = r.meta.get("position_limits")
    if lim is not None and "q" in r:
        lo, hi = (np.asarray(v, dtype=float) for v in lim)
        finite = np.isfinite(lo) & np.isfinite(hi)
        if finite.any() and r["q"].shape[1] == len(lo):
            q = r["q"][:, finite]
            margin = np.minimum(q - lo[finite], hi[finite] - q).min(axis=0)
            j = int(np.argmin(margin))
            out["min_position_margin_rad"] = float(margin[j])
            index = int(np.flatnonzero(finite)[j])
            names = r.meta.get("joint_names")
            out["position_margin_joint"] = names[index] if names else index
    rate = r.meta.get("driver_rate_limit")
    if rate and len(r.t) > 1:
        period = float(r.meta.get("period") or (r.t[1] - r.t[0]))
        peak = np.abs(np.diff(r["tau"], axis=0)).max(axis=0) / period
        out["peak_torque_rate_ratio"] = float((peak / np.asarray(rate, dtype=float)).max())
    return out


def storage_function(r: Result) -> np.ndarray:
    """V = 1/2 e'^T e' + 1/2 e^T K e at every sample [J/kg] (the decoupled law's unit mass)
    with the gains the law used (``K``, per axis of the impedance's frame V when the run has
    one: e^T V diag(K) V^T e); e = x - x_d, e' = x' - x_d'."""
    e = r["x"] - r["xd"]
    edot = r["xdot"] - r["xd_dot"]
    frame = r.meta.get("impedance_frame")
    if frame is not None:
        e = e @ np.asarray(frame, dtype=float)        # rows: V^T e
    return 0.5 * np.einsum("ij,ij->i", edot, edot) + 0.5 * np.einsum("ij,ij,ij->i", e, r["K"], e)


def impedance_energy_metrics(r: Result) -> Dict[str, object]:
    """With a variable impedance (``K`` logged): storage_initial_J, storage_max_J (V above);
    with an energy tank: energy_injected_J (the sum of what the changes of K added, where
    positive), tank_min_J, and passive: V never above V(0) + the tank's initial energy
    (1e-9 relative)."""
    if "K" not in r or "xdot" not in r or "xd_dot" not in r:
        return {}
    V = storage_function(r)
    out: Dict[str, object] = {"storage_initial_J": float(V[0]), "storage_max_J": float(V.max())}
    if "tank_level" in r:
        added = r["tank_added"][:, 0]
        budget = float(V[0] + r["tank_level"][0, 0])
        out["energy_injected_J"] = float(added[added > 0].sum())
        out["tank_min_J"] = float(r["tank_level"].min())
        out["passive"] = bool(V.max() <= budget * (1 + 1e-9))
    return out


def isolate(e: np.ndarray, thresholds: np.ndarray, share: float = 0.5) -> list:
    """Joint indices whose |e_i| / threshold_i is at least ``share`` of the largest, largest
    first (where the contact is: the residual is largest on the joints that carry it)."""
    ratio = np.abs(np.asarray(e, dtype=float)) / thresholds
    top = float(ratio.max())
    if top <= 0:
        return []
    return [int(i) for i in np.argsort(-ratio) if ratio[i] >= share * top]


def first_contact_time(r: Result) -> Optional[float]:
    """The first sample at which any environment object feels a force [s] (None if never)."""
    if "f_objects" not in r:
        return None
    k = r["f_objects"].shape[1] // 3
    touching = np.any(np.linalg.norm(r["f_objects"].reshape(len(r.t), k, 3), axis=2) > 0,
                      axis=1)
    return float(r.t[int(np.argmax(touching))]) if touching.any() else None


def collision_metrics(r: Result) -> Dict[str, object]:
    """What the collision monitor saw (empty without one; first_contact_s with objects):

    - first_contact_s: first contact on an environment object (the plant's contact results)
    - collision_time_s: the first detection; detection_delay_s = collision_time_s -
      first_contact_s (null when either is); detections: how many (rising edges)
    - collision_joints: joints (names) whose |e_i| / threshold_i was at least half the
      largest at the first detection (isolation: where the contact torque is)
    - max/mean_force_after_detection_<object>_N: from the first detection on (mean over the
      samples in contact)
    """
    out: Dict[str, object] = {}
    first = first_contact_time(r)
    if "f_objects" in r:
        out["first_contact_s"] = first
    if "collision" not in r:
        return out
    flag = r["collision"][:, 0] > 0.5
    k = int(np.argmax(flag)) if flag.any() else None
    out["collision_time_s"] = None if k is None else float(r.t[k])
    out["detection_delay_s"] = None if k is None or first is None else float(r.t[k] - first)
    out["detections"] = int(np.count_nonzero(np.diff(flag.astype(int), prepend=0) > 0))
    out["collision_joints"] = []
    if k is not None:
        names = r.meta.get("joint_names") or [str(i) for i in range(r.meta["n"])]
        th = np.asarray(r.meta["collision_thresholds"], dtype=float)
        out["collision_joints"] = [names[i] for i in isolate(r["collision_residual"][k], th)]
    if "f_objects" in r:
        names = r.meta.get("objects") or [str(i) for i in range(r["f_objects"].shape[1] // 3)]
        for i, name in enumerate(names):
            mag = np.linalg.norm(r["f_objects"][:, 3 * i:3 * i + 3], axis=1)
            after = mag[k:] if k is not None else np.zeros(0)
            out[f"max_force_after_detection_{name}_N"] = float(after.max()) if after.size \
                else None
            out[f"mean_force_after_detection_{name}_N"] = float(after[after > 0].mean()) \
                if np.any(after > 0) else None
    return out


def collision_note(r: Result) -> Optional[str]:
    """One line per case whose monitor detected a collision (None otherwise)."""
    c = collision_metrics(r)
    if not c.get("detections"):
        return None
    delay = c["detection_delay_s"]
    after = "" if delay is None else f" ({1e3 * delay:.0f} ms after the first contact)"
    reaction = r.meta.get("collision_reaction")
    what = {"stop": "the arm stopped: gravity compensation and damping only, to the end",
            "none": "no reaction (reaction: none)",
            "compliant": "reaction compliant: observers and ISMC faded out, softer impedance",
            "yield_nullspace": "reaction yield_nullspace: the joint DOB faded out, the "
                               "posture compliant"}.get(reaction, f"reaction {reaction}")
    return (f"case {r.case!r}: collision detected at t = {c['collision_time_s']:.3f} s"
            f"{after}, joints {', '.join(c['collision_joints'])}; {what}"
            + (f" ({c['detections']} detections)" if c["detections"] > 1 else ""))


def torque_rate_metrics(r: Result) -> Dict[str, object]:
    """The command's rate per joint [N m/s] (see case_metrics), and what the driver did."""
    period = float(r.meta.get("period") or (r.t[1] - r.t[0] if len(r.t) > 1 else 1.0))
    out: Dict[str, object] = {}
    if len(r.t) < 2:
        return out
    rate = np.abs(np.diff(r["tau"], axis=0)) / period
    out["max_torque_rate"] = [float(v) for v in rate.max(axis=0)]
    out["p99_torque_rate"] = [float(v) for v in np.percentile(rate, 99, axis=0)]
    out["peak_torque_rate_Nm_per_s"] = float(rate.max())
    out["max_abs_torque"] = [float(v) for v in np.abs(r["tau"]).max(axis=0)]
    if "rate_limited" in r:
        limited = r["rate_limited"] > 0.5
        out["rate_limited_ticks"] = [int(v) for v in limited.sum(axis=0)]
        out["rate_limited_fraction"] = float(np.any(limited, axis=1).mean())
    if "tau_applied" in r:
        out["applied_torque_rate_Nm_per_s"] = float(
            (np.abs(np.diff(r["tau_applied"], axis=0)) / period).max())
    return out


def limit_hold_report(r: Result) -> Optional[Dict[str, object]]:
    """What the joint-limit guard's hold did (None: it never held): when it first held
    (``t``), which joints (``joints``, by name), on how many ticks, the task axes it made
    yield (``yielded``: those carrying a quarter or more of the largest yield; empty where
    the other joints kept the task) and the largest yield (``max_yield_mps2``, |J (q''_held -
    q''_cmd)| on one axis [m/s^2])."""
    held = r["held"] > 0.0             # the hold's weight
    ticks = np.any(held, axis=1)
    if not ticks.any():
        return None
    names = r.meta.get("joint_names") or [str(i) for i in range(held.shape[1])]
    axes = r.meta.get("task_axes") or [str(j) for j in range(r["yielded"].shape[1])]
    peak = np.abs(r["yielded"]).max(axis=0)
    big = float(peak.max())
    return {"t": float(r.t[int(np.argmax(ticks))]),
            "joints": [names[i] for i in np.flatnonzero(held.any(axis=0))],
            "ticks": int(ticks.sum()),
            "yielded": [] if big < 1e-9 else [axes[j] for j in np.flatnonzero(
                peak >= 0.25 * big)],
            "max_yield_mps2": big}


def limit_hold_note(r: Result) -> Optional[str]:
    """One line when the joint-limit guard held a joint (controller.limits.hold)."""
    rep = limit_hold_report(r) if "held" in r else None
    if rep is None:
        return None
    what = (f"the task yielded on {', '.join(rep['yielded'])} (the other joints cannot "
            f"move the hand as the held one does; at most {rep['max_yield_mps2']:.3g} m/s^2)"
            if rep["yielded"] else "the other joints kept the task")
    return (f"case {r.case!r}: the joint-limit guard held {', '.join(rep['joints'])} "
            f"inside its margin from t = {rep['t']:.3f} s, on {rep['ticks']} tick(s); {what}")


def reflex_note(r: Result) -> Optional[str]:
    """One line when a reflex of the robot (robot.driver.reflexes) stopped the motion."""
    if "reflex" not in r:
        return None
    from drake_imp.results.reflexes import reflex_line, reflex_report
    rep = reflex_report(r["reflex"], r.meta.get("joint_names") or [], float(r.meta["period"]))
    return None if rep is None else f"case {r.case!r}: {reflex_line(rep)}"


def rate_limit_excess(r: Result) -> Optional[str]:
    """One line when the command's rate exceeds the driver's rate limit (None otherwise)."""
    limit = r.meta.get("driver_rate_limit")
    if limit is None or len(r.t) < 2:
        return None
    period = float(r.meta["period"])
    rate = np.abs(np.diff(r["tau"], axis=0)) / period
    over = rate / np.asarray(limit, dtype=float)
    if over.max() <= 1.0:
        return None
    k, j = np.unravel_index(int(np.argmax(over)), over.shape)
    ticks = int(np.any(over > 1.0, axis=1).sum())
    return (f"case {r.case!r}: the command's rate exceeds the driver's rate limit on {ticks} "
            f"tick(s), most at t = {r.t[k + 1]:.3f} s on joint {j + 1}: "
            f"{rate[k, j]:.4g} N m/s against {np.asarray(limit, dtype=float)[j]:.4g} "
            f"(the driver clips it; a real robot may stop on a torque-discontinuity reflex)")
