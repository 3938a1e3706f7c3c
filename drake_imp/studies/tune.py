"""``drake-imp tune``: the robust parts' settings that hold on the scenario's robot as it is.

A search over the DOB time constants, the ISMC (off, i.e. the DOB alone, or on with its d_max
and boundary layer) and, when the robot has a driver, the controller's knowledge of it
(controller.driver_model: none, the driver's own values, and those with limit_command): by
default Optuna's TPE sampler with constraints, ``trials`` candidates on the studies engine
(serial or Dask, as many in flight as it has workers), or an exhaustive grid (``--grid``,
``--param``). The objective is the max deviation from the baseline under the same limits:
the scenario's baseline case (the same-driver nominal: the driver is in the base scenario),
or, where the driver's rate limit binds on it, that case under the controller's own limit
(driver_model mirror + limit_command), subject to

- no divergence (the run finished), and no reflex of the robot;
- the command's rate at or below the driver's rate limit on every joint at every tick
  (max_torque_rate <= robot.driver.torque_rate_limit), when the driver has one: a run that
  passes it is stopped there (it is infeasible however it ends);
- the peak torque of every joint within controller.torque_limits, when given.

Writes into its folder: ``candidates.csv`` (every candidate with its objective, feasibility
and why), ``tradeoff.png`` (max deviation against max torque rate, the chosen candidate
marked), ``importance.json`` (each parameter's importance, Optuna's PED-ANOVA; TPE only),
``trials.jsonl`` (the finished trials: a resumed search adds them back and runs none again),
``tasks/`` (every run) and ``tuned.yaml``: the scenario with one more case, ``<case>_tuned``,
that ``drake-imp run`` accepts as it is (and the limited baseline as its baseline where that
was used).
"""
from __future__ import annotations

import copy
import csv
import dataclasses
import io
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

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
    baseline: str = ""             # the case the candidates were measured against
    note: str = ""                 # why that is not the scenario's baseline ("" when it is)

    def summary(self) -> str:
        """``24 feasible, 16 refused at load: unstable behind the driver, ...``."""
        from drake_imp.studies.sweep import count_reasons, short_reason
        prefix = "refused at load: "

        def short(why: str) -> str:
            if why.startswith(prefix):
                return prefix + short_reason(why[len(prefix):])
            return why.split(" on joint")[0].split(": ")[0]
        return count_reasons(["" if c.feasible else short(c.why) for c in self.candidates])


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
        grid["controller.ismc.d_max"] = sorted({0.0, d, round(d / 4, 6)})   # 0: the DOB alone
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
    if status == "refused":
        why.append(f"refused at load: {row.get('message', '')}")
    elif status == "stopped":      # it left the constraints: the reason is in its message
        why.append("stopped early: " + row.get("message", "").split(": ", 1)[-1])
    elif status != "ok":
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


# --------------------------------------------------------------------------- the baseline
@dataclass
class Baseline:
    """What the candidates are measured against: the scenario's baseline case, or, where the
    driver's rate limit binds on it, the same case under the controller's own limit
    (``driver_model: {mirror: true, limit_command: true}``), so that the limit is not
    counted as error."""
    case: str
    override: Dict[str, Any]
    note: str = ""


def _task_text(raw: Dict[str, Any], override: Dict[str, Any], params: Dict[str, Any],
               name: str) -> str:
    """One resolved single-case scenario (YAML): the base, the case's override, the params."""
    from drake_imp.sim.scenario import _merge
    from drake_imp.studies.sweep import _set_path
    base = {k: v for k, v in raw.items() if k not in ("cases", "baseline")}
    merged = _merge(base, override or {})
    for path, value in params.items():
        _set_path(merged, path, copy.deepcopy(value))
    merged["name"] = name
    return yaml.safe_dump(merged, sort_keys=True)


def _key(text: str, case: str) -> str:
    from drake_imp.studies.sweep import scenario_hash
    return scenario_hash(text + f"\ncase: {case}")


class _Runs:
    """Tasks on the engine, each saved under ``out/tasks/<hash>.json`` when it finishes, so
    that a resumed tune (or the same candidate asked twice) runs nothing again."""

    def __init__(self, out: Path, engine, base_dir: str, resume: bool):
        self.out, self.engine, self.base_dir, self.resume = out, engine, base_dir, resume
        (out / "tasks").mkdir(parents=True, exist_ok=True)
        self.ran = self.reused = 0

    def done(self, key: str) -> Optional[Dict[str, Any]]:
        from drake_imp.studies.sweep import FINISHED, _load_done
        rec = _load_done(self.out, key) if self.resume else None
        return rec if rec is not None and rec.get("status") in FINISHED else None

    def submit(self, text: str, case: str, key: str, stop_rate=None):
        from drake_imp.studies.sweep import run_task
        return self.engine.submit(run_task, text, self.base_dir, case, False, stop_rate,
                                  key=f"{case}-{key}")

    def finish(self, future, key: str) -> Dict[str, Any]:
        from drake_imp.studies.sweep import FINISHED, _save_done
        try:
            rec = future.result()
        except KeyboardInterrupt:
            raise
        except Exception as e:      # noqa: BLE001 - a lost worker: recorded, not raised
            kind = type(e).__name__
            rec = {"status": "lost" if kind == "KilledWorker" else "error",
                   "message": f"{kind}: {' '.join(str(e).split())[:300]}", "metrics": {},
                   "wall_s": 0.0}
        if rec["status"] in FINISHED:
            _save_done(self.out, key, rec, False)
        self.ran += 1
        return rec

    def run(self, text: str, case: str) -> Dict[str, Any]:
        key = _key(text, case)
        rec = self.done(key)
        if rec is not None:
            self.reused += 1
            return rec
        return self.finish(self.submit(text, case, key), key)


def limited_baseline(exp, runs: _Runs, rate) -> Tuple[Baseline, Dict[str, Any]]:
    """The baseline to measure against and its run (see Baseline)."""
    b = exp.baseline
    override = copy.deepcopy((exp.raw.get("cases") or {}).get(b) or {})
    text = _task_text(exp.raw, override, {}, f"{exp.name}_{b}")
    rec = runs.run(text, b)
    s = exp.cases[b]
    limited = s.controller.driver_model is not None and s.controller.driver_model.limit_command
    if rate is None or limited or rec.get("status") != "ok":
        return Baseline(b, override), rec
    peak = rec["metrics"].get("max_torque_rate") or []
    if all(v <= lim * (1 + 1e-9) for v, lim in zip(peak, rate)):
        return Baseline(b, override), rec
    from drake_imp.sim.scenario import _merge
    bound = _merge(override, {"controller": {"driver_model": {"mirror": True,
                                                              "limit_command": True}}})
    name = f"{b}_limited"
    rec = runs.run(_task_text(exp.raw, bound, {}, f"{exp.name}_{name}"), name)
    note = (f"the driver's rate limit binds on {b!r} (its command peaks at {max(peak):.4g} "
            f"N m/s against {min(rate):.4g}): the candidates are measured against {name!r}, "
            f"the same case under the controller's own limit (driver_model mirror, "
            f"limit_command)")
    return Baseline(name, bound, note), rec


# --------------------------------------------------------------------------- the search
@dataclass
class Dimension:
    """One dimension of the search: a key path and its range (log-uniform floats), or its
    choices (labels for values a sampler cannot hold, such as a driver model)."""
    path: str
    low: float = 0.0
    high: float = 0.0
    choices: Optional[Dict[str, Any]] = None


def search_space(s: Scenario) -> List[Dimension]:
    """What tune searches for one case: the parts it has. The DOB time constants
    (log-uniform 0.5-20 ms), the ISMC on or off (off: d_max = 0, the DOB alone) and, on, its
    d_max (log-uniform from a twentieth to twice the case's) and boundary layer (0.01-1
    m/s), and the driver model options of ``default_search``."""
    c, dims = s.controller, []
    if c.dob is not None:
        dims.append(Dimension("controller.dob.time_constant", 5e-4, 2e-2))
    if c.nullspace is not None and c.nullspace.dob_time_constant is not None:
        dims.append(Dimension("controller.nullspace.dob_time_constant", 5e-4, 2e-2))
    if c.ismc is not None:
        d = max(float(c.ismc.d_max), 1.0)
        dims.append(Dimension("ismc", choices={"on": True, "off": False}))
        dims.append(Dimension("controller.ismc.d_max", d / 20.0, 2.0 * d))
        dims.append(Dimension("controller.ismc.boundary_layer", 0.01, 1.0))
    options = default_search(s).get("controller.driver_model")
    if options:
        dims.append(Dimension("controller.driver_model", choices={
            ("none" if o is None else "limit_command" if o.get("limit_command") else "mirror"):
            o for o in options}))
    return dims


def _round(x: float) -> float:
    """A sampled value to 3 significant digits (what the scenario and the CSV hold)."""
    return float(f"{x:.3g}")


def _suggest(trial, dims: List[Dimension], s: Scenario) -> Dict[str, Any]:
    """A trial's key paths and values (ISMC off: d_max 0 and the case's boundary layer),
    floats to 3 significant digits."""
    params: Dict[str, Any] = {}
    on = True
    for d in dims:
        if d.path == "ismc":
            on = d.choices[trial.suggest_categorical("ismc", list(d.choices))]
        elif d.path.startswith("controller.ismc."):
            if on:
                params[d.path] = _round(trial.suggest_float(d.path, d.low, d.high, log=True))
            else:
                params[d.path] = 0.0 if d.path.endswith("d_max") else \
                    float(s.controller.ismc.boundary_layer)
        elif d.choices is not None:
            params[d.path] = copy.deepcopy(d.choices[trial.suggest_categorical(
                d.path, list(d.choices))])
        else:
            params[d.path] = _round(trial.suggest_float(d.path, d.low, d.high, log=True))
    return params


def _violation(cand: Candidate, row: Dict[str, Any], rate) -> float:
    """How far a candidate is outside the constraints (<= 0: inside): the rate's excess over
    the limit (relative), else 1 for a run that did not finish or that the robot stopped."""
    if cand.feasible:
        return 0.0
    peak = row.get("max_torque_rate")
    if row.get("status") == "ok" and rate is not None and peak:
        return max(max(v / lim - 1.0 for v, lim in zip(peak, rate)), 1e-6)
    return 1.0


def _row(rec: Dict[str, Any], base: Dict[str, Any]) -> Dict[str, Any]:
    """A candidate's run as a points.csv row: status, its metrics and the deviation."""
    from drake_imp.results.metrics import baseline_metrics
    from drake_imp.studies.sweep import _compare
    row = {"point": 0, "status": rec["status"], "message": rec.get("message", ""),
           **(rec.get("metrics") or {})}
    if rec["status"] == "ok" and base.get("status") == "ok":
        r, b = _compare(rec), _compare(base)
        if r is not None and b is not None:
            row.update(baseline_metrics(r, b))
    return row


def tpe_search(exp, case: str, base_rec, runs: _Runs, dims, rate, limits, trials: int,
               seed: int, progress=None) -> List[Candidate]:
    """Optuna's TPE with constraints (no divergence, the rate limit, the torque limits, no
    reflex): ``trials`` candidates, as many in flight as the engine has workers. Each
    finished trial is appended to ``trials.jsonl``; a resumed search adds them back and asks
    only for the rest."""
    import warnings

    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    s = exp.cases[case]
    override = (exp.raw.get("cases") or {}).get(case) or {}
    journal = runs.out / "trials.jsonl"
    with warnings.catch_warnings():      # multivariate / group: "experimental" since 2.x
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        sampler = optuna.samplers.TPESampler(
            seed=seed, n_startup_trials=min(10, max(trials // 4, 4)), multivariate=True,
            group=True, constant_liar=True)
    study = optuna.create_study(direction="minimize", sampler=sampler)
    candidates: List[Candidate] = []
    if runs.resume and journal.is_file():
        for line in journal.read_text().splitlines():
            rec = json.loads(line)
            cand = Candidate(**rec["candidate"])
            candidates.append(cand)
            study.add_trial(optuna.trial.create_trial(
                params=rec["optuna_params"], value=rec["value"],
                distributions={k: optuna.distributions.json_to_distribution(v)
                               for k, v in rec["distributions"].items()},
                constraints={"constraints": rec["violation"]}))
    elif journal.exists():
        journal.unlink()
    in_flight: Dict[Any, Tuple[Any, Dict[str, Any], str]] = {}
    t0 = time.perf_counter()

    def tell(trial, params, rec) -> None:
        row = _row(rec, base_rec)
        cand = judge(row, rate, limits)
        cand.point, cand.params = trial.number, params
        _judge_for_franka(s, cand)
        violation = _violation(cand, row, rate)
        value = cand.max_dev_m if cand.max_dev_m is not None else 1.0
        trial.set_constraint("constraints", violation)
        study.tell(trial, value)
        candidates.append(cand)
        with journal.open("a") as f:
            f.write(json.dumps({"candidate": dataclasses.asdict(cand), "value": value,
                                "violation": violation, "optuna_params": trial.params,
                                "distributions": {
                                    k: optuna.distributions.distribution_to_json(v)
                                    for k, v in trial.distributions.items()}},
                               default=float) + "\n")
        if progress is not None:
            progress(len(candidates), trials, time.perf_counter() - t0)

    while len(candidates) + len(in_flight) < trials or in_flight:
        while len(candidates) + len(in_flight) < trials and len(in_flight) < runs.engine.workers:
            trial = study.ask()
            params = _suggest(trial, dims, s)
            text = _task_text(exp.raw, override, params, f"{exp.name}_{case}_trial")
            key = _key(text, case)
            rec = runs.done(key)
            if rec is not None:          # the same candidate ran before
                runs.reused += 1
                tell(trial, params, rec)
                continue
            in_flight[runs.submit(text, case, key, stop_rate=rate)] = (trial, params, key)
        if not in_flight:
            continue
        for future in runs.engine.wait_first(list(in_flight)):
            trial, params, key = in_flight.pop(future)
            tell(trial, params, runs.finish(future, key))
    _write_importance(study, runs.out)
    return candidates


def _write_importance(study, out: Path) -> Dict[str, float]:
    """Each parameter's importance to the objective over the feasible trials (Optuna's
    PED-ANOVA: which parameters' values set the best trials apart), as importance.json; {}
    when too few trials are feasible."""
    import optuna
    feasible = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE
                and all(v <= 0 for v in (t.constraints or {}).values())]
    importance: Dict[str, float] = {}
    if len(feasible) >= 4:
        only = optuna.create_study(direction="minimize")
        only.add_trials(feasible)
        try:
            importance = {k: float(v) for k, v in
                          optuna.importance.get_param_importances(
                              only, evaluator=optuna.importance.PedAnovaImportanceEvaluator()
                          ).items()}
        except (ValueError, RuntimeError, ImportError) as e:    # too few distinct values, ...
            importance = {"(not computed)": str(e)}
    atomic_write_text(out / "importance.json", json.dumps(importance, indent=1) + "\n")
    return importance


def tune(scenario: Path, case: str, out: Path, engine, grid: Optional[Dict[str, list]] = None,
         duration: Optional[float] = None, resume: bool = False, progress=None,
         trials: int = 40, seed: int = 0) -> TuneResult:
    """Search (Optuna's TPE, or the exhaustive ``grid``), judge, choose, write (see the
    module docstring). Raises ScenarioError."""
    from drake_imp.studies.figures import plot_tradeoff
    from drake_imp.studies.sweep import _set_path

    exp = load_experiment(scenario, duration=duration)
    if case not in exp.cases:
        raise ScenarioError(f"{exp.path}: no case named {case!r} (cases: "
                            f"{', '.join(exp.cases)})")
    if case == exp.baseline:
        raise ScenarioError(f"{exp.path}: case {case!r} is the baseline the deviation is "
                            f"measured against; tune another case")
    s = exp.cases[case]
    dims = search_space(s)
    if grid is None and not dims or grid is not None and not grid:
        raise ScenarioError(f"{exp.path}: case {case!r} has no DOB, ISMC or driver to tune")
    out.mkdir(parents=True, exist_ok=True)
    from drake_imp.sim.robot import load_model_info
    from drake_imp.sim.schema import robot_description
    n = load_model_info(robot_description(s.robot)).num_velocities
    rate, limits = _constraints(s, n)
    raw = _resolved_raw(exp)
    if duration is not None:
        raw["duration"] = float(duration)
    exp.raw = raw
    runs = _Runs(out, engine, str(Path(exp.path).resolve().parent), resume)
    baseline, base_rec = limited_baseline(exp, runs, rate)
    if grid is None:
        candidates = tpe_search(exp, case, base_rec, runs, dims, rate, limits, trials, seed,
                                progress)
    else:
        candidates, ran, reused = _grid_search(exp, case, baseline, grid, out, engine,
                                               resume, progress, rate, limits)
        runs.ran, runs.reused = runs.ran + ran, runs.reused + reused
    feasible = [c for c in candidates if c.feasible and c.max_dev_m is not None]
    chosen = min(feasible, key=lambda c: c.max_dev_m) if feasible else None
    result = TuneResult(chosen, candidates, f"{case}_tuned", runs.ran, runs.reused,
                        baseline=baseline.case, note=baseline.note)
    _write_candidates(out, candidates, chosen)
    plot_tradeoff(candidates, chosen, None if rate is None else min(rate), out)
    if chosen is not None:
        tuned_raw = copy.deepcopy(raw)
        tuned_raw.setdefault("cases", {})
        tuned = copy.deepcopy((exp.raw.get("cases") or {}).get(case) or {})
        for path, value in chosen.params.items():   # as the search applied them to the case
            _set_path(tuned, path, copy.deepcopy(value))
        tuned_raw["cases"][result.tuned_case] = tuned
        if baseline.case != exp.baseline:
            tuned_raw["cases"][baseline.case] = baseline.override
            tuned_raw["baseline"] = baseline.case
        text = (f"# {exp.name} with one more case, {result.tuned_case}: drake-imp tune's choice "
                f"for {case!r}\n# (max deviation {chosen.max_dev_m * 1e3:.4g} mm from "
                f"{baseline.case!r}; see candidates.csv)\n"
                + (f"# The baseline is {baseline.case!r}: {baseline.note}\n" if baseline.note
                   else "") + yaml.safe_dump(tuned_raw, sort_keys=False))
        atomic_write_text(out / "tuned.yaml", text)
        load_experiment(out / "tuned.yaml")             # run accepts it as it is
    return result


def _grid_search(exp, case, baseline: Baseline, grid, out, engine, resume, progress, rate,
                 limits) -> Tuple[List[Candidate], int, int]:
    """The exhaustive form (``--grid``, ``--param``): every combination, as a study against
    the baseline (the limited one where the limit binds: the study's scenario says so).
    Returns (the candidates, runs run, runs reused)."""
    from drake_imp.studies.sweep import load_study, run_study
    raw = copy.deepcopy(exp.raw)
    if baseline.case != exp.baseline:
        raw.setdefault("cases", {})[baseline.case] = baseline.override
        raw["baseline"] = baseline.case
    scenario_file = out / "scenario.yaml"
    atomic_write_text(scenario_file, yaml.safe_dump(raw, sort_keys=False))
    study_file = out / "study.yaml"
    atomic_write_text(study_file, yaml.safe_dump(
        {"name": f"{exp.name}_{case}_tune", "scenario": str(scenario_file.resolve()),
         "cases": [case], "fixed_baseline": True, "grid": grid}, sort_keys=False))
    study = load_study(study_file)
    run = run_study(study, out, engine, resume=resume, progress=progress)
    s = exp.cases[case]
    candidates = []
    for row in run.rows:
        if row["case"] != case:
            continue
        cand = judge(row, rate, limits)
        cand.params = {k: study.points[cand.point][k] for k in grid}
        _judge_for_franka(s, cand)
        candidates.append(cand)
    return candidates, run.ran, run.reused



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
