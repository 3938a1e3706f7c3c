"""Study figures (a metric against each parameter, heat maps of 2-D grids, distributions of
random studies) from the rows of points.csv."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drake_imp.results.figures import case_style  # noqa: E402
from drake_imp.results.files import save_figure  # noqa: E402

#: Metrics shown in the figures (when present).
FIGURE_METRICS = ("max_dev_m", "rms_dev_m", "max_error_m", "chatter_Nm_per_step",
                  "max_dev_rad", "max_force_dev_N")


def _save(fig, path: Path) -> Path:
    return save_figure(fig, path)


def _numeric(values) -> Optional[np.ndarray]:
    try:
        arr = np.asarray([float(v) for v in values])
    except (TypeError, ValueError):
        return None
    return arr


def study_figures(study, rows, out_dir: Path) -> List[Path]:
    """Each metric against each parameter (one colour per case), a heat map per case for a
    2-D grid, and for random studies the distribution of each metric per case."""
    paths: List[Path] = []
    ok = [r for r in rows if r["status"] == "ok"]
    cases = [c for c in study.cases if any(r["case"] == c for r in ok)]
    params = list(study.points[0]) if study.points else []
    metrics = [m for m in FIGURE_METRICS if any(r.get(m, "") != "" for r in ok)]
    for p in params:
        fig, axs = plt.subplots(len(metrics), 1, figsize=(8, 2.8 * len(metrics)), sharex=True,
                                squeeze=False)
        for ax, metric in zip(axs[:, 0], metrics):
            for i, case in enumerate(cases):
                pts = [(r[p], r[metric]) for r in ok if r["case"] == case
                       and r.get(p, "") != "" and r.get(metric, "") != ""]
                xs = _numeric([a for a, _ in pts])
                if not pts or xs is None:
                    continue
                ys = np.asarray([b for _, b in pts], dtype=float)
                order = np.argsort(xs)
                color = case_style(case, i).get("color")
                ax.plot(xs[order], ys[order], "o-" if study.grid else "o", ms=3, lw=0.8,
                        label=case, color=color)
            ax.set_ylabel(metric)
            if metric.endswith(("_m", "_rad", "_N")) and all(
                    float(r[metric]) > 0 for r in ok if r.get(metric, "") not in ("", 0)):
                ax.set_yscale("log")
            ax.grid(alpha=0.3, which="both")
            if ax.get_legend_handles_labels()[0]:     # a parameter of mappings draws none
                ax.legend(loc="best", fontsize=7)
        axs[-1, 0].set_xlabel(p)
        axs[0, 0].set_title(f"{study.name}: metrics against {p}")
        fig.tight_layout()
        paths.append(_save(fig, out_dir / f"metrics_vs_{p.replace('.', '_')}.png"))
    if len(study.grid) == 2 and not study.random and "max_dev_m" in metrics:
        (pa, va), (pb, vb) = study.grid.items()
        for case in cases:
            grid = np.full((len(va), len(vb)), np.nan)
            for r in ok:
                if r["case"] == case and r.get("max_dev_m", "") != "" and r.get(pa, "") != "" \
                        and r.get(pb, "") != "":
                    grid[va.index(r[pa]), vb.index(r[pb])] = float(r["max_dev_m"]) * 1e3
            if np.all(np.isnan(grid)):
                continue
            fig, ax = plt.subplots(figsize=(6.5, 5))
            im = ax.imshow(np.log10(np.maximum(grid, 1e-6)), origin="lower", cmap="viridis",
                           aspect="auto")
            for i in range(len(va)):
                for j in range(len(vb)):
                    if np.isfinite(grid[i, j]):
                        ax.text(j, i, f"{grid[i, j]:.3g}", ha="center", va="center",
                                color="w", fontsize=8)
            ax.set_xticks(range(len(vb)), [str(v) for v in vb])
            ax.set_yticks(range(len(va)), [str(v) for v in va])
            ax.set_xlabel(pb)
            ax.set_ylabel(pa)
            fig.colorbar(im, label="log10 max deviation [mm]")
            ax.set_title(f"{case}: max deviation [mm]")
            fig.tight_layout()
            paths.append(_save(fig, out_dir / f"heatmap_{case}.png"))
    if study.random:
        fig, axs = plt.subplots(len(metrics), 1, figsize=(8, 2.8 * len(metrics)),
                                squeeze=False)
        for ax, metric in zip(axs[:, 0], metrics):
            values = {c: np.asarray([float(r[metric]) for r in ok if r["case"] == c
                                     and r.get(metric, "") != ""]) for c in cases}
            values = {c: v for c, v in values.items() if len(v) and np.all(v > 0)}
            if not values:
                continue
            lo = min(v.min() for v in values.values())
            hi = max(v.max() for v in values.values())
            bins = np.logspace(np.log10(lo), np.log10(hi * 1.0001), 25) if hi > lo else 10
            for i, (case, v) in enumerate(values.items()):
                ax.hist(v, bins=bins, alpha=0.55, label=f"{case} (median {np.median(v):.3g})",
                        color=case_style(case, i)["color"])
            if hi > lo:
                ax.set_xscale("log")
            ax.set_xlabel(metric)
            ax.set_ylabel("points")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        axs[0, 0].set_title(f"{study.name}: distributions over {len(study.points)} draws")
        fig.tight_layout()
        paths.append(_save(fig, out_dir / "distributions.png"))
    return paths


def plot_tradeoff(candidates, chosen, rate_limit: Optional[float], out_dir: Path
                  ) -> Optional[Path]:
    """drake-imp tune: max deviation from the baseline against the max torque rate of each
    candidate (feasible filled, infeasible hollow, the chosen one a star; the driver's rate
    limit dotted)."""
    done = [c for c in candidates if c.max_dev_m is not None and c.peak_rate is not None]
    if not done:
        return None
    fig, ax = plt.subplots(figsize=(7, 4.6))
    for feasible, style in ((True, dict(color="tab:blue", label="feasible")),
                            (False, dict(facecolors="none", edgecolors="tab:red",
                                         label="infeasible"))):
        pts = [c for c in done if c.feasible == feasible]
        if pts:
            ax.scatter([c.peak_rate for c in pts], [c.max_dev_m * 1e3 for c in pts], s=28,
                       **style)
    if chosen is not None:
        ax.scatter([chosen.peak_rate], [chosen.max_dev_m * 1e3], marker="*", s=260,
                   color="gold", edgecolors="k", zorder=5, label=f"chosen (point {chosen.point})")
    if rate_limit is not None:
        ax.axvline(rate_limit, color="k", ls=":", lw=0.9, label=f"rate limit {rate_limit:g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    for values, setlim in (([c.peak_rate for c in done], ax.set_xlim),
                           ([c.max_dev_m * 1e3 for c in done], ax.set_ylim)):
        lo, hi = min(values), max(values)
        if lo > 0 and hi <= lo * 1.01:      # one value (every command at the limit): a decade
            setlim(lo / 3.0, hi * 3.0)
    ax.set_xlabel("max torque rate of the command [N m/s]")
    ax.set_ylabel("max deviation from the baseline [mm]")
    ax.set_title("tune: accuracy against torque rate, every candidate")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    return _save(fig, out_dir / "tradeoff.png")
