"""Real-time robot interface benchmark: station and control in two processes over UDP
multicast on this host (ttl=0), the Panda of panda_circle (proposed) at 1 kHz; first, the
controller's own tick in one process for both forms of the controller.

    .venv/bin/python benchmarks/bench_robot_io.py [--duration 60] [--only normal|realtime]
                                                  [--implementation fast|fused]
                                                  [--callgrind | --no-callgrind]

The controller's tick, per form (blocks "fast", "fused"), in one process: 1,000 recorded
statuses of a lockstep run replayed into RobotControl.handle (benchmarks/robot_tick.py), the
forms in turn, three times (medians): latency p50 / p99 (status to command) and the whole
handle (with the DOB / ISMC update and the log). With valgrind, also its instructions per
tick: callgrind over 100 and 1,100 ticks, the difference / 1,000 (the start-up cancels).
The wall clock here moves by 30 % between minutes; the instructions do not.

Runs the pair twice: with normal scheduling, then with ``--realtime`` (SCHED_FIFO, memory
locked) and a CPU each (station on CPU 0, control on CPU 1), when the system allows it.
Prints, per run, the control's latency from status receipt to command publish (p50 / p99 /
max), the missed periods (a status more than two periods after the previous one), and the
commands late at the station (not there by its next step, so it held the last one). Target
on a 2-core machine, otherwise idle: p99 < 0.5 ms and 0 missed periods in 60 s.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from drake_imp.apps.realtime import available

REPO = Path(__file__).resolve().parent.parent
URL = "udpm://239.255.76.67:7799?ttl=0"         # this host only
SETUPS = {"normal": ([], []),
          "realtime": (["--realtime", "--cpu", "0"], ["--realtime", "--cpu", "1"])}


def run_pair(duration: float, station_flags, control_flags) -> dict:
    scenario = REPO / "scenarios" / "panda_circle.yaml"
    cli = [sys.executable, "-m", "drake_imp.apps.cli"]
    common = [str(scenario), "--case", "proposed", "--lcm", URL, "--quiet"]
    with tempfile.TemporaryDirectory() as tmp:
        station = subprocess.Popen(cli + ["station"] + common + station_flags + [
            "--duration", str(duration + 1.0), "--out", f"{tmp}/station"], cwd=REPO)
        try:
            control = subprocess.run(cli + ["control"] + common + control_flags + [
                "--duration", str(duration), "--out", f"{tmp}/control"], cwd=REPO)
            station.wait(timeout=120)
        finally:
            station.kill()
        path = Path(f"{tmp}/control/metrics.json")
        if not path.exists():
            return {"exit": control.returncode}
        m = {"exit": control.returncode, **json.loads(path.read_text())}
        # The robot's view: periods in which no new command had arrived by the station's
        # step (it held the last one), while the control ran.
        log = np.load(f"{tmp}/station/station.npz")
        during = log["t"] < duration - 1e-9
        m["late_commands"] = int((log["station_mode"][during, 0] == 1).sum())
        return m


FORMS = ("fast", "fused")
TICK = REPO / "benchmarks" / "robot_tick.py"


def instructions(implementation: str, states: Path, tmp: Path, ticks=(100, 1100)) -> float:
    """Callgrind's instructions per controller tick: two replays, their difference."""
    counts = []
    for k in ticks:
        out = tmp / f"cg.{implementation}.{k}"
        subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                        sys.executable, str(TICK), "--states", str(states), "--forms",
                        implementation, "--ticks", str(k), "--rounds", "1"], check=True,
                       capture_output=True)
        summary = next(line for line in out.read_text().splitlines()
                       if line.startswith("summary:"))
        counts.append(int(summary.split()[1]))
    return (counts[1] - counts[0]) / (ticks[1] - ticks[0])


def controller_tick(forms, callgrind: bool, repeats: int = 3) -> None:
    """The controller's tick of each form in one process (see the module): the forms
    replayed in turn, ``repeats`` times (medians of the p50 / p99), then callgrind."""
    sys.path.insert(0, str(TICK.parent))
    import robot_tick
    utime, q, v = robot_tick.record(1100)
    stats = {form: [] for form in forms}
    for _ in range(repeats):
        for form in forms:
            latency, handle = robot_tick.replay(form, utime, q, v, 1000)
            stats[form].append([np.percentile(x, p) * 1e3 for x in (latency, handle)
                                for p in (50, 99)])
    for form in forms:
        lp50, lp99, hp50, hp99 = np.median(np.array(stats[form]), axis=0)
        print(f"{form}: 1000 ticks x {repeats}, latency p50 {lp50:.3f} ms, p99 {lp99:.3f} ms; "
              f"whole handle p50 {hp50:.3f} ms, p99 {hp99:.3f} ms", flush=True)
    if not callgrind:
        return
    with tempfile.TemporaryDirectory() as tmp:
        states = Path(tmp) / "statuses.npz"
        np.savez(states, utime=utime, q=q, v=v)
        counts = {form: instructions(form, states, Path(tmp)) for form in forms}
    for form in forms:
        print(f"{form}: {counts[form] / 1e6:.3f} M instructions per tick (callgrind)")
    if len(counts) == 2:
        print(f"fused / fast instructions: {counts['fused'] / counts['fast']:.2f}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--duration", type=float, default=60.0, help="robot seconds")
    p.add_argument("--only", choices=sorted(SETUPS), help="run one setup only")
    p.add_argument("--implementation", choices=FORMS, help="one form only (default both "
                   "for the tick; the two-process runs use control's default, fused)")
    p.add_argument("--callgrind", action=argparse.BooleanOptionalAction,
                   default=shutil.which("valgrind") is not None,
                   help="count instructions with valgrind (default: when installed)")
    a = p.parse_args()
    forms = (a.implementation,) if a.implementation else FORMS
    controller_tick(forms, a.callgrind)
    control_extra = [] if a.implementation is None else ["--implementation", a.implementation]
    for name, (station_flags, control_flags) in SETUPS.items():
        if a.only and name != a.only:
            continue
        if name == "realtime" and (len(os.sched_getaffinity(0)) < 2 or not available()):
            print("realtime: skipped (SCHED_FIFO not permitted, or fewer than 2 CPUs)")
            continue
        m = run_pair(a.duration, station_flags, control_flags + control_extra)
        if "ticks" not in m:
            print(f"{name}: the control wrote no metrics (exit {m['exit']})")
            continue
        print(f"{name} ({m['scheduling']}), {a.duration:g} s of panda_circle at 1 kHz "
              f"(exit {m['exit']}): latency p50 {m['latency_p50_s'] * 1e3:.3f} ms, p99 "
              f"{m['latency_p99_s'] * 1e3:.3f} ms, max {m['latency_max_s'] * 1e3:.3f} ms; "
              f"missed periods {m['missed_periods']} of {m['ticks']} ticks; commands late at the "
              f"station (last one held) {m['late_commands']}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
