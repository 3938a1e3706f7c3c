"""Figures in the style of the paper (matplotlib, Agg backend), from Results only."""
from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Optional, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drake_imp.results.files import save_figure  # noqa: E402
from drake_imp.results.result import Result  # noqa: E402

#: Paper colours: nominal green, PD impedance red, proposed blue.
CASE_STYLE = {
    "nominal": dict(color="tab:green", lw=2.2),
    "impedance": dict(color="tab:red", lw=1.4),
    "ismc": dict(color="tab:orange", lw=1.2, ls="--"),
    "dob": dict(color="tab:purple", lw=1.2, ls="-."),
    "proposed": dict(color="tab:blue", lw=1.2),
    "proposed_bl": dict(color="tab:cyan", lw=1.0, ls="--"),
    "proposed_no_aw": dict(color="tab:red", lw=1.0, ls="--"),
    "dob_no_aw": dict(color="tab:pink", lw=1.0, ls="--"),
    "proposed_freeze": dict(color="tab:olive", lw=1.0, ls="-."),
    "impedance_dist": dict(color="tab:orange", lw=1.0, ls="--"),
    "dob_naive": dict(color="tab:pink", lw=1.0, ls="-."),
    "dob_aware_dist": dict(color="tab:purple", lw=1.2),
    "proposed_naive_dist": dict(color="tab:brown", lw=1.0, ls="--"),
    "proposed_aware_dist": dict(color="tab:blue", lw=1.2),
}

#: The cases the paper's Figs. 2-3 overlay (when present).
PAPER_CASES = ("nominal", "impedance", "proposed")


def _is_rotation(axis: str) -> bool:
    return axis.startswith("r")


def _unit(axis: str) -> str:
    return "rad" if _is_rotation(axis) else "m"


def _split(r: Result):
    """Column indices of the linear and the rotation task axes of a result."""
    axes = r.meta.get("task_axes") or [f"a{j}" for j in range(r["x"].shape[1])]
    lin = [j for j, a in enumerate(axes) if not _is_rotation(a)]
    ang = [j for j, a in enumerate(axes) if _is_rotation(a)]
    return axes, lin, ang


def case_style(case: str, i: int) -> dict:
    for suffix in ("_heavy", "_bl"):      # variants: the base case's colour, dashed
        base = case[:-len(suffix)]
        if case.endswith(suffix) and base in CASE_STYLE and case not in CASE_STYLE:
            return dict(CASE_STYLE[base], ls="--", lw=1.0)
    return CASE_STYLE.get(case, dict(color=f"C{(i + 4) % 10}", lw=1.2))


def _save(fig, path: Path) -> Path:
    return save_figure(fig, path)


def plot_axes(results: Dict[str, Result], axes_names: Sequence[str], out_dir: Path,
              prefix: str = "") -> List[Path]:
    """One figure per task axis: reference and every case against time (paper Figs. 2-3)."""
    paths = []
    first = next(iter(results.values()))
    for j, axis in enumerate(axes_names):
        fig, ax = plt.subplots(figsize=(9, 4.2))
        for i, (case, r) in enumerate(results.items()):
            ax.plot(r.t, r["x"][:, j], label=case, **case_style(case, i))
        ax.plot(first.t, first["xd"][:, j], color="k", lw=1.0, ls=":", label="reference",
                zorder=5)
        ax.set_xlabel("time [s]")
        if _is_rotation(axis):
            ax.set_ylabel(f"{axis} [rad]  (r_d + SO(3) error)")
        else:
            ax.set_ylabel(f"{axis} [m]")
        ax.set_title(f"Time response of the {axis} axis")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        paths.append(_save(fig, out_dir / f"{prefix}axis_{axis}.png"))
    return paths


def plot_deviation(results: Dict[str, Result], baseline: str, out_dir: Path) -> Optional[Path]:
    """|x - x_baseline| against time on a log scale, one line per non-baseline case."""
    if baseline not in results or len(results) < 2:
        return None
    base = results[baseline]
    _, lin, ang = _split(base)
    groups = [(lin, "m", "position")] + ([(ang, "rad", "orientation")] if ang else [])
    fig, axs = plt.subplots(len(groups), 1, figsize=(9, 4.2 * len(groups)), sharex=True,
                            squeeze=False)
    for ax, (cols, unit, what) in zip(axs[:, 0], groups):
        for i, (case, r) in enumerate(results.items()):
            if case == baseline:
                continue
            k = min(len(r.t), len(base.t))
            dev = np.linalg.norm(r["x"][:k, cols] - base["x"][:k, cols], axis=1)
            ax.semilogy(r.t[:k], np.maximum(dev, 1e-9), label=case, **case_style(case, i))
        ax.set_ylabel(f"|x - x_{baseline}| [{unit}]")
        ax.set_title(f"End-effector {what} deviation from the {baseline} case")
        ax.grid(alpha=0.3, which="both")
        ax.legend(loc="best", fontsize=8)
    axs[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    return _save(fig, out_dir / "deviation.png")


def plot_torques(results: Dict[str, Result], cases: Sequence[str], out_dir: Path,
                 joints: Sequence[int] = (0, 3, 7)) -> Optional[Path]:
    """Joint torques of the given cases, one row per case (paper Fig. 5)."""
    cases = [c for c in cases if c in results]
    if not cases:
        return None
    fig, axs = plt.subplots(len(cases), 1, figsize=(9, 2.8 * len(cases)), sharex=True,
                            squeeze=False)
    for ax, case in zip(axs[:, 0], cases):
        r = results[case]
        for j in joints:
            if j < r["tau"].shape[1]:
                ax.plot(r.t, r["tau"][:, j], lw=0.8, label=f"joint {j + 1}")
        ax.set_ylabel("torque [N m]")
        ax.set_title(f"Control torques: {case}")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axs[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    return _save(fig, out_dir / "torques.png")


def plot_dob(results: Dict[str, Result], out_dir: Path,
             axes_names: Sequence[str] = ("x", "y", "z")) -> Optional[Path]:
    """DOB estimate d_hat against the true task-space disturbance J A^-1 tau_dist, and the
    residual |d_hat - d| that the ISMC has to cover."""
    cases = [c for c, r in results.items() if "d_hat" in r and np.any(r["d_true"])]
    if not cases:
        return None
    r = results["proposed"] if "proposed" in cases else results[cases[0]]
    m = r["d_hat"].shape[1]
    fig, axs = plt.subplots(m + 1, 1, figsize=(9, 2.6 * (m + 1)), sharex=True, squeeze=False)
    for j, ax in enumerate(axs[:m, 0]):
        ax.plot(r.t, r["d_true"][:, j], color="k", lw=1.6, label="true J A^-1 tau_dist")
        ax.plot(r.t, r["d_hat"][:, j], color="tab:blue", lw=0.9, ls="--", label="DOB d_hat")
        ax.set_ylabel(f"d_{axes_names[j]} [{_unit(axes_names[j])}/s^2]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    ax = axs[m, 0]
    ax.plot(r.t, np.linalg.norm(r["d_hat"] - r["d_true"], axis=1), color="tab:red", lw=0.8)
    ax.set_ylabel("|d_hat - d| [m/s^2]")
    ax.grid(alpha=0.3)
    axs[0, 0].set_title(f"Task-space disturbance and its DOB estimate ({r.case})")
    axs[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    return _save(fig, out_dir / "dob_estimate.png")


def _at_least_a_mm(ax, results: Dict[str, Result], a: int, b: int) -> bool:
    """Limits 1 mm wide at least around a path that does not move along an axis (a hand
    held still: a single point would make matplotlib's limits singular); whether it set
    any."""
    fixed = False
    for col, setter in ((a, ax.set_xlim), (b, ax.set_ylim)):
        values = np.concatenate([r[k][:, col] for r in results.values() for k in ("x", "xd")])
        values = values[np.isfinite(values)]
        if len(values) and values.max() - values.min() < 1e-3:
            mid = 0.5 * (values.max() + values.min())
            setter(mid - 5e-4, mid + 5e-4)
            fixed = True
    return fixed


def plot_path(results: Dict[str, Result], out_dir: Path) -> Optional[Path]:
    """End-effector path: the plane of the first two linear task axes (paper Fig. 4), or, with
    three, the x-y, y-z and x-z projections."""
    first = next(iter(results.values()))
    axes, lin, _ = _split(first)
    if len(lin) < 2:
        return None
    pairs = [(lin[0], lin[1])] if len(lin) == 2 else [(lin[0], lin[1]), (lin[1], lin[2]),
                                                       (lin[0], lin[2])]
    fig, axs = plt.subplots(1, len(pairs), figsize=(6 * len(pairs), 6), squeeze=False)
    for ax, (a, b) in zip(axs[0], pairs):
        ax.plot(first["xd"][:, a], first["xd"][:, b], color="k", ls=":", lw=1.0,
                label="reference")
        for i, (case, r) in enumerate(results.items()):
            ax.plot(r["x"][:, a], r["x"][:, b], label=case, **case_style(case, i))
        ax.set_xlabel(f"{axes[a]} [m]")
        ax.set_ylabel(f"{axes[b]} [m]")
        if not _at_least_a_mm(ax, results, a, b):       # a line: no aspect to keep
            ax.set_aspect("equal", adjustable="datalim")
        ax.set_title("End-effector path" + (f" ({axes[a]}-{axes[b]})" if len(pairs) > 1 else ""))
        ax.grid(alpha=0.3)
    axs[0, 0].legend(loc="best", fontsize=8)
    fig.tight_layout()
    return _save(fig, out_dir / "path.png")


def plot_orientation_error(results: Dict[str, Result], out_dir: Path) -> Optional[Path]:
    """|log(R R_d^T)| (the SO(3) tracking error) against time, per case, for tasks with
    rotation axes."""
    first = next(iter(results.values()))
    _, _, ang = _split(first)
    if not ang:
        return None
    fig, ax = plt.subplots(figsize=(9, 4.2))
    for i, (case, r) in enumerate(results.items()):
        err = np.linalg.norm(r["x"][:, ang] - r["xd"][:, ang], axis=1)
        ax.semilogy(r.t, np.maximum(err, 1e-9), label=case, **case_style(case, i))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("|log(R R_d^T)| [rad]")
    ax.set_title("Hand orientation error")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return _save(fig, out_dir / "orientation.png")


def plot_saturation(results: Dict[str, Result], out_dir: Path) -> Optional[Path]:
    """Commanded (tau_raw, dashed) vs applied (tau) torque of the clipped joints, with the
    limits drawn, for each case that had torque limits (one row per case)."""
    cases = [c for c, r in results.items() if "tau_raw" in r and r.meta.get("torque_limits")]
    if not cases:
        return None
    fig, axs = plt.subplots(len(cases), 1, figsize=(9, 2.6 * len(cases)), sharex=True,
                            squeeze=False)
    for ax, case in zip(axs[:, 0], cases):
        r = results[case]
        lim = np.asarray(r.meta["torque_limits"], dtype=float)
        hit = np.flatnonzero(np.any(r["saturated"] > 0.5, axis=0))
        joints = hit if len(hit) else np.argsort(-np.abs(r["tau_raw"]).max(axis=0))[:2]
        for i, j in enumerate(joints[:3]):
            color = f"C{i}"
            ax.plot(r.t, r["tau_raw"][:, j], color=color, lw=0.8, ls="--",
                    label=f"joint {j + 1} commanded")
            ax.plot(r.t, r["tau"][:, j], color=color, lw=1.2, label=f"joint {j + 1} applied")
            ax.axhline(lim[j], color=color, lw=0.6, ls=":")
            ax.axhline(-lim[j], color=color, lw=0.6, ls=":")
        peak = max(np.abs(r["tau"]).max(), 1.0)
        ax.set_ylim(-2.5 * peak, 2.5 * peak)      # a wound-up command runs off the axes
        ax.set_ylabel("torque [N m]")
        ax.set_title(f"{case}: commanded vs applied torque (limits dotted)")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=2)
    axs[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    return _save(fig, out_dir / "saturation.png")


def plot_windup(results: Dict[str, Result], out_dir: Path) -> Optional[Path]:
    """|d_hat| (linear axes, m/s^2) and |s| against time: what windup looks like."""
    with_dob = {c: r for c, r in results.items() if "d_hat" in r}
    with_s = {c: r for c, r in results.items() if "s" in r}
    if not with_dob or not any(r.meta.get("torque_limits") for r in results.values()):
        return None
    fig, axs = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for i, (case, r) in enumerate(with_dob.items()):
        _, lin, _ = _split(r)
        axs[0].semilogy(r.t, np.maximum(np.linalg.norm(r["d_hat"][:, lin], axis=1), 1e-6),
                        label=case, **case_style(case, i))
    for i, (case, r) in enumerate(with_s.items()):
        axs[1].semilogy(r.t, np.maximum(np.linalg.norm(r["s"], axis=1), 1e-9), label=case,
                        **case_style(case, i))
    return _two_panels(fig, axs, "DOB estimate and sliding variable under torque saturation",
                       ("|d_hat| linear axes [m/s^2]", "|s| [m/s, rad/s]"),
                       out_dir / "windup.png")


def _two_panels(fig, axs, title: str, ylabels, path: Path, **legend) -> Path:
    """Title, labels, grids and legends of a two-panel time figure; saved to ``path``."""
    axs[0].set_title(title)
    for ax, label in zip(axs, ylabels):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="both")
        ax.legend(loc="best", **(legend or {"fontsize": 8}))
    axs[1].set_xlabel("time [s]")
    fig.tight_layout()
    return _save(fig, path)


def plot_force(results: Dict[str, Result], out_dir: Path) -> Optional[Path]:
    """|F| of the F/T sensor (contact + measured pushes) and the penetration against time."""
    cases = {c: r for c, r in results.items() if "ft_wrench" in r}
    if not cases:
        return None
    fig, axs = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for i, (case, r) in enumerate(cases.items()):
        mag = np.linalg.norm(r["ft_wrench"][:, 3:], axis=1)
        axs[0].semilogy(r.t, np.maximum(mag, 1e-3), label=case, **case_style(case, i))
        if "penetration" in r:
            axs[1].plot(r.t, 1e3 * r["penetration"][:, 0], label=case, **case_style(case, i))
    axs[0].set_ylabel("|F_ext| [N]")
    axs[0].set_title("Force on the hand (F/T sensor)")
    axs[1].set_ylabel("penetration [mm]")
    axs[1].set_xlabel("time [s]")
    for ax in axs:
        ax.grid(alpha=0.3, which="both")
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return _save(fig, out_dir / "force.png")


def plot_energy(results: Dict[str, Result], out_dir: Path) -> Optional[Path]:
    """A variable impedance: the stiffness the law used (first task axis) and the storage
    V = 1/2 e'^T e' + 1/2 e^T K e (log scale), with each tank's level (dashed) and its
    bound V(0) + the tank's initial energy (dotted). Drawn when a case logs ``K``."""
    from drake_imp.results.metrics import storage_function
    cases = {c: r for c, r in results.items() if "K" in r and "xdot" in r and "xd_dot" in r}
    if not cases:
        return None
    fig, axs = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for i, (case, r) in enumerate(cases.items()):
        style = case_style(case, i)
        axs[0].plot(r.t, r["K"][:, 0], label=case, **style)
        V = storage_function(r)
        axs[1].semilogy(r.t, np.maximum(V, 1e-12), label=f"{case}: V", **style)
        if "tank_level" in r:
            color = axs[1].lines[-1].get_color()
            axs[1].semilogy(r.t, np.maximum(r["tank_level"][:, 0], 1e-12), ls="--",
                            color=color, lw=0.9, label=f"{case}: tank")
            axs[1].axhline(V[0] + r["tank_level"][0, 0], color=color, ls=":", lw=0.8,
                           label=f"{case}: V(0) + tank(0)")
    return _two_panels(fig, axs, "Variable impedance: stiffness and stored energy",
                       ["K (first task axis) [1/s^2]", "energy [J/kg]"], out_dir / "energy.png",
                       fontsize=7)


def plot_torque_rate(results: Dict[str, Result], out_dir: Path) -> Optional[Path]:
    """max over joints of |tau[k+1] - tau[k]| / T for each case, on a log scale, with the
    driver's rate limit (dotted): what a real driver's limiter sees. Drawn when a case has a
    driver in the loop."""
    if not any("tau_applied" in r or r.meta.get("driver_rate_limit") for r in results.values()):
        return None
    fig, ax = plt.subplots(figsize=(9, 3.6))
    limits = []
    for i, (case, r) in enumerate(results.items()):
        if len(r.t) < 2:
            continue
        period = float(r.meta.get("period") or (r.t[1] - r.t[0]))
        rate = np.abs(np.diff(r["tau"], axis=0)).max(axis=1) / period
        ax.semilogy(r.t[1:], np.maximum(rate, 1e-3), label=case, **case_style(case, i))
        if r.meta.get("driver_rate_limit"):
            limits.append(float(np.min(r.meta["driver_rate_limit"])))
    for lim in sorted(set(limits)):
        ax.axhline(lim, color="k", lw=0.8, ls=":", label=f"driver rate limit {lim:g} N m/s")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("max_j |d tau_j / dt| [N m/s]")
    ax.set_title("torque rate of the command (what the driver's limiter sees)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="upper right", fontsize=7, ncol=2)
    fig.tight_layout()
    return _save(fig, out_dir / "torque_rate.png")


def plot_collision(results: Dict[str, Result], out_dir: Path) -> Optional[Path]:
    """The collision timeline: the force on each environment object, and the monitor's worst
    |e_i| / threshold_i (detection at 1), per case; first contacts (dotted) and detections
    (solid) marked. Drawn when a case has a collision monitor."""
    cases = {c: r for c, r in results.items() if "collision" in r}
    if not cases:
        return None
    fig, axs = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    shown = dict(results) if any("f_objects" in r for r in results.values()) else cases
    for i, (case, r) in enumerate(shown.items()):
        style = case_style(case, i)
        if "f_objects" in r:
            k = r["f_objects"].shape[1] // 3
            mag = np.linalg.norm(r["f_objects"].reshape(len(r.t), k, 3), axis=2).max(axis=1)
            axs[0].plot(r.t, mag, label=case, **style)
        if case in cases:
            axs[1].semilogy(r.t, np.maximum(r["residual_ratio"][:, 0], 1e-4), label=case,
                            **style)
            flag = r["collision"][:, 0] > 0.5
            for k in np.flatnonzero(np.diff(flag.astype(int), prepend=0) > 0):
                for ax in axs:
                    ax.axvline(r.t[k], color=style.get("color", "k"), lw=0.9)
        if "f_objects" in r and case in cases:
            k = r["f_objects"].shape[1] // 3
            touching = np.any(np.linalg.norm(r["f_objects"].reshape(len(r.t), k, 3),
                                             axis=2) > 0, axis=1)
            if touching.any():
                axs[0].axvline(r.t[int(np.argmax(touching))], color=style.get("color", "k"),
                               lw=0.9, ls=":")
    axs[1].axhline(1.0, color="k", lw=0.8, ls="--", label="threshold")
    return _two_panels(fig, axs, "collisions: contact force (first contact dotted, "
                       "detection solid)", ("max |F| on an object [N]",
                                            "max_i |e_i| / threshold_i"),
                       out_dir / "collision.png", fontsize=7, ncol=2)


def make_figures(results: Dict[str, Result], axes_names: Sequence[str], baseline: str,
                 out_dir: Path) -> List[Path]:
    """Every figure that applies to these results."""
    paper = {c: results[c] for c in PAPER_CASES if c in results}
    overlay = results if len(results) <= 4 or len(paper) < 2 else paper
    paths = plot_axes(overlay, axes_names, out_dir)
    for p in (plot_path(results, out_dir), plot_deviation(results, baseline, out_dir),
              plot_torques(results, [c for c in ("impedance", "proposed", "proposed_bl")
                                     if c in results] or list(results)[:2], out_dir),
              plot_dob(results, out_dir, axes_names), plot_orientation_error(results, out_dir),
              plot_saturation(results, out_dir), plot_windup(results, out_dir),
              plot_force(results, out_dir), plot_torque_rate(results, out_dir),
              plot_energy(results, out_dir),
              plot_collision(results, out_dir)):
        if p is not None:
            paths.append(p)
    return paths


# --------------------------------------------------------------------------- studies
