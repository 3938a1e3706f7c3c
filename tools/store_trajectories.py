"""Store the trajectories that the cross-machine regression test compares against.

    .venv/bin/python tools/store_trajectories.py    # writes tests/data/paper_fig2_3_1s.npz

It runs every case of scenarios/paper_fig2_3.yaml for 1 s and keeps the hand position ``x``
of the cases that round-off does not amplify. The others
(pure unit-vector ISMC: ``ismc``, ``proposed``) are checked against physical bounds instead,
since a different BLAS kernel moves them by up to 14 mm (measured). Regenerate only when a
change is *meant* to alter the numbers, and say so in the commit message. For bit identity
on one machine, use tools/pin_results.py.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
SCENARIO = "scenarios/paper_fig2_3.yaml"
DURATION = 1.0
#: Cases whose trajectories are reproducible to round-off across CPU kernels.
STABLE_CASES = ("nominal", "impedance", "dob", "proposed_bl")
OUT = REPO / "tests/data/paper_fig2_3_1s.npz"


def trajectories(cases=STABLE_CASES) -> dict:
    from drake_imp.sim.scenario import load_experiment
    from drake_imp.sim.simulate import run_case
    exp = load_experiment(REPO / SCENARIO, duration=DURATION)
    out = {}
    for case in cases:
        r = run_case(exp.cases[case], case)
        out[f"{case}/x"] = r["x"]
    return out


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else OUT
    np.savez_compressed(out, **trajectories())
    print(f"wrote {out}")
