"""Real-time factor of a live session (the paper's arm, proposed controller, Meshcat live).

    python benchmarks/bench_live.py [--duration 3] [--case proposed_bl]

Runs `drake-imp live` for --duration simulated seconds with the target real-time rate 1.0 and
reports the achieved rate (simulated / wall seconds). Target: >= 0.95.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from drake_imp.apps.live import run_live  # noqa: E402
from drake_imp.sim.scenario import load_experiment  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=3.0)
    p.add_argument("--scenario", default=str(REPO / "scenarios/paper_fig2_3.yaml"))
    p.add_argument("--case", default="proposed_bl")
    a = p.parse_args(argv)
    s = load_experiment(a.scenario).cases[a.case]
    with tempfile.TemporaryDirectory() as tmp:
        r = run_live(s, a.case, Path(tmp), duration=a.duration, quiet=True)
    print(f"live {Path(a.scenario).stem}/{a.case}: {r['simulated_s']:.2f} s simulated in "
          f"{r['wall_s']:.2f} s, real-time factor {r['realtime_factor']:.3f} (target 1.0)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
