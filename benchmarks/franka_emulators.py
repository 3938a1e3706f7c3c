"""The FR3 circle through libfranka on the two FR3 emulators, beside franky's own Cartesian
impedance (CartesianImpedanceTrackingMotion) on the same trajectory; each run on a fresh
emulator, the table printed in markdown.

    python benchmarks/franka_emulators.py [--duration 10] [--repeats 1] [--only franky-sim]
        [--scenario tuned.yaml --cases proposed_tuned --no-franky]   (e.g. what tune wrote)

- franky-sim: tools/run_franky_sim.py (this venv);
- franka-sim with the robot's reflexes: tools/run_franka_sim.py --reflexes in
  .venv-franka-sim (``make franka-sim``), on franky-sim's FR3 MJCF.
Each emulator runs on CPU 0, the loop on CPU 1 (tools/franka_emulators.py says why).
Error = the flange (link8) to the reference, position, max after the first second. franky's
motion runs at its defaults (critically damped, a posture task at q0 of 10 N m/rad) at 500,
2000 and 4000 N/m, the reference's pose, twist and acceleration set every cycle.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tools"))
from franka_emulators import FSIM_PYTHON, Emulator  # noqa: E402

FR3 = REPO / "scenarios/fr3_circle.yaml"


def ours(host: str, case: str, duration: float, out: Path, scenario: Path = FR3) -> dict:
    p = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "control", str(scenario),
                        "--driver", "franka", "--host", host, "--case", case, "--duration",
                        str(duration), "--out", str(out), "--quiet", "--cpu", "1"],
                       capture_output=True, text=True)
    m = json.loads((out / "metrics.json").read_text())
    return {"error": m["max_error_after_1s_m"], "rate": m["max_command_rate"],
            "success": m["min_success_rate"],
            "stopped": (m["stopped"] or {}).get("message"), "code": p.returncode,
            "p50": m.get("latency_p50_s"), "p99": m.get("latency_p99_s"),
            "held": m.get("held", m.get("missed_periods"))}


def frankys(host: str, stiffness: float, duration: float) -> dict:
    """franky's CartesianImpedanceTrackingMotion on the scenario's circle (its flange)."""
    import franky

    from drake_imp.sim.reference import lissajous, start_from_rest
    from drake_imp.sim.scenario import load_experiment
    s = load_experiment(FR3).cases["proposed"]
    ref = s.reference
    A, w, phi = (np.asarray(v, dtype=float) for v in (ref.amplitude, ref.angular_frequency,
                                                      ref.phase))
    robot = franky.Robot(host, realtime_config=franky.RealtimeConfig.Ignore)
    start = robot.state.O_T_EE
    x0 = np.array(start.translation)
    p0 = lissajous(0.0, A, w, phi, np.zeros(3))[0]
    log = {"t": [], "e": []}
    motion = franky.CartesianImpedanceTrackingMotion(
        translational_stiffness=stiffness, rotational_stiffness=stiffness / 10,
        posture_task=franky.PostureTask(np.array(robot.state.q), 10.0))

    def reference(t):
        tau, dtau, ddtau = start_from_rest(t, ref.start_from_rest)
        x, v, a = lissajous(tau, A, w, phi, np.zeros(3))
        return x0 + x - p0, v * dtau, a * dtau ** 2 + v * ddtau

    def callback(state, time_step, rel_time, abs_time, signal_):
        t = rel_time.to_sec()
        x, v, a = reference(t + 1e-3)            # the pose for the next cycle
        motion.set_reference(franky.CartesianReference(
            franky.Affine(x, start.quaternion), franky.Twist(v, np.zeros(3)),
            franky.TwistAcceleration(a, np.zeros(3))))
        log["t"].append(t)
        log["e"].append(float(np.linalg.norm(np.array(state.O_T_EE.translation) -
                                             reference(t)[0])))

    motion.register_callback(callback)
    motion.add_reaction(franky.TorqueReaction(franky.Measure.REL_TIME > duration,
                                              franky.TorqueStopMotion()))
    stopped = None
    try:
        robot.move(motion)
    except Exception as e:  # noqa: BLE001 - a reflex: the row says which
        stopped = " ".join(str(e).split())[:160]
    t, e = np.array(log["t"]), np.array(log["e"])
    after = e[t >= 1.0]
    return {"error": float(after.max()) if len(after) else None, "stopped": stopped}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--only", choices=("franky-sim", "franka-sim"))
    ap.add_argument("--cases", default="impedance,dob,proposed")
    ap.add_argument("--scenario", type=Path, default=FR3,
                    help="the scenario file of --cases (default scenarios/fr3_circle.yaml)")
    ap.add_argument("--no-franky", action="store_true", help="skip franky's own controller")
    args = ap.parse_args()
    emulators = [args.only] if args.only else ["franky-sim", "franka-sim"]
    if "franka-sim" in emulators and not FSIM_PYTHON.exists():
        print("franka-sim's venv is missing: make franka-sim", file=sys.stderr)
        return 2
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for which in emulators:
            for case in args.cases.split(","):
                for k in range(args.repeats):
                    with Emulator(which, cpu=0) as emu:
                        r = ours(emu.host, case, args.duration, tmp / f"{which}_{case}_{k}",
                                 args.scenario)
                    rows.append((which, f"drake-imp {case}", r))
                    print(which, case, k, r, file=sys.stderr, flush=True)
            for K in () if args.no_franky else (500.0, 2000.0, 4000.0):
                with Emulator(which, cpu=0) as emu:
                    time.sleep(0.5)
                    r = frankys(emu.host, K, args.duration)
                rows.append((which, f"franky Cartesian impedance {K:g} N/m", r))
                print(which, K, r, file=sys.stderr, flush=True)
    print(f"| emulator | controller | max error after 1 s ({args.duration:g} s) | "
          f"lowest success rate | loop p50 / p99 | held | stop |")
    print("|---|---|---|---|---|---|---|")
    for which, name, r in rows:
        err = "-" if r["error"] is None else f"{r['error'] * 1e3:.3g} mm"
        rate = "" if r.get("success") is None else f"{r['success']:.2f}"
        loop = "" if r.get("p50") is None else \
            f"{r['p50'] * 1e3:.3f} / {r['p99'] * 1e3:.3f} ms"
        held = "" if r.get("held") is None else str(r["held"])
        print(f"| {which} | {name} | {err} | {rate} | {loop} | {held} | "
              f"{r.get('stopped') or ''} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
