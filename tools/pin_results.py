"""Write (or check) the SHA-256 of every logged signal of a short run of each case of a
scenario: the regression pin that a refactor must leave results bit-identical.

    .venv/bin/python tools/pin_results.py scenarios/paper_fig2_3.yaml 1.0 > tests/data/pin.json

Regenerate the pin only when a change is *meant* to alter the numbers, and say so in the
commit message.
"""
from __future__ import annotations

import hashlib
import json
import sys

import numpy as np

from drake_imp.sim.scenario import load_experiment
from drake_imp.sim.simulate import run_case


def signal_digests(result) -> dict:
    """sha256 of each signal's float64 bytes (C order), keyed by name, plus ``t``."""
    out = {"t": hashlib.sha256(np.ascontiguousarray(result.t, dtype=float).tobytes()).hexdigest()}
    for name in sorted(result.signals):
        arr = np.ascontiguousarray(result.signals[name], dtype=float)
        out[name] = hashlib.sha256(arr.tobytes()).hexdigest()
    return out


def pin(path: str, duration: float) -> dict:
    exp = load_experiment(path, duration=duration)
    return {"scenario": path, "duration": duration,
            "cases": {c: signal_digests(run_case(s, c)) for c, s in exp.cases.items()}}


if __name__ == "__main__":
    print(json.dumps(pin(sys.argv[1], float(sys.argv[2])), indent=1, sort_keys=True))
