"""Real-time robot interface benchmark: station and control in two processes over UDP
multicast on this host (ttl=0), the Panda of panda_circle (proposed) at 1 kHz.

    .venv/bin/python benchmarks/bench_robot_io.py [--duration 60]

Prints the control's latency from status receipt to command publish (p50 / p99 / max) and the
missed periods (a status more than two periods after the previous one). Target on a 2-core
machine, otherwise idle: p99 < 0.5 ms and 0 missed periods in 60 s.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
URL = "udpm://239.255.76.67:7799?ttl=0"         # this host only


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--duration", type=float, default=60.0, help="robot seconds")
    a = p.parse_args()
    scenario = REPO / "scenarios" / "panda_circle.yaml"
    cli = [sys.executable, "-m", "drake_imp.apps.cli"]
    with tempfile.TemporaryDirectory() as tmp:
        station = subprocess.Popen(cli + ["station", str(scenario), "--case", "proposed",
                                          "--lcm", URL, "--duration", str(a.duration + 1.0),
                                          "--quiet", "--out", f"{tmp}/station"], cwd=REPO)
        try:
            control = subprocess.run(cli + ["control", str(scenario), "--case", "proposed",
                                            "--lcm", URL, "--duration", str(a.duration),
                                            "--quiet", "--out", f"{tmp}/control"], cwd=REPO)
            station.wait(timeout=120)
        finally:
            station.kill()
        metrics = json.loads(Path(f"{tmp}/control/metrics.json").read_text())
    print(f"robot interface, {a.duration:g} s of panda_circle at 1 kHz (exit {control.returncode}):"
          f" latency p50 {metrics['latency_p50_s'] * 1e3:.3f} ms, p99 "
          f"{metrics['latency_p99_s'] * 1e3:.3f} ms, max {metrics['latency_max_s'] * 1e3:.3f} ms;"
          f" missed periods {metrics['missed_periods']} of {metrics['ticks']} ticks")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
