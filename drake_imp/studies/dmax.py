"""d_max study: the smallest ISMC gain that keeps the deviation from the baseline in bounds.

For a case with the ISMC, bisect d_max in [0, d_hi] for the smallest value whose max deviation
from the baseline case stays under ``threshold``, once with the case's DOB and once with the DOB
removed. The ratio of the two is the gain reduction the DOB buys (the paper: about 70%).
Deviation is assumed to fall as d_max grows (checked at the bracket ends).

With pure unit-vector control (phi = 0) a discrete ISMC chatters with an amplitude that grows
with d_max, so a large gain stops helping; by default the study therefore scales the boundary
layer with the gain, phi = d_max T (``boundary_layer_periods`` = 1): inside the layer the ISMC
is then u = -s2 / T, the deadbeat discrete-time equivalent control, saturated at d_max.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Callable, List, Optional, Tuple

import numpy as np

from drake_imp.results.result import Result
from drake_imp.sim.schema import IsmcConfig, Scenario
from drake_imp.sim.simulate import SimulationDiverged, run_study_case


@dataclass
class DmaxSearch:
    label: str
    d_max: float                       # smallest passing d_max found [m/s^2]
    max_dev_m: float                   # its max deviation
    evaluations: List[Tuple[float, float]] = field(default_factory=list)   # (d_max, dev)


@dataclass
class DmaxStudy:
    threshold_m: float
    with_dob: DmaxSearch
    without_dob: DmaxSearch

    @property
    def reduction(self) -> float:
        """1 - d_max(with DOB) / d_max(without DOB)."""
        return 1.0 - self.with_dob.d_max / self.without_dob.d_max


def max_deviation(r: Result, baseline: Result) -> float:
    k = min(len(r.t), len(baseline.t))
    return float(np.linalg.norm(r["x"][:k] - baseline["x"][:k], axis=1).max())


def find_min_dmax(s: Scenario, baseline: Result, threshold: float, label: str,
                  d_start: float = 10.0, d_limit: float = 1e5, rel_tol: float = 0.02,
                  boundary_layer_periods: Optional[float] = 1.0,
                  log: Optional[Callable[[str], None]] = None) -> DmaxSearch:
    """Bisection on d_max for max deviation < threshold (a diverged run counts as failing).
    ``boundary_layer_periods``: phi = that * d_max * T; None keeps the case's own phi."""
    evals: List[Tuple[float, float]] = []

    def dev(d: float) -> float:
        sc = copy.deepcopy(s)
        ismc = sc.controller.ismc or IsmcConfig()
        ismc.d_max = float(d)
        if boundary_layer_periods is not None:
            ismc.boundary_layer = boundary_layer_periods * d * sc.controller.period
        sc.controller.ismc = ismc
        try:
            value = max_deviation(run_study_case(sc, label), baseline)
        except SimulationDiverged:
            value = float("inf")
        evals.append((float(d), value))
        if log:
            log(f"  {label}: d_max = {d:9.3f} m/s^2 -> max dev {value * 1e3:9.4f} mm")
        return value

    hi = d_start
    stalled = 0
    while dev(hi) >= threshold:
        best = min(e[1] for e in evals[:-1]) if len(evals) > 1 else float("inf")
        # A floor: close to the threshold, and doubling the gain no longer helps.
        near = best < 10 * threshold
        stalled = stalled + 1 if near and evals[-1][1] > 0.99 * best else 0
        hi *= 2.0
        if hi > d_limit or stalled >= 3:
            floor_d, floor_dev = min(evals, key=lambda e: e[1])
            raise RuntimeError(
                f"{label}: no d_max up to {evals[-1][0]:g} m/s^2 keeps the max deviation under "
                f"{threshold * 1e3:g} mm; the best was {floor_dev * 1e3:.3g} mm at d_max = "
                f"{floor_d:g} (a floor set by the 1-sample delay of the discrete loop)")
    lo = 0.0
    if dev(lo) < threshold:
        return DmaxSearch(label, 0.0, evals[-1][1], evals)
    while hi - lo > rel_tol * hi:
        mid = 0.5 * (lo + hi)
        if dev(mid) < threshold:
            hi = mid
        else:
            lo = mid
    best = min((e for e in evals if e[0] == hi), key=lambda e: e[1])
    return DmaxSearch(label, hi, best[1], evals)


def search_task(case_text: str, baseline_text: str, base_dir: str, threshold: float,
                with_dob: bool, kw: dict) -> DmaxSearch:
    """One d_max search as an engine task (plain data in, a DmaxSearch out)."""
    from drake_imp.sim.scenario import load_experiment

    def load(text):
        return next(iter(load_experiment(text=text, base_dir=base_dir).cases.values()))
    case = load(case_text)
    if not with_dob:
        case.controller.dob = None
    base = run_study_case(load(baseline_text), "baseline")
    return find_min_dmax(case, base, threshold, "with DOB" if with_dob else "without DOB",
                         **kw)


def dmax_study_parallel(case_text: str, baseline_text: str, base_dir: str, threshold: float,
                        engine, **kw) -> DmaxStudy:
    """The two searches (with and without the DOB) as two tasks on ``engine`` (they run at
    the same time on a cluster of >= 2 workers)."""
    futures = [engine.submit(search_task, case_text, baseline_text, base_dir, threshold, w, kw,
                             key=f"dmax-{'with' if w else 'without'}-dob") for w in (True, False)]
    with_dob, without = (f.result() for f in futures)
    return DmaxStudy(threshold, with_dob, without)


def dmax_study(case: Scenario, baseline: Scenario, threshold: float,
               log: Optional[Callable[[str], None]] = None, **kw) -> DmaxStudy:
    """Run the study for ``case`` (which should have a DOB) against ``baseline``."""
    if case.controller.dob is None:
        raise ValueError("the d_max study needs a case with a DOB (controller.dob)")
    base = run_study_case(baseline, "baseline")
    with_dob = find_min_dmax(case, base, threshold, "with DOB", log=log, **kw)
    no_dob = copy.deepcopy(case)
    no_dob.controller.dob = None
    without = find_min_dmax(no_dob, base, threshold, "without DOB", log=log,
                            d_start=max(with_dob.d_max, 1.0) * 4.0, **kw)
    return DmaxStudy(threshold, with_dob, without)
