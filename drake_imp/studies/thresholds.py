"""Collision thresholds from a disturbance-only run: what the monitor must not call a collision.

Run the case(s) with the monitor detecting only (reaction none, thresholds out of reach), take
per joint the largest fast residual max_t |e_i(t)| [N m] that the disturbances, the model error
and the measured contact left, and propose threshold_i = max(margin * that, floor).
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional

import numpy as np

from drake_imp.results.metrics import first_contact_time
from drake_imp.sim.scenario import has_force_sensor
from drake_imp.sim.schema import CollisionConfig, Scenario

#: The thresholds of a detect-only run [N m]: no residual reaches them.
OUT_OF_REACH = 1.0e12


@dataclass
class ThresholdProposal:
    joints: List[str]
    peak: List[float]                       # max |e_i| over the runs [N m]
    thresholds: List[float]                 # proposed [N m]
    margin: float
    floor: float
    cases: List[str]
    notes: List[str] = field(default_factory=list)

    def yaml(self) -> str:
        """The proposal as a scenario snippet (thresholds per joint, {joint: value})."""
        inner = ", ".join(f"{j}: {v:.3g}" for j, v in zip(self.joints, self.thresholds))
        return f"controller:\n  collision: {{thresholds: {{{inner}}}}}"


def detect_only(s: Scenario) -> Scenario:
    """A copy of ``s`` whose monitor only watches: its own observer settings (or the
    defaults), reaction none, thresholds out of reach."""
    s = copy.deepcopy(s)
    cc = s.controller.collision
    keep = {} if cc is None else {"observer_gain": cc.observer_gain,
                                  "baseline_time_constant": cc.baseline_time_constant}
    s.controller.collision = CollisionConfig(thresholds=[OUT_OF_REACH], reaction="none",
                                             ft_wrench=has_force_sensor(s), **keep)
    return s


def propose_thresholds(cases: Dict[str, Scenario], margin: float = 2.0, floor: float = 1.0,
                       run: Optional[Callable] = None) -> ThresholdProposal:
    """Run every case detect-only and propose thresholds (module docstring). ``run``:
    run_case's signature (default run_study_case: the fused controller where it covers the
    case, as the other studies run)."""
    if not margin >= 1.0 or not floor > 0.0 or not np.isfinite(margin + floor):
        raise ValueError(f"margin must be >= 1 and floor > 0 (finite), got {margin}, {floor}")
    if run is None:
        from drake_imp.sim.simulate import run_study_case as run
    peak = None
    notes, joints = [], []
    for name, s in cases.items():
        r = run(detect_only(s), name)
        e = np.abs(r["collision_residual"]).max(axis=0)
        peak = e if peak is None else np.maximum(peak, e)
        joints = r.meta["joint_names"]
        first = first_contact_time(r)
        if first is not None:
            sensed = has_force_sensor(s)
            notes.append(f"case {name!r} touches an object from t = {first:.3f} s: the "
                         f"thresholds include what "
                         + ("the F/T sensor did not explain" if sensed else
                            "that contact did (no F/T sensor): pick a case without "
                            "collisions"))
    th = np.maximum(margin * peak, floor)
    return ThresholdProposal(joints=list(joints), peak=[float(v) for v in peak],
                             thresholds=[float(v) for v in th], margin=float(margin),
                             floor=float(floor), cases=list(cases), notes=notes)


def count_detections(path: str, case: str, thresholds: Optional[List[float]] = None,
                     duration: Optional[float] = None) -> Dict[str, object]:
    """Run ``case`` of the scenario file at ``path`` with the collision monitor on (the
    case's own, or ``thresholds`` with the default settings, reaction yield_nullspace) and
    return {detections, first_detection_s, max_ratio}: how the thresholds hold over it.
    A plain function of file names, so that a process pool can run it."""
    from drake_imp.results.metrics import collision_metrics
    from drake_imp.sim.scenario import load_experiment
    from drake_imp.sim.simulate import run_study_case
    s = copy.deepcopy(load_experiment(path, duration=duration).cases[case])
    if thresholds is not None:
        s.controller.collision = CollisionConfig(thresholds=list(thresholds),
                                                 ft_wrench=has_force_sensor(s))
    r = run_study_case(s, case)
    c = collision_metrics(r)
    return {"detections": c["detections"], "first_detection_s": c["collision_time_s"],
            "max_ratio": float(r["residual_ratio"].max())}


def propose_for_file(path: str, cases: List[str], margin: float = 2.0,
                     floor: float = 1.0) -> List[float]:
    """propose_thresholds over ``cases`` of the scenario file at ``path``: the thresholds
    (a plain function of file names, so that a process pool can run it)."""
    from drake_imp.sim.scenario import load_experiment
    exp = load_experiment(path)
    return propose_thresholds({c: exp.cases[c] for c in cases}, margin, floor).thresholds
