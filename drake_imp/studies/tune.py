"""``drake-imp tune``: the robust parts' settings that hold on the scenario's robot as it is.

A grid over the DOB time constants, the ISMC's d_max and boundary layer and, when the robot
has a driver, the controller's knowledge of it (controller.driver_model: none, the driver's
own values, and those with limit_command), run on the studies engine (serial or Dask,
resumable, with progress). The objective is the max deviation from the scenario's baseline
case (the same-driver nominal: the driver is in the base scenario), subject to

- no divergence (the run finished);
- the command's rate at or below the driver's rate limit on every joint at every tick
  (max_torque_rate <= robot.driver.torque_rate_limit), when the driver has one;
- the peak torque of every joint within controller.torque_limits, when given.

Writes into its folder: ``study.yaml`` (the grid as a study file) and what a sweep writes,
``candidates.csv`` (every candidate with its objective, feasibility and why), ``tradeoff.png``
(max deviation against max torque rate, the chosen candidate marked) and ``tuned.yaml``: the
scenario with one more case, ``<case>_tuned``, that ``drake-imp run`` accepts as it is.
"""
from __future__ import annotations

import copy
import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional

import yaml

from drake_imp.results.files import atomic_write_bytes, atomic_write_text
from drake_imp.sim.scenario import ScenarioError, load_experiment
from drake_imp.sim.schema import Scenario, broadcast


@dataclass
class Candidate:
    point: int
    params: Dict[str, Any]
    status: str
    max_dev_m: Optional[float]
    peak_rate: Optional[float]
    feasible: bool
    why: str


@dataclass
class TuneResult:
    chosen: Optional[Candidate]
    candidates: List[Candidate] = field(default_factory=list)
    tuned_case: str = ""
    ran: int = 0
    reused: int = 0


def default_search(s: Scenario) -> Dict[str, List[Any]]:
    """The search space for one case: only the parts the case has, around its own values."""
    c, grid = s.controller, {}
    if c.dob is not None:
        # 1 ms: what holds the Panda within 0.2 mm behind libfranka's path with encoders and
        # a differentiated velocity (docs/driver.md)
        grid["controller.dob.time_constant"] = sorted({0.001, 0.002, 0.005,
                                                       c.dob.time_constant})
    if c.ismc is not None:
        d = float(c.ismc.d_max)
        grid["controller.ismc.d_max"] = sorted({d, round(d / 4, 6)})
        grid["controller.ismc.boundary_layer"] = sorted({0.05, 0.1, 0.3,
                                                         float(c.ismc.boundary_layer)})
    dr = s.robot.driver
    if dr.torque_path():
        mirror = {"command_delay": dr.command_delay, "torque_filter_hz": dr.torque_filter_hz,
                  "measurement_delay": dr.measurement_delay,
                  "torque_rate_limit": None if dr.torque_rate_limit is None
                  else list(dr.torque_rate_limit)}
        if c.driver_model is not None and c.driver_model.mirror:
            # The case mirrors the driver (controller.driver_model.mirror): keep to that
            # form, which a tuned case merged over it must not contradict.
            mirror = {"mirror": True, "limit_command": False}
        options: List[Any] = [None, mirror]
        if dr.torque_rate_limit is not None:
            options.append({**mirror, "limit_command": True})
            if dr.reflex_names():       # a Franka: only a limited command (_judge_for_franka)
                options.remove(mirror)
        grid["controller.driver_model"] = options
    return grid


def _constraints(s: Scenario, n: int):
    dr, c = s.robot.driver, s.controller
    rate = None if dr.torque_rate_limit is None else broadcast(dr.torque_rate_limit, n)
    limits = None
    if c.torque_limits is not None and not isinstance(c.torque_limits, str):
        limits = broadcast(list(c.torque_limits), n)
    return rate, limits


def judge(row: Dict[str, Any], rate, limits) -> Candidate:
    """A points.csv row as a Candidate: objective, feasibility and the reason."""
    def num(key):
        v = row.get(key, "")
        return None if v in ("", None) else float(v)

    def vec(key):
        v = row.get(key, "")
        return None if v in ("", None) else (json.loads(v) if isinstance(v, str) else v)
    status = row.get("status", "")
    dev, peak = num("max_dev_m"), num("peak_torque_rate_Nm_per_s")
    why = []
    if status != "ok":
        why.append(status or "not run")
    elif row.get("reflex") not in ("", None):        # robot.driver.reflexes stopped it
        reflex = vec("reflex")
        why.append(f"the robot stops it: {reflex['name']} at t = {reflex['t']:.3f} s on "
                   f"{reflex['joint']}")
    else:
        for metric, bound, what in (("max_torque_rate", rate, "torque rate above the "
                                     "driver's limit"),
                                    ("max_abs_torque", limits, "torque above torque_limits")):
            if bound is None:
                continue
            over = [j + 1 for j, (v, lim) in enumerate(zip(vec(metric), bound))
                    if v > lim * (1 + 1e-9)]
            if over:
                why.append(f"{what} on joint(s) {', '.join(map(str, over))}")
    return Candidate(int(row["point"]), {}, status, dev, peak, not why, "; ".join(why))


def _judge_for_franka(s: Scenario, cand: Candidate) -> None:
    """A Franka (a case with robot.driver.reflexes) refuses a robust controller that does not
    model its command path (drake-imp control --driver franka, apps/franka_io.py: measured on
    franky-sim, such a case leaves the joint speed limits within 0.5 s), and needs a command
    that the controller itself keeps within the robot's rate limit (limit_command): such a
    candidate is infeasible however well it simulates."""
    if not s.robot.driver.reflex_names() or "controller.driver_model" not in cand.params:
        return
    robust = s.controller.dob is not None or s.controller.ismc is not None
    model = cand.params["controller.driver_model"]
    if robust and model is None and cand.feasible:
        cand.feasible = False
        cand.why = ("a Franka refuses it: its DOB / ISMC do not model the robot's command "
                    "path (controller.driver_model)")
    elif robust and isinstance(model, dict) and not model.get("limit_command") and \
            s.robot.driver.torque_rate_limit is not None and cand.feasible:
        # Measured on franka-sim (reflexes enforced): fr3_circle's tuned gains without
        # limit_command simulated at 305 N m/s and sent 15,554 and 17,574 N m/s in 2 of 3
        # runs of 10 s after a late state, then a reflex (docs/driver.md).
        cand.feasible = False
        cand.why = ("a Franka needs the command within its rate limit at every cycle, "
                    "whatever reaches the controller: controller.driver_model.limit_command")


def _resolved_raw(exp) -> Dict[str, Any]:
    """The experiment's raw mapping with paths made absolute, so that a file written
    elsewhere (the tuner's folder) loads the same robot."""
    raw = copy.deepcopy(exp.raw)
    base = Path(exp.path).parent if exp.path else Path.cwd()
    robot = raw.get("robot") or {}
    urdf = robot.get("urdf")
    if isinstance(urdf, str) and not urdf.startswith("package://") and (base / urdf).is_file():
        robot["urdf"] = str((base / urdf).resolve())
    for name, folder in list((robot.get("packages") or {}).items()):
        if not Path(folder).is_absolute():
            robot["packages"][name] = str((base / folder).resolve())
    return raw


def tune(scenario: Path, case: str, out: Path, engine, grid: Optional[Dict[str, list]] = None,
         duration: Optional[float] = None, resume: bool = False, progress=None) -> TuneResult:
    """Search, judge, choose, write (see the module docstring). Raises ScenarioError."""
    from drake_imp.studies.figures import plot_tradeoff
    from drake_imp.studies.sweep import _set_path, load_study, run_study

    exp = load_experiment(scenario, duration=duration)
    if case not in exp.cases:
        raise ScenarioError(f"{exp.path}: no case named {case!r} (cases: "
                            f"{', '.join(exp.cases)})")
    if case == exp.baseline:
        raise ScenarioError(f"{exp.path}: case {case!r} is the baseline the deviation is "
                            f"measured against; tune another case")
    s = exp.cases[case]
    grid = grid if grid is not None else default_search(s)
    if not grid:
        raise ScenarioError(f"{exp.path}: case {case!r} has no DOB, ISMC or driver to tune")
    out.mkdir(parents=True, exist_ok=True)
    study_file = out / "study.yaml"
    atomic_write_text(study_file, yaml.safe_dump(
        {"name": f"{exp.name}_{case}_tune", "scenario": str(Path(exp.path).resolve()),
         "cases": [case], **({"duration": duration} if duration else {}),
         "fixed_baseline": True, "grid": grid},
        sort_keys=False))
    study = load_study(study_file)
    run = run_study(study, out, engine, resume=resume, progress=progress)
    from drake_imp.sim.robot import load_model_info
    from drake_imp.sim.schema import robot_description
    n = load_model_info(robot_description(s.robot)).num_velocities
    rate, limits = _constraints(s, n)
    candidates = []
    for row in run.rows:
        if row["case"] != case:
            continue
        cand = judge(row, rate, limits)
        cand.params = {k: study.points[cand.point][k] for k in grid}
        _judge_for_franka(s, cand)
        candidates.append(cand)
    feasible = [c for c in candidates if c.feasible and c.max_dev_m is not None]
    chosen = min(feasible, key=lambda c: c.max_dev_m) if feasible else None
    result = TuneResult(chosen, candidates, f"{case}_tuned", run.ran, run.reused)
    _write_candidates(out, candidates, chosen)
    plot_tradeoff(candidates, chosen, None if rate is None else min(rate), out)
    if chosen is not None:
        raw = _resolved_raw(exp)
        raw.setdefault("cases", {})
        tuned = copy.deepcopy((exp.raw.get("cases") or {}).get(case) or {})
        for path, value in chosen.params.items():   # as the study applied them to the case
            _set_path(tuned, path, copy.deepcopy(value))
        raw["cases"][result.tuned_case] = tuned
        if duration is not None:
            raw["duration"] = float(duration)
        text = (f"# {exp.name} with one more case, {result.tuned_case}: drake-imp tune's choice "
                f"for {case!r}\n# (max deviation {chosen.max_dev_m * 1e3:.4g} mm from "
                f"{exp.baseline!r}; see candidates.csv)\n" + yaml.safe_dump(raw, sort_keys=False))
        atomic_write_text(out / "tuned.yaml", text)
        load_experiment(out / "tuned.yaml")             # run accepts it as it is
    return result


def _write_candidates(out: Path, candidates: List[Candidate], chosen) -> None:
    keys = list(candidates[0].params) if candidates else []
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["point", *keys, "status", "max_dev_m", "peak_torque_rate_Nm_per_s", "feasible",
                "why", "chosen"])
    for c in candidates:
        w.writerow([c.point, *[json.dumps(c.params[k]) if isinstance(c.params[k], (dict, list))
                               or c.params[k] is None else c.params[k] for k in keys],
                    c.status, "" if c.max_dev_m is None else c.max_dev_m,
                    "" if c.peak_rate is None else c.peak_rate, int(c.feasible), c.why,
                    int(c is chosen)])
    atomic_write_bytes(out / "candidates.csv", buf.getvalue().encode())
