"""Bad packets from a third process against the robot loop in real time: `drake-imp station`
and `drake-imp control` on panda_circle (proposed) over UDP multicast (ttl=0), SCHED_FIFO on
a CPU each when the system allows it, while this process publishes K bad packets of each kind
(tools/bad_packets.py: random bytes, half a message, the other message, one that claims 50
joints, empty, 3 bytes) on each channel, spread over 2 s from the first command. Each run's
exit codes, counts and the hand's deviation from the in-process run are printed, then a
markdown table per K.

    python benchmarks/bad_packets_real_time.py [--runs 10] [--kinds-counts 20,200]
        [--duration 3]
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tools"))
from bad_packets import bad_packets, publish_bad_packets_during  # noqa: E402

SCENARIO, CASE = REPO / "scenarios/panda_circle.yaml", "proposed"
_ports = itertools.count(7700)


def cli(*args):
    return [sys.executable, "-m", "drake_imp.apps.cli", *map(str, args)]


def one_run(out: Path, duration: float, per_kind: int, reference) -> dict:
    from drake_imp.apps.realtime import available
    lcm = f"udpm://239.255.76.67:{next(_ports)}?ttl=0"
    rt = available() and len(os.sched_getaffinity(0)) >= 2
    cpus = sorted(os.sched_getaffinity(0))[-2:]
    flags = [["--realtime", "--cpu", c] if rt else [] for c in cpus]
    station = subprocess.Popen(cli("station", SCENARIO, "--case", CASE, "--lcm", lcm,
                                   "--duration", duration + 0.5, "--quiet", "--out",
                                   out / "station", *flags[0]),
                               cwd=REPO, stderr=subprocess.PIPE, text=True)
    control = subprocess.Popen(cli("control", SCENARIO, "--case", CASE, "--lcm", lcm,
                                   "--duration", duration, "--quiet", "--out", out / "control",
                                   *flags[1]), cwd=REPO, stderr=subprocess.PIPE, text=True)
    kinds = len(bad_packets("PANDA_STATUS"))
    sent = 0
    try:
        if per_kind:
            count = per_kind * kinds
            sent = publish_bad_packets_during(lcm, [station, control], count,
                                              spacing=2.0 / count)["PANDA_STATUS"]
        _, control_err = control.communicate(timeout=180)
        _, station_err = station.communicate(timeout=60)
    finally:
        station.kill()
        control.kill()
    m = {who: json.loads((out / who / "metrics.json").read_text())
         for who in ("control", "station")}
    logged = np.load(out / "control" / "control.npz")
    idx = np.round(logged["t"] / 1e-3).astype(int)
    keep = idx < len(reference.t)
    dev = float(np.abs(logged["x"][keep, :3] - reference["x"][idx[keep], :3]).max())
    last = control_err.strip().splitlines()[-1:] if control.returncode else []
    return {"control": control.returncode, "station": station.returncode,
            "traceback": "Traceback" in control_err + station_err, "sent": sent,
            "control_bad": m["control"]["bad_packets"],
            "station_bad": m["station"]["bad_packets"], "t_end": float(logged["t"][-1]),
            "missed": m["control"]["missed_periods"], "stalls": m["station"].get("stalls"),
            "dev_mm": dev * 1e3, "why": " ".join(last)[:120]}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--kinds-counts", default="20,200",
                    help="bad packets of each kind on each channel, per run (0: a clean run)")
    ap.add_argument("--duration", type=float, default=3.0)
    args = ap.parse_args()
    from drake_imp.sim.scenario import load_experiment
    from drake_imp.sim.simulate import run_case
    s = load_experiment(SCENARIO, duration=args.duration + 0.1).cases[CASE]
    s.controller.robot_compensates_gravity = True       # as the drivers' robots do
    reference = run_case(s, CASE)
    tables = {}
    with tempfile.TemporaryDirectory() as tmp:
        for per_kind in (int(k) for k in args.kinds_counts.split(",")):
            rows = []
            for k in range(args.runs):
                r = one_run(Path(tmp) / f"{per_kind}_{k}", args.duration, per_kind, reference)
                print(per_kind, k, r, file=sys.stderr, flush=True)
                rows.append(r)
            tables[per_kind] = rows
    for per_kind, rows in tables.items():
        ok = sum(r["control"] == 0 and r["station"] == 0 and not r["traceback"] for r in rows)
        print(f"\n{per_kind} bad packets of each kind on each channel ({6 * per_kind} a "
              f"channel): {ok} of {len(rows)} runs to their end\n")
        print("| run | exit control / station | sent a channel | counted control / station "
              "| missed statuses | station stalls | max deviation from run | stop |")
        print("|---|---|---|---|---|---|---|---|")
        for i, r in enumerate(rows):
            print(f"| {i} | {r['control']} / {r['station']} | {r['sent']} | "
                  f"{r['control_bad']} / {r['station_bad']} | {r['missed']} | {r['stalls']} | "
                  f"{r['dev_mm']:.4f} mm | {r['why']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
