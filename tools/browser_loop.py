"""Run the headless-Chromium replay test N times in a row (issue 14's acceptance loop):

    .venv/bin/python tools/browser_loop.py 50

Prints each run's pass/fail and its slowest browser attempt, then the totals. Exit 1 on any
failure or any attempt over 15 s.
"""
from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
TEST = "tests/test_inspection.py::test_meshcat_replay_renders_in_headless_chromium"


def main(runs: int) -> int:
    failures, slowest = 0, 0.0
    for k in range(1, runs + 1):
        t0 = time.monotonic()
        proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                               "-s", TEST], cwd=REPO,
                              capture_output=True, text=True)
        wall = time.monotonic() - t0
        times = [float(x) for x in re.findall(r"browser attempt ([0-9.]+) s", proc.stdout)]
        worst = max(times, default=float("nan"))
        slowest = max(slowest, worst) if times else slowest
        ok = proc.returncode == 0 and times and worst <= 15.0
        failures += not ok
        print(f"run {k:3d}: {'pass' if ok else 'FAIL'}  attempts {len(times)}  slowest "
              f"{worst:.2f} s  (test {wall:.1f} s)", flush=True)
        if not ok:
            print(proc.stdout[-3000:], proc.stderr[-2000:])
    print(f"{runs - failures}/{runs} passed; slowest browser attempt {slowest:.2f} s")
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main(int(sys.argv[1]) if len(sys.argv) > 1 else 50))
