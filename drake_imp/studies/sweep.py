"""Studies: parameter sweeps and Monte Carlo over a scenario, run on the engine (Dask).

A study file names a scenario, the cases to run, and a ``grid`` (full factorial) and/or
``random`` draws (seeded) over dotted key paths of the scenario schema. Every (point, case)
is one task; a case is compared with the baseline case of the *same* point. Each finished task
is saved at once (atomically) under ``tasks/<hash>.json``, keyed by a hash of the resolved
scenario, so ``--resume`` runs only what is missing and a changed study reruns only what
changed; identical resolved scenarios run once.
"""
from __future__ import annotations

import copy
import csv
import hashlib
import io
import itertools
import json
import math
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional

import numpy as np
import yaml

from drake_imp.results.files import atomic_write_bytes
from drake_imp.sim.scenario import (
    ScenarioError,
    _merge,
    driver_loop_message,
    driver_loop_verdict,
    load_experiment,
)
from drake_imp.sim.schema import Scenario, schema_fields, takes_mapping

DISTRIBUTIONS = {"uniform": 2, "normal": 2, "loguniform": 2, "choice": None}


class StudyError(ScenarioError):
    """A study file is invalid; the message names the file and the key path."""


@dataclass
class Task:
    point: int
    case: str
    params: Dict[str, Any]           # the values applied to this case (disabled ones left out)
    text: str                        # the resolved single-case scenario, YAML
    key: str                         # its hash
    baseline_key: Optional[str]      # the task this one is compared with (None: is a baseline)
    refused: str = ""                # why the loader refuses it (one line; "": it runs)


@dataclass
class Study:
    name: str
    path: Path
    scenario_path: Path
    cases: List[str]
    baseline: str
    duration: Optional[float]
    grid: Dict[str, List[Any]]
    random: Dict[str, Any]
    points: List[Dict[str, Any]]
    tasks: List[Task]
    notices: List[str] = field(default_factory=list)
    raw: Dict[str, Any] = field(default_factory=dict)


# --------------------------------------------------------------------------- key paths
def check_key_path(path: str) -> None:
    """Raise KeyError(part) if ``path`` (dotted) is not a key path of the scenario schema."""
    tp: Any = Scenario
    parts = path.split(".")
    for i, part in enumerate(parts):
        fields = schema_fields(tp)
        if takes_mapping(tp) and i == len(parts) - 1:
            return                       # {name: value} mappings (mass_scale by link, ...)
        if part not in fields:
            raise KeyError(f"{part!r} (known at {'.'.join(parts[:i]) or 'top level'}: "
                           f"{', '.join(fields) or 'none'})")
        tp = fields[part]


def _disabled_at(s: Scenario, path: str) -> Optional[str]:
    """The part of ``path`` that is disabled (None) in the loaded case, or None."""
    obj: Any = s
    parts = path.split(".")
    for i, part in enumerate(parts[:-1]):
        obj = getattr(obj, part, None) if not isinstance(obj, list) else (
            getattr(obj[0], part, None) if obj else None)
        if obj is None:
            return ".".join(parts[:i + 1])
    return None


def _set_path(data: Dict[str, Any], path: str, value: Any) -> None:
    parts = path.split(".")
    node = data
    for part in parts[:-1]:
        nxt = node.get(part)
        if not isinstance(nxt, dict):
            nxt = {} if nxt is None or not isinstance(nxt, list) else nxt
            if isinstance(nxt, list):            # a one-term disturbance list
                nxt = nxt[0]
            node[part] = nxt
        node = nxt
    node[parts[-1]] = value


# --------------------------------------------------------------------------- draws
def draw_random(spec: Dict[str, Dict[str, List[Any]]], samples: int, seed: int
                ) -> List[Dict[str, Any]]:
    """``samples`` draws of every parameter (sorted by path), reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(samples):
        point = {}
        for path in sorted(spec):
            (kind, args), = spec[path].items()
            if kind == "uniform":
                point[path] = float(rng.uniform(args[0], args[1]))
            elif kind == "normal":
                point[path] = float(rng.normal(args[0], args[1]))
            elif kind == "loguniform":
                point[path] = float(math.exp(rng.uniform(math.log(args[0]),
                                                         math.log(args[1]))))
            else:
                point[path] = args[int(rng.integers(len(args)))]
        out.append(point)
    return out


def _check_distribution(path: str, spec: Any, err) -> None:
    key = f"random.parameters.{path}"
    if not isinstance(spec, dict) or len(spec) != 1:
        err(key, "expected one of {uniform: [lo, hi]}, {normal: [mean, std]}, "
                 "{loguniform: [lo, hi]}, {choice: [...]}")
    (kind, args), = spec.items()
    if kind not in DISTRIBUTIONS:
        err(key, f"unknown distribution {kind!r} (known: {', '.join(DISTRIBUTIONS)})")
    if not isinstance(args, list) or not args:
        err(f"{key}.{kind}", "expected a list of parameters")
    if kind == "choice":
        return
    if len(args) != 2 or not all(isinstance(a, (int, float)) and not isinstance(a, bool)
                                 and math.isfinite(a) for a in args):
        err(f"{key}.{kind}", f"needs 2 finite numbers, got {args}")
    lo, hi = float(args[0]), float(args[1])
    if kind in ("uniform", "loguniform") and not lo < hi:
        err(f"{key}.{kind}", f"needs lo < hi, got {args}")
    if kind == "loguniform" and lo <= 0:
        err(f"{key}.{kind}", f"needs 0 < lo, got {args}")
    if kind == "normal" and hi < 0:
        err(f"{key}.{kind}", f"needs std >= 0, got {args}")


# --------------------------------------------------------------------------- loading
def _refuse_bad_grid_values(tasks: List[Task], grid: Dict[str, List[Any]], label: str,
                            first_refusal: str) -> None:
    """A grid value that the loader refuses wherever it applies is a mistake in the study,
    not a point to report (a typo, a negative time constant): raise StudyError naming it.
    So is a study that would run nothing. A value refused only in some points (a random
    draw out of range, a combination) leaves those points refused."""
    schema_refused = [t for t in tasks if t.refused and not t.refused.startswith(UNSTABLE)]
    for key, values in grid.items():
        for value in values:
            where = [t for t in tasks if key in t.params and t.params[key] == value]
            if where and all(t in schema_refused for t in where):
                raise StudyError(f"{label}: grid.{key}: {value!r} is refused wherever it "
                                 f"applies: {where[0].refused}")
    if all(t.refused for t in tasks):
        raise StudyError(first_refusal if first_refusal else
                         f"{label}: every run is refused at load: {tasks[0].refused}")


def scenario_hash(text: str) -> str:
    from drake_imp import __version__
    return hashlib.sha256((__version__ + "\n" + text).encode()).hexdigest()[:16]


def load_study(path: "str | Path") -> Study:
    """Parse and validate a study file, resolve every (point, case) to a validated scenario;
    raise StudyError (or ScenarioError) before anything runs."""
    path = Path(path)
    label = str(path)

    def err(key: str, msg: str):
        raise StudyError(f"{label}: {key}: {msg}" if key else f"{label}: {msg}")

    try:
        raw = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        err("", "no such file")
    except yaml.YAMLError as e:
        err("", "not valid YAML: " + " ".join(str(e).split()))
    if not isinstance(raw, dict):
        err("", "expected a mapping at the top level")
    known = {"name", "scenario", "cases", "duration", "grid", "random", "fixed_baseline"}
    for k in raw:
        if k not in known:
            err(str(k), f"unknown key (known: {', '.join(sorted(known))})")
    if not isinstance(raw.get("scenario"), str):
        err("scenario", "needs the path of a scenario file (relative to this file)")
    scenario_path = (path.parent / raw["scenario"]).resolve()
    duration = raw.get("duration")
    if duration is not None and not (isinstance(duration, (int, float))
                                     and not isinstance(duration, bool) and duration > 0
                                     and math.isfinite(duration)):
        err("duration", f"must be a positive number of seconds, got {duration!r}")
    try:
        exp = load_experiment(scenario_path, duration=duration)
    except ScenarioError as e:
        err("scenario", str(e))
    cases = raw.get("cases") or list(exp.cases)
    if not isinstance(cases, list) or not all(isinstance(c, str) for c in cases):
        err("cases", "expected a list of case names")
    for c in cases:
        if c not in exp.cases:
            err("cases", f"no case named {c!r} in {scenario_path.name} "
                         f"(cases: {', '.join(exp.cases)})")
    if exp.baseline not in cases:
        cases = [exp.baseline] + cases          # deviations need the baseline
    fixed = raw.get("fixed_baseline", False)    # the grid leaves the baseline as it is
    if not isinstance(fixed, bool):
        err("fixed_baseline", f"expected true or false, got {fixed!r}")
    grid = raw.get("grid") or {}
    if not isinstance(grid, dict):
        err("grid", "expected a mapping of key paths to lists of values")
    for key, values in grid.items():
        try:
            check_key_path(str(key))
        except KeyError as e:
            err(f"grid.{key}", f"not a key path of the scenario schema: {e.args[0]}")
        if not isinstance(values, list) or not values:
            err(f"grid.{key}", "expected a non-empty list of values")
    rnd = raw.get("random") or {}
    if rnd:
        if not isinstance(rnd, dict):
            err("random", "expected {samples, seed, parameters}")
        for k in rnd:
            if k not in ("samples", "seed", "parameters"):
                err(f"random.{k}", "unknown key (known: samples, seed, parameters)")
        samples, seed = rnd.get("samples"), rnd.get("seed", 0)
        if not isinstance(samples, int) or isinstance(samples, bool) or samples < 1:
            err("random.samples", f"must be a positive integer, got {samples!r}")
        if not isinstance(seed, int) or isinstance(seed, bool):
            err("random.seed", f"must be an integer, got {seed!r}")
        params = rnd.get("parameters") or {}
        if not isinstance(params, dict) or not params:
            err("random.parameters", "expected a mapping of key paths to distributions")
        for key, spec in params.items():
            try:
                check_key_path(str(key))
            except KeyError as e:
                err(f"random.parameters.{key}", f"not a key path of the scenario schema: "
                                                f"{e.args[0]}")
            _check_distribution(str(key), spec, err)
    # Points: the grid's full factorial times the random draws.
    grid_points = [dict(zip(grid, combo)) for combo in itertools.product(*grid.values())] \
        if grid else [{}]
    random_points = draw_random(rnd["parameters"], rnd["samples"], rnd.get("seed", 0)) \
        if rnd else [{}]
    points = [{**g, **r} for g in grid_points for r in random_points]
    # Resolve each (point, case) to a validated single-case scenario.
    base = {k: v for k, v in exp.raw.items() if k not in ("cases", "baseline")}
    if duration is not None:
        base["duration"] = float(duration)
    overrides = exp.raw.get("cases") or {}
    tasks: List[Task] = []
    notices: List[str] = []
    unstable: List[str] = []
    first_refusal = ""
    disabled_noted = set()
    for i, point in enumerate(points):
        keys: Dict[str, str] = {}
        for case in cases:
            merged = _merge(base, overrides.get(case) or {})
            applied = {}
            for key, value in point.items():
                if fixed and case == exp.baseline:
                    continue
                off = _disabled_at(exp.cases[case], key)
                if off is not None:
                    if (case, key) not in disabled_noted:
                        notices.append(f"case {case!r} disables {off}: {key} is left "
                                       "unchanged there")
                        disabled_noted.add((case, key))
                    continue
                _set_path(merged, key, copy.deepcopy(value))
                applied[key] = value
            merged["name"] = f"{raw.get('name', path.stem)}_{case}"
            text = yaml.safe_dump(merged, sort_keys=True)
            where = f"{label}: point {i} {point}, case {case!r}"
            refused = ""
            try:
                loaded = load_experiment(text=text, base_dir=scenario_path.parent,
                                         label=where, check_loop=False)
            except ScenarioError as e:              # a value the schema refuses
                refused = str(e)[len(where) + 2:] if str(e).startswith(where) else str(e)
                first_refusal = first_refusal or " ".join(str(e).split())
            else:
                s = next(iter(loaded.cases.values()))
                verdict = driver_loop_verdict(s)
                if verdict is not None and not verdict.stable:
                    unstable.append(f"{i} ({case})")
                    refused = f"{UNSTABLE}: {driver_loop_message(s, verdict)}"
            key = scenario_hash(text + f"\ncase: {case}")
            keys[case] = key
            tasks.append(Task(point=i, case=case, params=applied, text=text, key=key,
                              baseline_key=None, refused=refused))
    _refuse_bad_grid_values(tasks, grid, label, first_refusal)
    if unstable:
        notices.append(f"{len(unstable)} run(s) refused at load: their linear loop is "
                       f"predicted unstable behind the driver (point " + ", ".join(unstable[:12])
                       + (", ..." if len(unstable) > 12 else "") + ")")
    for t in tasks:                                 # compare with the same point's baseline
        if t.case != exp.baseline:
            t.baseline_key = next(b.key for b in tasks
                                  if b.point == t.point and b.case == exp.baseline)
    return Study(name=str(raw.get("name", path.stem)), path=path, scenario_path=scenario_path,
                 cases=cases, baseline=exp.baseline, duration=duration, grid=grid,
                 random=rnd, points=points, tasks=tasks, notices=notices, raw=raw)


# --------------------------------------------------------------------------- one task
#: The signals a case's comparison with its baseline needs (metrics.baseline_metrics).
COMPARE_SIGNALS = ("t", "x", "ft_wrench", "saturated")
#: Statuses of a run that finished (with numbers, or with the reason it has none; refused:
#: the loader refuses the point, which is not run).
FINISHED = ("ok", "diverged", "failed", "refused", "stopped")
#: The reason of a point whose linear loop is predicted unstable behind the driver.
UNSTABLE = "unstable behind the driver"


def run_task(text: str, base_dir: str, case: str, save_signals: bool = False,
             stop_rate: Optional[List[float]] = None) -> Dict[str, Any]:
    """Worker side: build and run one resolved scenario; plain data in and out. Returns
    {status, message, metrics (its own), wall_s, compare (COMPARE_SIGNALS + meta),
    signals?}. Runs are independent; the comparison with the baseline is made afterwards.
    ``stop_rate`` [N m/s per joint]: stop the run (status ``stopped``) once its command's
    rate passes it (the tuner's constraint: such a run is infeasible however it ends)."""
    from drake_imp.results.metrics import case_metrics
    from drake_imp.sim.simulate import SimulationFailed, rate_limit_stop, run_study_case

    try:
        exp = load_experiment(text=text, base_dir=base_dir)
    except ScenarioError as e:          # refused at load: a point, not an error of the engine
        message = " ".join(str(e).split())
        message = message[len("<scenario>: "):] if message.startswith("<scenario>: ") else message
        return {"status": "refused", "message": message, "metrics": {}, "wall_s": 0.0}
    s = next(iter(exp.cases.values()))
    t0 = time.perf_counter()
    try:
        r = run_study_case(s, case, stop=rate_limit_stop(stop_rate) if stop_rate else None)
    except SimulationFailed as e:
        return {"status": e.status, "message": str(e), "metrics": {},
                "wall_s": time.perf_counter() - t0}
    metrics = case_metrics(r)
    out = {"status": "ok", "message": "", "metrics": metrics, "wall_s": r.wall_s,
           "compare": {k: r[k] for k in COMPARE_SIGNALS if k in r},
           "meta": {"task_axes": r.meta.get("task_axes"),
                    "torque_limits": r.meta.get("torque_limits")}}
    if save_signals:
        out["signals"] = {"t": r.t, **r.signals}
    return out


def case_text(exp, case: str, duration: Optional[float] = None) -> str:
    """One case of a loaded experiment as a resolved single-case scenario (YAML)."""
    base = {k: v for k, v in exp.raw.items() if k not in ("cases", "baseline")}
    merged = _merge(base, (exp.raw.get("cases") or {}).get(case) or {})
    if duration is not None:
        merged["duration"] = float(duration)
    return yaml.safe_dump(merged, sort_keys=True)


def run_case_task(text: str, base_dir: str, case: str, implementation: Optional[str] = None):
    """Worker side of ``run --jobs``: ("ok", Result) or ("diverged" | "failed", message);
    ``implementation`` as run_case's (None: the scenario's, else the blocks)."""
    from drake_imp.sim.simulate import SimulationFailed, run_case
    s = next(iter(load_experiment(text=text, base_dir=base_dir).cases.values()))
    try:
        return "ok", run_case(s, case, implementation=implementation)
    except SimulationFailed as e:
        return e.status, str(e)


# --------------------------------------------------------------------------- the study
def _task_file(out: Path, key: str) -> Path:
    return out / "tasks" / f"{key}.json"


def _load_done(out: Path, key: str) -> Optional[Dict[str, Any]]:
    p = _task_file(out, key)
    if not p.exists():
        return None
    rec = json.loads(p.read_text())
    cmp_path = out / "tasks" / f"{key}.compare.npz"
    if cmp_path.exists():
        with np.load(cmp_path) as z:
            rec["compare"] = {k: z[k] for k in z.files}
    return rec


def _plain(value):
    """JSON for numpy scalars and arrays in task records."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(type(value).__name__)


def _save_done(out: Path, key: str, rec: Dict[str, Any], save_signals: bool) -> None:
    compare = rec.pop("compare", None)
    signals = rec.pop("signals", None)
    if compare is not None:
        buf = io.BytesIO()
        np.savez_compressed(buf, **compare)
        atomic_write_bytes(out / "tasks" / f"{key}.compare.npz", buf.getvalue())
    if signals is not None and save_signals:
        buf = io.BytesIO()
        np.savez_compressed(buf, **signals)
        atomic_write_bytes(out / "tasks" / f"{key}.npz", buf.getvalue())
    atomic_write_bytes(_task_file(out, key), (json.dumps(rec, indent=1, default=_plain) + "\n")
                  .encode())
    if compare is not None:
        rec["compare"] = compare


@dataclass
class StudyRun:
    ran: int                          # tasks executed now
    reused: int                       # tasks found done (--resume / identical scenarios)
    failed: int
    rows: List[Dict[str, Any]]
    wall_s: float
    complete: bool

    def summary(self) -> str:
        """What the study's runs came to, one line: ``24 feasible, 16 refused at load:
        unstable behind the driver`` (feasible: finished with no reflex)."""
        return outcome_summary(self.rows)


def infeasible_reason(row: Dict[str, Any]) -> str:
    """Why a points.csv row has no usable result ("" when it has one): the loader's refusal,
    a divergence or failure, the robot's reflex."""
    status = row.get("status", "")
    if status == "refused":
        return "refused at load: " + short_reason(row.get("message", ""))
    if status != "ok":
        return status or "not run"
    if row.get("reflex") not in ("", None):
        reflex = row["reflex"]
        reflex = json.loads(reflex) if isinstance(reflex, str) else reflex
        return f"stopped by the robot: {reflex['name']}"
    return ""


def short_reason(message: str) -> str:
    """A refusal's reason in a few words, for a summary: the instability, or the key path
    the loader names."""
    if UNSTABLE in message:
        return UNSTABLE
    key = message.split(": ", 1)[0]
    return key if key and " " not in key else message[:60]


def outcome_summary(rows: List[Dict[str, Any]]) -> str:
    return count_reasons([infeasible_reason(row) for row in rows])


def count_reasons(reasons: List[str]) -> str:
    """``24 feasible, 16 refused at load: ...`` from one reason per run ("": feasible), the
    commonest first."""
    counts: Dict[str, int] = {}
    for why in reasons:
        if why:
            counts[why] = counts.get(why, 0) + 1
    feasible = sum(1 for why in reasons if not why)
    return ", ".join([f"{feasible} feasible"] + [f"{n} {why}" for why, n in
                                                 sorted(counts.items(), key=lambda kv: -kv[1])])


def run_study(study: Study, out: Path, engine, resume: bool = False,
              save_signals: bool = False,
              progress: Optional[Callable[[int, int, float], None]] = None,
              figures: bool = True) -> StudyRun:
    """Run every task of ``study`` not already done, write points.csv, study.json and the
    figures. Ctrl-C leaves every finished task saved and an INCOMPLETE marker; --resume
    completes it."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "tasks").mkdir(exist_ok=True)
    marker = out / "INCOMPLETE"
    marker.write_text("this study has not finished; run it again with --resume\n")
    (out / "points.csv").unlink(missing_ok=True)
    base_dir = str(study.scenario_path.parent)
    unique: Dict[str, Task] = {}
    for t in study.tasks:
        unique.setdefault(t.key, t)
    done: Dict[str, Dict[str, Any]] = {}
    if resume:
        for key in unique:
            rec = _load_done(out, key)
            if rec is not None and rec.get("status") in FINISHED:
                done[key] = rec
    for key, t in unique.items():
        if t.refused:
            done[key] = {"status": "refused", "message": t.refused, "metrics": {},
                         "wall_s": 0.0}
    reused = sum(1 for t in unique.values() if t.key in done and not t.refused)
    todo = [t for k, t in unique.items() if k not in done]
    total = len(todo)
    t0 = time.perf_counter()
    ran = failed = 0
    futures: Dict[str, Any] = {}
    try:
        for t in todo:
            futures[t.key] = engine.submit(run_task, t.text, base_dir, t.case, save_signals,
                                           key=f"{t.case}-{t.key}")
        key_of = {f"{t.case}-{t.key}": t.key for t in todo}
        for f in engine.as_completed(list(futures.values())):
            key = key_of[f.key]
            try:
                rec = f.result()
            except KeyboardInterrupt:
                raise
            except Exception as e:   # noqa: BLE001 - a lost worker, a failed build, ...
                kind = type(e).__name__
                rec = {"status": "lost" if kind == "KilledWorker" else "error",
                       "message": f"{kind}: {' '.join(str(e).split())[:300]}",
                       "metrics": {}, "wall_s": 0.0}
            if rec["status"] in FINISHED:
                _save_done(out, key, rec, save_signals)
            else:
                failed += 1
            done[key] = rec
            ran += 1
            if progress is not None:
                progress(ran, total, time.perf_counter() - t0)
    except KeyboardInterrupt:
        _write_outputs(study, out, done, complete=False)
        raise
    complete = all(k in done and done[k]["status"] in FINISHED for k in unique)
    rows = _write_outputs(study, out, done, complete, figures)
    if complete:
        marker.unlink(missing_ok=True)
    return StudyRun(ran=ran, reused=reused, failed=failed, rows=rows,
                    wall_s=time.perf_counter() - t0, complete=complete)


def _compare(rec: Dict[str, Any]):
    from drake_imp.results.result import Result
    c = rec.get("compare")
    if c is None:
        return None
    return Result(case="", t=np.asarray(c["t"]),
                  signals={k: np.asarray(v) for k, v in c.items() if k != "t"},
                  meta=rec.get("meta") or {})


def _rows(study: Study, done: Dict[str, Dict[str, Any]]) -> List[Dict[str, Any]]:
    from drake_imp.results.metrics import baseline_metrics
    rows = []
    for t in study.tasks:
        rec = done.get(t.key, {"status": "missing", "message": "not run", "metrics": {},
                               "wall_s": ""})
        row = {"point": t.point, "case": t.case}
        for key in study.points[t.point]:
            value = study.points[t.point][key]
            row[key] = value if key in t.params else ""
        row.update({"status": rec["status"], "wall_s": rec.get("wall_s", ""),
                    "hash": t.key, "message": rec.get("message", "")})
        metrics = dict(rec.get("metrics") or {})
        base = done.get(t.baseline_key) if t.baseline_key else None
        if base is not None and rec.get("status") == "ok" and base.get("status") == "ok":
            r, b = _compare(rec), _compare(base)
            if r is not None and b is not None:
                metrics.update(baseline_metrics(r, b))
        elif t.baseline_key is None and rec.get("status") == "ok":
            r = _compare(rec)
            if r is not None:
                metrics.update(baseline_metrics(r, r))      # as `run` reports the baseline
        for k, v in metrics.items():
            # A mapping (the robot's reflex: name, time, joint, ...) as one JSON cell.
            row[k] = "" if v is None else (json.dumps(v) if isinstance(v, dict) else v)
        row["why"] = infeasible_reason(row)          # "" for a usable result
        rows.append(row)
    return rows


def _write_outputs(study: Study, out: Path, done, complete: bool,
                   figures: bool = True) -> List[Dict[str, Any]]:
    rows = _rows(study, done)
    columns: List[str] = []
    for r in rows:
        for k in r:
            if k not in columns:
                columns.append(k)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, restval="")
    w.writeheader()
    for r in rows:
        w.writerow({k: (json.dumps(v) if isinstance(v, list) else v) for k, v in r.items()})
    atomic_write_bytes(out / "points.csv", buf.getvalue().encode())
    from importlib.metadata import PackageNotFoundError, version

    from drake_imp import __version__

    def ver(name: str) -> str:
        try:
            return version(name)
        except PackageNotFoundError:
            return "not installed"
    info = {"study": study.raw, "study_file": str(study.path),
            "scenario": str(study.scenario_path), "cases": study.cases,
            "baseline": study.baseline, "points": study.points, "complete": complete,
            "notices": study.notices,
            "versions": {"drake_imp": __version__, "drake": ver("drake"),
                         "distributed": ver("distributed"),
                         "python": platform.python_version(), "numpy": np.__version__}}
    atomic_write_bytes(out / "study.json",
                       (json.dumps(info, indent=1, default=str) + "\n").encode())
    if complete and figures:
        from drake_imp.studies.figures import study_figures
        study_figures(study, rows, out)
    return rows
