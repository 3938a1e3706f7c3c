"""Command line: ``drake-imp run SCENARIO.yaml [--out DIR] [--case NAME ...] [--duration T]``."""
from __future__ import annotations

import argparse
import copy
import json
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import yaml

from drake_imp.apps.realtime import DEFAULT_PRIORITY, RealtimeError, realtime
from drake_imp.results.files import TEMP_GLOB, atomic_write_bytes, atomic_write_text, save_npz
from drake_imp.sim.scenario import Experiment, ScenarioError, load_experiment

EXIT_USAGE = 2      # bad input: scenario, arguments
EXIT_FAILED = 1     # the simulation diverged / could not run


class CliError(Exception):
    """A user-facing error: printed as one line, exit status ``code``."""

    def __init__(self, msg: str, code: int = EXIT_USAGE):
        super().__init__(msg)
        self.code = code


# --------------------------------------------------------------------------- helpers
def warn(msg: str) -> None:
    print(f"drake-imp: warning: {msg}", file=sys.stderr, flush=True)


@contextmanager
def optional_output(what: str):
    """A by-product (figures, a replay, a drawing) that must never fail a finished run: an
    error becomes one warning line naming what was skipped, and the run goes on."""
    try:
        yield
    except Exception as e:  # noqa: BLE001 - any failure of an optional tool
        warn(f"{what} skipped ({type(e).__name__}: {' '.join(str(e).split())[:200]})")


class Progress:
    """Simulated time of total and speed, on one refreshed line (a TTY) or a few lines."""

    def __init__(self, label: str, quiet: bool = False, stream=None, unit: str = "runs"):
        self.label, self.quiet, self.unit = label, quiet, unit
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._next_report = 0.25

    def __call__(self, t: float, duration: float, wall: float) -> None:
        if self.quiet:
            return
        frac = t / duration if duration > 0 else 1.0
        speed = t / wall if wall > 0 else float("inf")
        line = (f"  {self.label}: {t:7.2f} / {duration:.2f} s simulated "
                f"({100 * frac:3.0f}%), {speed:5.1f}x real time")
        if self.tty:
            self.stream.write("\r" + line + ("\n" if frac >= 1.0 else ""))
            self.stream.flush()
        elif frac + 1e-9 >= self._next_report:
            self.stream.write(line + "\n")
            self.stream.flush()
            self._next_report += 0.25


def _select_cases(exp: Experiment, cases: Optional[Sequence[str]]) -> List[str]:
    if not cases:
        return list(exp.cases)
    unknown = [c for c in cases if c not in exp.cases]
    if unknown:
        raise CliError(f"{exp.path}: no case named {', '.join(map(repr, unknown))} "
                       f"(cases: {', '.join(exp.cases)})")
    selected = list(dict.fromkeys(cases))
    if exp.baseline not in selected:
        selected.insert(0, exp.baseline)      # deviations need the baseline
    return selected


def _hold_metrics(r, quiet: bool) -> dict:
    """A robot session's ``limit_hold`` (the joint-limit guard's hold; empty without its log),
    and its note unless ``quiet``."""
    if "held" not in r:
        return {}
    from drake_imp.results.metrics import limit_hold_note, limit_hold_report
    line = limit_hold_note(r)
    if line is not None and not quiet:
        print(f"note: {line}", file=sys.stderr)
    return {"limit_hold": limit_hold_report(r)}


def table_columns(metrics: Dict[str, Dict[str, float]]) -> List[Tuple[str, str, float]]:
    """The run table's columns (metric key, title, scale) for these cases' metrics."""
    cols = [("rms_error_m", "rms err [mm]", 1e3), ("max_error_m", "max err [mm]", 1e3),
            ("rms_dev_m", "rms dev [mm]", 1e3), ("max_dev_m", "max dev [mm]", 1e3),
            ("peak_torque_Nm", "peak tau [Nm]", 1.0),
            ("chatter_Nm_per_step", "chatter [Nm/step]", 1.0),
            ("net_chatter_Nm_per_step", "net chatter", 1.0),
            ("dob_rms_error_mps2", "DOB err [m/s2]", 1.0), ("wall_s", "wall [s]", 1.0)]
    if any("clipped_fraction" in mt for mt in metrics.values()):
        cols[4:4] = [("peak_demand_ratio", "demand/limit", 1.0),
                     ("recovery_s", "recovery [s]", 1.0), ("peak_d_hat_mps2", "max|d_hat|", 1.0)]
    if any("force_mean_N" in mt for mt in metrics.values()):
        cols[4:4] = [("force_mean_N", "mean |F| [N]", 1.0), ("max_force_dev_N", "max dF [N]", 1.0),
                     ("max_penetration_m", "max pen. [mm]", 1e3)]
    if any("rate_limited_ticks" in mt for mt in metrics.values()):     # a driver in the loop
        cols[4:4] = [("peak_torque_rate_Nm_per_s", "max dtau/dt [Nm/s]", 1.0),
                     ("rate_limited_fraction", "rate-limited", 1.0)]
    if any("max_dev_rad" in mt for mt in metrics.values()):
        cols[4:4] = [("rms_error_rad", "rms err [mrad]", 1e3),
                     ("max_dev_rad", "max dev [mrad]", 1e3)]
    return cols


def format_table(metrics: Dict[str, Dict[str, float]]) -> str:
    """One line per case, a column per metric (table_columns), titles never touching."""
    cols = table_columns(metrics)
    width = max(len(c) for c in metrics) + 2
    # Each column as wide as its title or a value (%.4g: at most 10 characters), two apart.
    widths = [max(len(h), 10) + 2 for _, h, _ in cols]
    head = "case".ljust(width) + "".join(h.rjust(w) for (_, h, _), w in zip(cols, widths))
    lines = [head, "-" * len(head)]
    for case, mt in metrics.items():
        if mt.get("diverged") or mt.get("failed"):
            word = "DIVERGED" if mt.get("diverged") else "FAILED"
            lines.append(case.ljust(width) + f"  {word}: " + mt["message"])
            continue
        cells = []
        for (key, _, scale), w in zip(cols, widths):
            if key in mt and mt[key] is None:
                cells.append("never".rjust(w))
            else:
                cells.append(f"{mt[key] * scale:{w}.4g}" if key in mt else "-".rjust(w))
        lines.append(case.ljust(width) + "".join(cells))
    return "\n".join(lines)


# --------------------------------------------------------------------------- commands
IMPLEMENTATION_CHOICES = ("fast", "reference", "fused")


def _check_implementation(s, case: str, requested: Optional[str],
                          default: str = "fast") -> str:
    """The controller form a command builds for ``case`` (see choose_implementation);
    a fused form asked for where it does not cover the case is one line, exit 2."""
    from drake_imp.control.fused import choose_implementation
    try:
        return choose_implementation(s.controller, requested, default)
    except ValueError as e:
        raise CliError(f"case {case!r}: {e}") from None


def _run_cases_parallel(exp: Experiment, cases: List[str], args, finished, failed) -> None:
    """The cases of one experiment as tasks on a Dask LocalCluster of ``args.workers`` workers."""
    from drake_imp.studies.engine import DaskEngine
    from drake_imp.studies.sweep import case_text, run_case_task

    base_dir = str(Path(args.scenario).resolve().parent)
    with DaskEngine(args.workers) as engine:
        if not args.quiet:
            print(f"engine: {engine.description}", file=sys.stderr)
        futures = [engine.submit(run_case_task, case_text(exp, c, args.duration), base_dir, c,
                                 args.implementation, key=f"run-{c}") for c in cases]
        by_key = {f"run-{c}": c for c in cases}
        for f in engine.as_completed(futures):
            case = by_key[f.key]
            status, value = f.result()
            if status == "ok":
                finished(case, value)
                if not args.quiet:
                    print(f"  {case}: done", file=sys.stderr)
            else:
                failed(case, value, status)


def cmd_run(args) -> int:
    from drake_imp.results.metrics import case_metrics
    from drake_imp.sim.simulate import SimulationFailed, run_case

    exp = load_experiment(args.scenario, duration=args.duration)
    cases = _select_cases(exp, args.case)
    for case in cases:
        _check_implementation(exp.cases[case], case, args.implementation)
    out = Path(args.out) if args.out else Path("results") / exp.name
    out.mkdir(parents=True, exist_ok=True)
    # A stale metrics.json from an earlier run must not look like this run's result.
    (out / "metrics.json").unlink(missing_ok=True)
    raw = dict(exp.raw)
    if args.duration is not None:
        raw["duration"] = args.duration
    raw["cases"] = {c: (exp.raw.get("cases") or {}).get(c) or {} for c in cases}
    atomic_write_text(out / "scenario.yaml", yaml.safe_dump(raw, sort_keys=False))
    if not args.quiet:
        print(f"{exp.name}: {len(cases)} case(s), {exp.cases[cases[0]].duration:g} s each "
              f"-> {out}/", file=sys.stderr)
    results = {}
    diverged: Dict[str, Tuple[str, str]] = {}      # case -> (status, why)
    meshcat, add_ons = None, []
    if getattr(args, "meshcat", False):
        from drake_imp.apps.replay import MeshcatUnavailable, make_meshcat, visualizer_add_on
        try:                            # one server for the run, cleared per case
            meshcat = make_meshcat(args.meshcat_host, say=warn)
            add_ons.append(visualizer_add_on(meshcat))
        except MeshcatUnavailable as e:
            warn(f"Meshcat could not start ({e}): the 3-D replays (<case>.html) are skipped")
    marker = out / "INCOMPLETE"
    marker.write_text("this run has not finished (interrupted or still running)\n")

    def finished(case: str, r) -> None:
        if not args.quiet and not results and not diverged:
            for notice in r.meta.get("notices", []):
                print(f"note: {notice}", file=sys.stderr)
        save_npz(out / f"{case}.npz", r)
        if meshcat is not None:
            from drake_imp.apps.replay import save_replay
            if not args.quiet:
                print(f"writing the 3-D replay {out}/{case}.html ...", file=sys.stderr,
                      flush=True)
            with optional_output(f"the 3-D replay {case}.html"):
                save_replay(meshcat, r, out / f"{case}.html",
                            exp.cases[case].controller.task_axes)
        results[case] = r

    def failed(case: str, why: str, status: str = "failed") -> None:
        # Keep going with the other cases; this one gets no numbers, only the reason.
        diverged[case] = (status, why)
        print(f"drake-imp: warning: {why}", file=sys.stderr)
        (out / f"{case}.npz").unlink(missing_ok=True)

    try:
        if args.workers > 1 and meshcat is None:
            _run_cases_parallel(exp, cases, args, finished, failed)
        else:
            for case in cases:
                if meshcat is not None:
                    meshcat.Delete()
                    meshcat.DeleteAddedControls()
                try:
                    r = run_case(exp.cases[case], case, progress=Progress(case, args.quiet),
                                 add_ons=add_ons, implementation=args.implementation)
                except SimulationFailed as e:
                    failed(case, str(e), e.status)
                    continue
                finished(case, r)
    except KeyboardInterrupt:
        for tmp in out.glob(TEMP_GLOB):
            tmp.unlink(missing_ok=True)
        marker.write_text("interrupted: this folder is incomplete (no metrics.json). Finished "
                          f"cases: {', '.join(results) or 'none'}. Run the command again.\n")
        raise
    if not results:
        words = {status for status, _ in diverged.values()}
        raise CliError(f"every case {' or '.join(sorted(words))}: "
                       + "; ".join(why for _, why in diverged.values()), EXIT_FAILED)
    results = {c: results[c] for c in cases if c in results}     # the file's case order
    metrics: Dict[str, dict] = {c: case_metrics(r, results.get(exp.baseline))
                                for c, r in results.items()}
    from drake_imp.results.metrics import (
        collision_note,
        limit_hold_note,
        rate_limit_excess,
        reflex_note,
    )
    for r in results.values():
        for line in (reflex_note(r), limit_hold_note(r), rate_limit_excess(r),
                     collision_note(r)):
            if line is not None and not args.quiet:
                print(f"note: {line}", file=sys.stderr)
    for case, (status, why) in diverged.items():
        metrics[case] = {status: True, "message": why}
    metrics = {c: metrics[c] for c in cases}
    first = exp.cases[cases[0]]
    # metrics.json first: whatever an optional tool does next, the numbers are written.
    atomic_write_text(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    figures = []
    if not args.quiet:
        print(f"writing the figures (PNG) to {out}/ ...", file=sys.stderr, flush=True)
    with optional_output("the figures (PNG)"):
        # matplotlib imported here, once the cases have run (0.5 s of the start otherwise)
        from drake_imp.results.figures import make_figures
        figures = make_figures(results, first.controller.task_axes, exp.baseline, out)
    from drake_imp.apps.replay import write_diagram_files
    if not args.quiet:
        print("writing the diagram drawing (diagram.dot, diagram.svg) ...", file=sys.stderr,
              flush=True)
    with optional_output("the diagram drawing (diagram.dot, diagram.svg)"):
        why = write_diagram_files(first, out)
        if why is not None:
            warn(f"diagram.svg skipped ({why}); diagram.dot written")
    marker.unlink(missing_ok=True)
    print(format_table(metrics))
    if not args.quiet:
        print(f"wrote {out}/: metrics.json, {len(results)} .npz, "
              f"{len(figures)} figures", file=sys.stderr)
    if diverged:
        print(f"drake-imp: error: {len(diverged)} case(s) did not finish: " + ", ".join(
            f"{c} ({status})" for c, (status, _) in diverged.items()), file=sys.stderr)
        return EXIT_FAILED
    return 0


class TaskProgress:
    """done/total, rate and ETA of a study, on one refreshed line (TTY) or every ~10 %."""

    def __init__(self, label: str, quiet: bool = False, stream=None, unit: str = "runs"):
        self.label, self.quiet, self.unit = label, quiet, unit
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._next = 0.0

    def __call__(self, done: int, total: int, wall: float) -> None:
        if self.quiet or total == 0:
            return
        rate = done / wall if wall > 0 else 0.0
        eta = (total - done) / rate if rate > 0 else float("inf")
        line = (f"  {self.label}: {done}/{total} {self.unit}, {rate * 60:5.1f} "
                f"{self.unit}/min, ETA {eta:6.0f} s")
        if self.tty:
            self.stream.write("\r" + line + ("\n" if done == total else ""))
            self.stream.flush()
        elif done / total + 1e-9 >= self._next or done == total:
            self.stream.write(line + "\n")
            self.stream.flush()
            self._next = done / total + 0.1


def _study_engine(args):
    """The studies engine of --workers / --scheduler (one line, exit 1, when the scheduler
    cannot be reached)."""
    from drake_imp.studies.engine import make_engine
    try:
        return make_engine(args.workers, args.scheduler)
    except OSError as e:
        raise CliError(f"cannot reach the Dask scheduler {args.scheduler}: {e}",
                       EXIT_FAILED) from None


def cmd_sweep(args) -> int:
    from drake_imp.studies.sweep import load_study, run_study

    if args.workers is not None and args.workers < 1:
        raise CliError(f"--workers must be >= 1, got {args.workers}")
    study = load_study(args.study)
    out = Path(args.out) if args.out else Path("results") / study.name
    unique = len({t.key for t in study.tasks})
    if not args.quiet:
        print(f"{study.name}: {len(study.points)} point(s) x {len(study.cases)} case(s) = "
              f"{len(study.tasks)} runs ({unique} distinct) -> {out}/", file=sys.stderr)
        for notice in study.notices:
            print(f"note: {notice}", file=sys.stderr)
    with _study_engine(args) as engine:
        if not args.quiet:
            print(f"engine: {engine.description}", file=sys.stderr)
        try:
            result = run_study(study, out, engine, resume=args.resume,
                               save_signals=args.save_signals,
                               progress=TaskProgress(study.name, args.quiet))
        except KeyboardInterrupt:
            print(f"drake-imp: interrupted; finished runs are kept in {out}/ "
                  f"(complete it with --resume)", file=sys.stderr)
            return 130
    print(f"{study.name}: ran {result.ran}, reused {result.reused}, failed {result.failed} "
          f"in {result.wall_s:.1f} s -> {out}/points.csv")
    print(f"  {result.summary()}")
    if result.failed:
        from drake_imp.studies.sweep import FINISHED
        lost = [r for r in result.rows if r["status"] not in FINISHED]
        for r in lost:
            print(f"drake-imp: error: point {r['point']} case {r['case']}: {r['status']}: "
                  f"{r['message']}", file=sys.stderr)
        return EXIT_FAILED
    return 0


def cmd_tune(args) -> int:
    from drake_imp.studies.tune import tune

    out = Path(args.out) if args.out else Path("results") / f"{Path(args.scenario).stem}_tune"
    grid = None
    if args.param:
        grid = {}
        for item in args.param:
            key, sep, values = item.partition("=")
            if not sep or not values:
                raise CliError(f"--param {item!r}: expected KEY=[V1, V2, ...] (YAML)")
            try:
                parsed = yaml.safe_load(values)
            except yaml.YAMLError as e:
                raise CliError(f"--param {item!r}: {' '.join(str(e).split())}") from None
            grid[key] = parsed if isinstance(parsed, list) else [parsed]
    if args.trials is not None and args.trials < 1:
        raise CliError(f"--trials must be >= 1, got {args.trials}")
    if args.grid and grid is None:
        from drake_imp.sim.scenario import load_experiment
        from drake_imp.studies.tune import default_search
        exp = load_experiment(args.scenario, duration=args.duration)
        if args.case in exp.cases:
            grid = default_search(exp.cases[args.case])
    with _study_engine(args) as engine:
        if not args.quiet:
            how = "an exhaustive grid" if grid is not None else \
                f"Optuna's TPE, {args.trials or 40} trials"
            print(f"tune: {args.scenario} case {args.case}, {how} -> {out}/ "
                  f"({engine.description})", file=sys.stderr)
        try:
            result = tune(Path(args.scenario), args.case, out, engine, grid=grid,
                          duration=args.duration, resume=args.resume,
                          progress=TaskProgress("tune", args.quiet,
                                                unit="runs" if grid is not None else "trials"),
                          trials=args.trials or 40, seed=args.seed)
        except KeyboardInterrupt:
            print(f"drake-imp: interrupted; finished trials are kept in {out}/ (go on with "
                  f"--resume)", file=sys.stderr)
            return 130
    if result.note and not args.quiet:
        print(f"note: {result.note}", file=sys.stderr)
    print(f"tune: {len(result.candidates)} candidates ({result.ran} run, {result.reused} "
          f"reused): {result.summary()}")
    if result.chosen is None:
        print("drake-imp: error: no candidate meets the constraints (see candidates.csv)",
              file=sys.stderr)
        return EXIT_FAILED
    c = result.chosen
    print(f"  chosen: point {c.point}: {json.dumps(c.params)}")
    importance = out / "importance.json"
    if grid is None and importance.is_file():
        ranked = json.loads(importance.read_text())
        if ranked and all(isinstance(v, float) for v in ranked.values()):
            print("  importance: " + ", ".join(f"{k} {v:.2f}" for k, v in list(
                ranked.items())[:3]))
    print(f"  max deviation {c.max_dev_m * 1e3:.4g} mm, max torque rate {c.peak_rate:.4g} "
          f"N m/s -> {out}/tuned.yaml (case {result.tuned_case})")
    return 0


def cmd_live(args) -> int:
    from drake_imp.apps.live import run_live

    exp, case = _one_case(args)
    s = exp.cases[case]
    if s.controller.dob is None or s.controller.ismc is None:
        raise CliError(f"{exp.path}: case {case!r}: a live session needs a case with both "
                       "controller.dob and controller.ismc (the panel switches them off)")
    out = Path(args.out) if args.out else Path("results") / f"{exp.name}_live"
    from drake_imp.apps.replay import MeshcatUnavailable, make_meshcat
    try:
        meshcat = make_meshcat(args.meshcat_host, say=warn)
    except MeshcatUnavailable as e:
        raise CliError(f"a live session needs Meshcat, which could not start: {e}",
                       EXIT_FAILED) from None
    run_live(s, case, out, duration=args.duration, quiet=args.quiet, meshcat=meshcat,
             optional=optional_output,
             implementation=_check_implementation(s, case, args.implementation))
    return 0


def cmd_dmax_study(args) -> int:
    from drake_imp.studies.dmax import dmax_study

    exp = load_experiment(args.scenario, duration=args.duration)
    case = args.case or ("proposed" if "proposed" in exp.cases else None)
    if case not in exp.cases:
        raise CliError(f"{exp.path}: no case named {case!r} (cases: {', '.join(exp.cases)}); "
                       "pick one with --case")
    if not (np.isfinite(args.threshold) and args.threshold > 0):
        raise CliError(f"--threshold must be a positive number of metres, got {args.threshold}")
    log = None if args.quiet else (lambda msg: print(msg, file=sys.stderr))
    phi = None if args.keep_boundary_layer else 1.0
    if exp.cases[case].controller.dob is None:
        raise CliError(f"{exp.path}: case {case!r}: the d_max study needs a case with a DOB "
                       "(controller.dob)")
    try:
        if args.workers > 1:
            from drake_imp.studies.dmax import dmax_study_parallel
            from drake_imp.studies.engine import DaskEngine
            from drake_imp.studies.sweep import case_text
            with DaskEngine(args.workers) as engine:
                if log:
                    log(f"engine: {engine.description} (the two searches in parallel)")
                study = dmax_study_parallel(
                    case_text(exp, case, args.duration),
                    case_text(exp, exp.baseline, args.duration),
                    str(Path(args.scenario).resolve().parent), args.threshold, engine,
                    boundary_layer_periods=phi)
        else:
            study = dmax_study(exp.cases[case], exp.cases[exp.baseline], args.threshold,
                               log=log, boundary_layer_periods=phi)
    except ValueError as e:
        raise CliError(f"{exp.path}: case {case!r}: {e}") from None
    except RuntimeError as e:
        raise CliError(str(e), EXIT_FAILED) from None
    duration = exp.cases[case].duration
    print(f"d_max study: {exp.name}/{case} vs {exp.baseline}, {duration:g} s, max deviation "
          f"< {args.threshold * 1e3:g} mm")
    print(f"  smallest d_max without DOB: {study.without_dob.d_max:10.3f} m/s^2 "
          f"(max dev {study.without_dob.max_dev_m * 1e3:.4f} mm)")
    print(f"  smallest d_max with DOB:    {study.with_dob.d_max:10.3f} m/s^2 "
          f"(max dev {study.with_dob.max_dev_m * 1e3:.4f} mm)")
    print(f"  reduction by the DOB:       {100 * study.reduction:9.1f} %  (paper: about 70 %)")
    if args.json:
        atomic_write_text(Path(args.json), json.dumps({
            "scenario": str(exp.path), "case": case, "duration_s": duration,
            "threshold_m": args.threshold, "d_max_without_dob": study.without_dob.d_max,
            "d_max_with_dob": study.with_dob.d_max, "reduction": study.reduction,
            "evaluations": {"with_dob": study.with_dob.evaluations,
                            "without_dob": study.without_dob.evaluations}}, indent=2) + "\n")
    return 0


def _given(exp, case: str, *path: str) -> bool:
    """Whether the file gives the key ``path`` for ``case`` (its base or the case)."""
    from drake_imp.sim.scenario import _merge
    raw = exp.raw
    node = _merge({k: v for k, v in raw.items() if k not in ("cases", "baseline")},
                  (raw.get("cases") or {}).get(case) or {})
    for key in path:
        if not isinstance(node, dict) or key not in node:
            return False
        node = node[key]
    return True


def _with_override(exp, case: str, override: dict):
    """(the experiment, its case) loaded again with ``override`` merged into the case (every
    check of a load runs again: the driver's stability check among them)."""
    from drake_imp.sim.scenario import _merge
    raw = copy.deepcopy(exp.raw)
    if raw.get("cases"):
        raw["cases"][case] = _merge(raw["cases"].get(case) or {}, override)
    else:
        raw = _merge(raw, override)
    base = Path(exp.path).parent if exp.path else Path.cwd()
    again = load_experiment(text=yaml.safe_dump(raw, sort_keys=False), base_dir=base,
                            label=str(exp.path))
    again.path = exp.path
    return again, again.cases[case if raw.get("cases") else next(iter(again.cases))]


def _robot_case(args):
    """The case for a robot interface command, with the robot's own gravity compensation
    (on for the Panda and IIWA drivers unless --no-robot-gravity)."""
    from drake_imp.apps.robot_io import DEFAULT_URL
    exp, case = _one_case(args)
    s = exp.cases[case]
    if args.duration is not None:
        s.duration = args.duration
    s.controller.robot_compensates_gravity = not args.no_robot_gravity
    return exp, case, s, args.lcm or DEFAULT_URL


@contextmanager
def _scheduling(args):
    """The real-time scheduling of --realtime / --rt-priority / --cpu, yielding its
    description (one line and exit status 2 when the system refuses it)."""
    try:
        with realtime(args.rt_priority if args.realtime else None, args.cpu) as how:
            yield how
    except RealtimeError as e:
        raise CliError(str(e)) from None


def _write_session(out: Path, result, metrics: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    save_npz(out / f"{result.case}.npz", result)
    atomic_write_text(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")


def cmd_station(args) -> int:
    from drake_imp.apps.lcm_transport import open_lcm
    from drake_imp.apps.robot_io import ProtocolError, RobotStation, RobotStopped
    exp, case, s, url = _robot_case(args)
    say = (lambda msg: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr))
    try:
        station = RobotStation(s, args.driver, open_lcm(url, warn), say=say,
                               status_channel=args.status_channel,
                               command_channel=args.command_channel)
    except ProtocolError as e:
        raise CliError(str(e)) from None
    code, how = 0, None          # how: the scheduling granted
    try:
        with _scheduling(args) as how:
            say(f"station: {exp.name}/{case} as a {args.driver} robot on {url} "
                f"({station.status_channel} / {station.command_channel}), "
                f"{'lockstep' if args.lockstep else 'real time'}, {s.duration:g} s, {how}")
            station.run(s.duration, lockstep=args.lockstep, timeout=args.lockstep_timeout)
    except ProtocolError as e:
        print(f"drake-imp: error: {e}", file=sys.stderr)
        code = EXIT_USAGE
    except RobotStopped as e:
        print(f"drake-imp: stopped: {e}", file=sys.stderr)
        code = EXIT_FAILED
    except KeyboardInterrupt:
        code = 130
    r = station.result()
    modes = r["station_mode"][:, 0] if len(r.t) else np.zeros(0)
    out = Path(args.out) if args.out else Path("results") / f"{exp.name}_station"
    _write_session(out, r, {"steps": int(len(r.t)), "held_steps": int((modes == 1).sum()),
                            "damped_steps": int((modes == 2).sum()),
                            "stalls": station.slips, "stalled_s": station.slipped,
                            "reflex": station.reflex,
                            "bad_packets": station.bad.count, "scheduling": how})
    return code


def cmd_control(args) -> int:
    if args.driver == "franka":
        return cmd_control_franka(args)
    from drake_imp.apps.lcm_transport import open_lcm
    from drake_imp.apps.robot_io import ProtocolError, RobotControl, RobotStopped, latency_metrics
    franka_only = [flag for flag, on in (("--served-model", args.served_model),
                                         ("--identify", args.identify),
                                         ("--late", args.late),
                                         ("--no-limit-guard", args.no_limit_guard)) if on]
    if franka_only:
        raise CliError(f"{', '.join(franka_only)}: only with --driver franka")
    exp, case, s, url = _robot_case(args)
    if args.stop_on_collision and s.controller.collision is None:
        raise CliError(f"--stop-on-collision: case {case!r} has no collision monitor (give "
                       f"controller.collision)")
    try:
        control = RobotControl(s, args.driver, open_lcm(url, warn),
                               max_start_error=args.max_start_error,
                               status_channel=args.status_channel,
                               command_channel=args.command_channel,
                               stop_on_collision=args.stop_on_collision,
                               implementation=args.implementation)
    except (ProtocolError, ValueError) as e:
        raise CliError(str(e)) from None
    code, how = 0, None          # how: the scheduling granted
    try:
        with _scheduling(args) as how:
            if not args.quiet:
                print(f"control: {exp.name}/{case} on {url} ({control.status_channel} -> "
                      f"{control.command_channel}), {how}", file=sys.stderr)
            control.run(args.duration, lockstep=args.lockstep)
    except ProtocolError as e:
        print(f"drake-imp: error: {e}", file=sys.stderr)
        code = EXIT_USAGE
    except RobotStopped as e:
        print(f"drake-imp: stopped: {e}", file=sys.stderr)
        code = EXIT_FAILED
    except KeyboardInterrupt:
        control.send(0, np.zeros(control.n))          # the last command is zero torque
        code = 130
    r = control.result()
    out = Path(args.out) if args.out else Path("results") / f"{exp.name}_control"
    _write_session(out, r, {**latency_metrics(r), "bad_packets": control.bad.count,
                            "scheduling": how, "collisions": control.collisions,
                            **_hold_metrics(r, args.quiet)})
    if len(r.t) > 1:        # the usual figures of what the robot did (no ground truth)
        from drake_imp.results.figures import make_figures
        from drake_imp.results.result import Result
        seen = Result(case, r.t, {k: r[k] for k in ("x", "xd", "q", "v", "tau")}, meta=r.meta)
        with optional_output("the session's figures (PNG)"):
            make_figures({case: seen}, s.controller.task_axes, case, out)
    return code


def cmd_control_franka(args) -> int:
    """``control --driver franka --host HOST``: the case on a Franka through libfranka."""
    from drake_imp.apps import franka_io as fio
    from drake_imp.apps.robot_io import ProtocolError, RobotStopped, latency_metrics
    if not args.host:
        raise CliError("--driver franka needs --host (the robot's or an FCI emulator's "
                       "address)")
    if args.lcm or args.status_channel or args.command_channel or args.lockstep:
        raise CliError("--driver franka talks to the robot through libfranka: --lcm, "
                       "--status-channel, --command-channel and --lockstep do not apply")
    try:
        late = fio.LateAnswers.parse(args.late) if args.late else None
    except ValueError as e:
        raise CliError(str(e)) from None
    exp, case, s, _ = _robot_case(args)
    if args.no_robot_gravity:
        raise CliError("--no-robot-gravity: a Franka in torque mode always adds its own "
                       "gravity compensation")
    override, said = fio.franka_defaults(s, _given(exp, case, "controller", "driver_model",
                                                   "measured"))
    if override:                    # the Franka's command path, where the case has none
        exp, s = _with_override(exp, case, override)
        if args.duration is not None:
            s.duration = args.duration
        s.controller.robot_compensates_gravity = True
        print(f"control: a Franka's defaults, where the case gives none: {'; '.join(said)}",
              file=sys.stderr)
    refused = fio.refuse_for_franka(s)
    if refused:
        raise CliError(f"{exp.path}: case {case!r}: {refused}")
    if s.controller.limits is None and not args.no_limit_guard:
        from drake_imp.control.config import LimitsConfig
        s.controller.limits = LimitsConfig()
        print("control: the joint-limit guard is on (controller.limits, a Franka's default: "
              "the robot stops a motion at its limits; --no-limit-guard leaves it off)",
              file=sys.stderr)
    try:
        fio.import_franky()
        robot = fio.connect(args.host)
        served = robot.model_urdf
    except fio.FrankaUnavailable as e:
        raise CliError(str(e)) from None
    except Exception as e:  # noqa: BLE001 - libfranka's errors on the model query
        raise CliError(f"the robot at {args.host} did not serve its model: "
                       f"{' '.join(str(e).split())}") from None
    out = Path(args.out) if args.out else Path("results") / f"{exp.name}_control"
    if args.served_model:            # the robot's own model; the scenario keeps the rest
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "served.urdf", served)
        s.robot.urdf = str((out / "served.urdf").resolve())
    urdf = Path(str(s.robot.urdf))
    if urdf.is_file() and not args.served_model:
        differ = fio.compare_models(served, Path(urdf).read_text())
        if differ:
            print(f"control: the scenario's URDF disagrees with the one the robot serves: "
                  f"{'; '.join(differ[:4])}{' ...' if len(differ) > 4 else ''}",
                  file=sys.stderr)
    try:
        control = fio.FrankaControl.for_robot(
            s, robot, stop_on_collision=args.stop_on_collision,
            implementation=args.implementation,
            excitation=IDENTIFY_EXCITATION if args.identify else 0.0, late=late)
    except (ProtocolError, ValueError) as e:
        raise CliError(str(e)) from None
    code, how, stop = 0, None, None
    try:
        with _scheduling(args) as how:
            if not args.quiet:
                print(f"control: {exp.name}/{case} on the Franka at {args.host} (libfranka, "
                      f"cutoff {control.path.cutoff_frequency:g} Hz, max_delta_tau "
                      f"{control.path.max_delta_tau:g} N m), {how}", file=sys.stderr)
            control.run(1.0 if args.identify and args.duration is None else args.duration)
    except ProtocolError as e:
        print(f"drake-imp: error: {e}", file=sys.stderr)
        code = EXIT_USAGE
    except fio.FrankaStopped as e:
        print(f"drake-imp: stopped: {e}", file=sys.stderr)
        code, stop = EXIT_FAILED, {"message": str(e), "errors": e.errors, "t": e.t}
    except RobotStopped as e:
        print(f"drake-imp: stopped: {e}", file=sys.stderr)
        code, stop = EXIT_FAILED, {"message": str(e), "errors": []}
    except KeyboardInterrupt:
        code = 130
    r = control.result()
    metrics = {**latency_metrics(r), **fio.session_metrics(r, control.T),
               "stopped": stop, "scheduling": how, "collisions": control.collisions,
               **_hold_metrics(r, args.quiet)}
    _write_session(out, r, metrics)
    if not args.quiet and len(r.t):
        print(f"control: {len(r.t)} cycles, max error after 1 s "
              f"{_mm(metrics['max_error_after_1s_m'])}, max command rate "
              f"{metrics['max_command_rate']:.4g} N m/s, command success rate >= "
              f"{metrics['min_success_rate']:.3g}, compute p50 / p99 "
              f"{metrics['latency_p50_s'] * 1e3:.2f} / {metrics['latency_p99_s'] * 1e3:.2f} ms; "
              f"wrote {out}/", file=sys.stderr)
    found = metrics["identified_path"]
    if args.identify and found is not None:
        print(f"identified: tau_J_d lags the command by {found['delay']} cycles (on "
              f"{found['share']:.0%} of them) through a {found['cutoff_hz']:.4g} Hz low-pass "
              f"(rms residual {found['rms_residual']:.2g} of a {found['rms_change']:.2g} N m "
              f"change a cycle); in the scenario: "
              f"robot.driver: {{command_delay: {found['command_delay']}, torque_filter_hz: "
              f"{found['cutoff_hz']:.4g}}}", file=sys.stderr)
    if len(r.t) > 1:
        from drake_imp.results.figures import make_figures
        from drake_imp.results.result import Result
        seen = Result(case, r.t, {k: r[k] for k in ("x", "xd", "q", "v", "tau")}, meta=r.meta)
        with optional_output("the session's figures (PNG)"):
            make_figures({case: seen}, s.controller.task_axes, case, out)
    return code


def cmd_identify(args) -> int:
    """``identify LOG.npz``: the command path of a Franka session's log (control.npz)."""
    from drake_imp.apps.franka_io import identify_command_path
    path = Path(args.log)
    try:
        data = np.load(path)
    except (OSError, ValueError) as e:
        raise CliError(f"{path}: not a session log ({' '.join(str(e).split())[:120]})"
                       ) from None
    sent = "tau_sent" if "tau_sent" in data else "tau"
    missing = [k for k in (sent, "tau_J_d") if k not in data]
    if missing:
        raise CliError(f"{path}: no {', '.join(missing)} in it (a log of drake-imp control "
                       f"--driver franka has them)")
    if not args.period > 0:
        raise CliError(f"--period: must be positive, got {args.period:g}")
    u, y = data[sent], data["tau_J_d"]
    if len(u) < 50 or u.shape != y.shape or not (np.isfinite(u).all() and
                                                  np.isfinite(y).all()):
        raise CliError(f"{path}: {sent} and tau_J_d must be finite, of one shape, with at "
                       f"least 50 ticks (got {u.shape} and {y.shape})")
    found = identify_command_path(u, y, args.period,
                                  max_delta_tau=args.max_delta_tau or None)
    print(json.dumps(found, indent=2))
    print(f"identified: tau_J_d lags the command by {found['delay']} cycles (on "
          f"{found['share']:.0%} of them) through a {found['cutoff_hz']:.4g} Hz low-pass; in "
          f"the scenario: robot.driver: {{command_delay: {found['command_delay']}, "
          f"torque_filter_hz: {found['cutoff_hz']:.4g}}}", file=sys.stderr)
    return 0


#: --identify: the dither added to the command [N m] (each joint's sign every 10 cycles).
IDENTIFY_EXCITATION = 0.5


def _mm(x) -> str:
    return "-" if x is None else f"{x * 1e3:.3g} mm"


def _one_case(args):
    exp = load_experiment(args.scenario)
    case = args.case or exp.baseline
    if case not in exp.cases:
        raise CliError(f"{exp.path}: no case named {case!r} (cases: {', '.join(exp.cases)})")
    return exp, case


def cmd_graph(args) -> int:
    from drake_imp.apps.replay import GraphvizFailed, GraphvizMissing, diagram_dot, render_dot

    exp, case = _one_case(args)
    out = Path(args.output or f"{exp.name}_{case}.svg")
    fmt = out.suffix.lstrip(".").lower()
    if fmt not in ("svg", "png", "dot"):
        raise CliError(f"-o {out}: the file must end in .svg, .png or .dot")
    chosen = _check_implementation(exp.cases[case], case, args.implementation)
    text = diagram_dot(exp.cases[case], max_depth=args.depth, implementation=chosen)
    try:
        data = text.encode() if fmt == "dot" else render_dot(text, fmt)
    except (GraphvizMissing, GraphvizFailed) as e:
        raise CliError(str(e), EXIT_FAILED) from None
    atomic_write_bytes(out, data)
    print(f"wrote {out} (diagram of {exp.name}/{case}" + (
        "; the fused controller is one system: the default --implementation draws the "
        "paper's blocks)" if chosen == "fused" else ")"))
    return 0


def cmd_inspect(args) -> int:
    from drake_imp.apps.inspection import describe_diagram, format_description
    from drake_imp.sim.diagram import build_diagram

    if args.collision_thresholds:
        return _collision_thresholds(args)
    if args.case and len(args.case) > 1:
        raise CliError("inspect: one --case (several only with --collision-thresholds)")
    args.case = args.case[0] if args.case else None
    exp, case = _one_case(args)
    loop = build_diagram(exp.cases[case])
    periods = {sig.logger.get_name(): exp.cases[case].controller.period
               for sig in loop.signals.values()}
    desc = describe_diagram(loop.diagram, periods)
    print(json.dumps(desc, indent=2) if args.json else format_description(desc))
    return 0


def _collision_thresholds(args) -> int:
    """inspect --collision-thresholds: run the case(s) detect-only and propose thresholds."""
    import dataclasses

    from drake_imp.sim.simulate import SimulationFailed, run_case
    from drake_imp.studies.thresholds import propose_thresholds
    exp = load_experiment(args.scenario, duration=args.duration)
    names = args.case or [exp.baseline]
    for name in names:
        if name not in exp.cases:
            raise CliError(f"{exp.path}: no case named {name!r} (cases: "
                           f"{', '.join(exp.cases)})")
    try:
        proposal = propose_thresholds({c: exp.cases[c] for c in names}, args.margin,
                                      args.floor,
                                      run=lambda s, c: run_case(s, c, progress=Progress(
                                          c, args.quiet)))
    except ValueError as e:
        raise CliError(f"inspect --collision-thresholds: {e}") from None
    except SimulationFailed as e:
        raise CliError(str(e), EXIT_FAILED) from None
    for note in proposal.notes:
        print(f"note: {note}", file=sys.stderr)
    if args.json:
        print(json.dumps(dataclasses.asdict(proposal), indent=2))
        return 0
    print(f"largest fast residual |e| per joint over {', '.join(names)} "
          f"({exp.cases[names[0]].duration:g} s), threshold = max({proposal.margin:g} x "
          f"that, {proposal.floor:g} N m):")
    for j, e, t in zip(proposal.joints, proposal.peak, proposal.thresholds):
        print(f"  {j:>24}  {e:10.4g} N m  ->  {t:.3g} N m")
    print(proposal.yaml())
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="drake-imp", description=(
        "Robust task-space impedance control (ISMC + DOB) on Drake: run scenario files."))
    from drake_imp import __version__
    p.add_argument("--version", action="version", version=f"drake-imp {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="simulate every case of a scenario file")
    r.add_argument("scenario", help="experiment YAML (see scenarios/)")
    r.add_argument("--out", help="results folder (default results/<name>/)")
    r.add_argument("--case", action="append", help="run only this case (repeatable); the "
                   "baseline case is always added")
    r.add_argument("--duration", type=float, help="override every case's duration [s]")
    r.add_argument("--meshcat", action="store_true", help="record a 3-D replay <case>.html")
    r.add_argument("--meshcat-host", default="localhost", help="where Meshcat listens "
                   "(default localhost; '*' opens it to the network, e.g. in a container)")
    r.add_argument("--workers", "--jobs", dest="workers", type=int, default=1,
                   help="run the cases in parallel on a local Dask cluster of this many "
                   "worker processes (default 1: serial, in-process)")
    r.add_argument("--quiet", action="store_true", help="no progress output and no notes "
                   "(the table and errors stay; a reflex or a collision is in metrics.json)")
    r.add_argument("--implementation", choices=IMPLEMENTATION_CHOICES,
                   help="the controller's form: fast (the block diagram, C++ primitives "
                   "where they can be), reference (all-Python blocks) or fused (one "
                   "LeafSystem, the same controller). Default: the "
                   "scenario's controller.implementation, else fast")
    r.set_defaults(func=cmd_run)
    g = sub.add_parser("graph", help="draw the closed-loop Diagram with graphviz")
    g.add_argument("scenario")
    g.add_argument("--case", help="case to draw (default: the baseline)")
    g.add_argument("-o", "--output", help="FILE.svg, FILE.png or FILE.dot")
    g.add_argument("--depth", type=int, default=2, help="levels of nested diagrams to expand "
                   "(default 2: the controller with its blocks inside)")
    g.add_argument("--implementation", choices=IMPLEMENTATION_CHOICES,
                   help="the controller's form to draw (default: the scenario's "
                   "controller.implementation, else fast: the paper's blocks; fused: the "
                   "one system)")
    g.set_defaults(func=cmd_graph)
    i = sub.add_parser("inspect", help="list systems, ports, state, events and connections")
    i.add_argument("scenario")
    i.add_argument("--case", action="append", help="case to inspect (default: the "
                   "baseline); with --collision-thresholds repeatable")
    i.add_argument("--json", action="store_true", help="machine-readable output")
    i.add_argument("--collision-thresholds", action="store_true", help="run the case(s) "
                   "with the collision monitor detecting only and propose per-joint "
                   "thresholds from the largest residual (give disturbance-only cases)")
    i.add_argument("--margin", type=float, default=2.0, help="threshold = margin x the "
                   "largest residual (default 2)")
    i.add_argument("--floor", type=float, default=1.0, help="smallest threshold [N m] "
                   "(default 1)")
    i.add_argument("--duration", type=float, help="override the duration [s]")
    i.add_argument("--quiet", action="store_true", help="no progress output")
    i.set_defaults(func=cmd_inspect)
    d = sub.add_parser("dmax-study", help="bisect the smallest ISMC gain with and without "
                       "the DOB")
    d.add_argument("scenario")
    d.add_argument("--case", help="case with DOB + ISMC (default: proposed)")
    d.add_argument("--threshold", type=float, default=0.01,
                   help="max deviation from the baseline case [m] (default 0.01)")
    d.add_argument("--duration", type=float, help="override the duration [s]")
    d.add_argument("--keep-boundary-layer", action="store_true", help="use the case's own "
                   "boundary layer instead of phi = d_max * period")
    d.add_argument("--json", help="also write the study to this JSON file")
    d.add_argument("--workers", type=int, default=1, help="> 1: run the searches with and "
                   "without the DOB in parallel on a local Dask cluster")
    d.add_argument("--quiet", action="store_true")
    d.set_defaults(func=cmd_dmax_study)
    idf = sub.add_parser("identify", help="the command path (delay, low-pass) of a Franka "
                         "session's log: which explain its tau_J_d from what was sent")
    idf.add_argument("log", help="a control.npz written by drake-imp control --driver franka")
    idf.add_argument("--max-delta-tau", type=float, default=1.0, help="franky's step limit "
                     "the session ran with [N m a cycle] (default 1.0; 0: none)")
    idf.add_argument("--period", type=float, default=0.001, help="the cycle [s]")
    idf.set_defaults(func=cmd_identify)
    for name, help_text in (("station", "run the scenario's plant as a robot behind Drake's "
                             "Panda / IIWA driver messages over LCM"),
                            ("control", "run the scenario's controller against a robot over "
                             "LCM (Drake's Panda / IIWA driver messages)")):
        rb = sub.add_parser(name, help=help_text)
        rb.add_argument("scenario")
        rb.add_argument("--case", help="case to run (default: the baseline)")
        rb.add_argument("--lcm", help="LCM URL (default Drake's, UDP multicast with ttl=0: "
                        "packets stay on this host; memq:// in one process)")
        rb.add_argument("--driver", choices=("panda", "iiwa") + (("franka",) if name ==
                        "control" else ()), default="panda", help="the robot's messages "
                        "(panda, iiwa: Drake's LCM drivers)" + ("; franka: libfranka through "
                        "franky-control, with --host" if name == "control" else ""))
        rb.add_argument("--duration", type=float, help="robot time to run [s] (default: the "
                        "scenario's for the station, until stopped for the control)")
        rb.add_argument("--status-channel", help="rename the status channel")
        rb.add_argument("--command-channel", help="rename the command channel")
        rb.add_argument("--no-robot-gravity", action="store_true", help="the robot does not "
                        "add its own gravity compensation (the command is the whole torque)")
        rb.add_argument("--out", help="where the session is written")
        rb.add_argument("--quiet", action="store_true")
        rb.add_argument("--lockstep", action="store_true", help="station: one plant step "
                        "per received command (deterministic); control: the robot is a "
                        "lockstep station (a status is missed after 1 s, not 2 periods)")
        rb.add_argument("--realtime", action="store_true", help="SCHED_FIFO scheduling "
                        "(--rt-priority) with memory locked, as a robot's control loop wants "
                        "(Linux; needs root, CAP_SYS_NICE or an rtprio limit)")
        rb.add_argument("--rt-priority", type=int, default=DEFAULT_PRIORITY,
                        help=f"SCHED_FIFO priority with --realtime (default {DEFAULT_PRIORITY})")
        rb.add_argument("--cpu", type=int, help="run the loop on this CPU only (give the "
                        "station and the control one each)")
        if name == "station":
            rb.add_argument("--lockstep-timeout", type=float, default=1.0, help="lockstep: "
                            "wall seconds to wait for a command before stepping without")
            rb.set_defaults(func=cmd_station)
        else:
            rb.add_argument("--max-start-error", type=float, default=0.1, help="refuse to "
                            "start if the robot is farther than this from q0 [rad]")
            rb.add_argument("--implementation", choices=IMPLEMENTATION_CHOICES,
                            help="the controller's form (default: the scenario's "
                            "controller.implementation, else fused where it covers the "
                            "case, the fastest: one Python callback per tick)")
            rb.add_argument("--host", help="--driver franka: the robot's (or an FCI "
                            "emulator's) address")
            rb.add_argument("--no-limit-guard", action="store_true", help="--driver franka: "
                            "leave controller.limits off when the scenario does not set it "
                            "(on a Franka the joint-limit guard is on by default)")
            rb.add_argument("--served-model", action="store_true", help="--driver franka: "
                            "the controller's model is the URDF the robot serves (written as "
                            "served.urdf in --out) instead of the scenario's")
            rb.add_argument("--identify", action="store_true", help="--driver franka: add a "
                            f"small dither (+-{IDENTIFY_EXCITATION:g} N m) to the command and "
                            "say which delay and low-pass explain the robot's tau_J_d, as "
                            "robot.driver keys (default --duration 1)")
            rb.add_argument("--late", help="--driver franka, for tests: hand answers to the "
                            "robot late on purpose, MS:STRETCH/EVERY (each answer MS ms after "
                            "its state for STRETCH s of every EVERY s, e.g. 1.2:0.2/2) or "
                            "MS@FRACTION (that fraction of the cycles at random, e.g. "
                            "1.5@0.05)")
            rb.add_argument("--stop-on-collision", action="store_true", help="a detection "
                            "of the case's collision monitor is a watchdog stop (zero torque "
                            "sent, exit status 1) instead of its reaction")
            rb.set_defaults(func=cmd_control)
    lv = sub.add_parser("live", help="run a case in real time with Meshcat: push the hand, "
                        "switch the DOB / ISMC / force awareness, change the impedance")
    lv.add_argument("scenario")
    lv.add_argument("--case", help="case to run (default: the baseline; it needs a DOB and "
                    "an ISMC)")
    lv.add_argument("--duration", type=float, help="stop after this many simulated seconds "
                    "(default: until Ctrl-C or the Stop button)")
    lv.add_argument("--out", help="where the session is written (default results/<name>_live/)")
    lv.add_argument("--quiet", action="store_true")
    lv.add_argument("--implementation", choices=IMPLEMENTATION_CHOICES,
                    help="the controller's form (default: the scenario's "
                    "controller.implementation, else fast, the paper's blocks)")
    lv.add_argument("--meshcat-host", default="localhost", help="where Meshcat listens "
                    "(default localhost: no other machine can reach the page; '*' opens it "
                    "to the network, e.g. in a container, and says so)")
    lv.set_defaults(func=cmd_live)
    t = sub.add_parser("tune", help="search the DOB, ISMC and driver-model settings of a case "
                       "for the least deviation within the driver's rate limit")
    t.add_argument("scenario")
    t.add_argument("--case", required=True, help="the case to tune (not the baseline)")
    t.add_argument("--out", help="folder (default results/<scenario>_tune/)")
    t.add_argument("--param", action="append", help="KEY=[V1, V2, ...] (YAML): an exhaustive "
                   "grid over these values of this key path instead of the default search "
                   "(repeatable)")
    t.add_argument("--grid", action="store_true", help="the exhaustive grid over the default "
                   "space instead of Optuna's TPE")
    t.add_argument("--trials", type=int, help="TPE's budget: how many candidates (default 40)")
    t.add_argument("--seed", type=int, default=0, help="TPE's seed (default 0)")
    t.add_argument("--duration", type=float, help="override the duration [s]")
    t.add_argument("--workers", type=int, help="local Dask workers (default: one per core); "
                   "1 = serial, in-process")
    t.add_argument("--scheduler", help="use an existing Dask cluster, e.g. tcp://host:8786")
    t.add_argument("--resume", action="store_true", help="reuse the runs already done")
    t.add_argument("--quiet", action="store_true")
    t.set_defaults(func=cmd_tune)
    w = sub.add_parser("sweep", help="run a study (grid / Monte Carlo over a scenario) on Dask")
    w.add_argument("study", help="study YAML (see studies/)")
    w.add_argument("--workers", type=int, help="worker processes of the local cluster "
                   "(default: one per core); 1 = in-process, serial, without Dask")
    w.add_argument("--scheduler", help="use an existing Dask cluster, e.g. tcp://host:8786")
    w.add_argument("--out", help="results folder (default results/<study name>/)")
    w.add_argument("--resume", action="store_true", help="skip runs whose results exist")
    w.add_argument("--save-signals", action="store_true", help="keep each run's npz")
    w.add_argument("--quiet", action="store_true")
    w.set_defaults(func=cmd_sweep)
    sc = sub.add_parser("schema", help="print the JSON Schema of scenario files (or study "
                        "files), for editors and validators")
    sc.add_argument("--study", action="store_true", help="the study file's schema")
    sc.set_defaults(func=cmd_schema)
    return p


def cmd_schema(args) -> int:
    """Print the JSON Schema of a scenario (or study) file, as the package ships it."""
    from drake_imp.sim.schema_doc import dumps, scenario_json_schema
    if args.study:
        from drake_imp.studies.schema import study_json_schema
        sys.stdout.write(dumps(study_json_schema()))
    else:
        sys.stdout.write(dumps(scenario_json_schema()))
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    from drake_imp.control.jit import install_interrupt_guard
    install_interrupt_guard()       # Ctrl-C in a compiled stage's return: an interrupt too
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "duration", None) is not None and not (
            np.isfinite(args.duration) and args.duration > 0):
        print(f"drake-imp: error: --duration must be a positive number of seconds, got "
              f"{args.duration}", file=sys.stderr)
        return EXIT_USAGE
    try:
        return args.func(args)
    except ScenarioError as e:
        print(f"drake-imp: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except CliError as e:
        print(f"drake-imp: error: {e}", file=sys.stderr)
        return e.code
    except KeyboardInterrupt:
        print("drake-imp: interrupted (the results folder says so: INCOMPLETE)",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
