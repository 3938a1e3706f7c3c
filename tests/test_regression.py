"""Regression that holds on any x86-64 machine: tolerances across CPU kernels, bit identity
only within one machine and one session.

The controller's products are the compiled stages' (drake_imp/control/stages.py), summed in
one order whatever the BLAS: a change of OpenBLAS kernel no longer moves the run (before the
stages, the Python blocks' small products went through it and the paper's nominal case moved
by ~1e-15 m). Another CPU or libm may still round differently; round-off stays round-off in
the cases below, except under the pure unit-vector ISMC, which amplifies it (measured: 14 mm
for ``ismc``, 0.13 mm for ``proposed`` after 1 s between two BLAS kernels); those are held to
physical bounds instead.
"""
import hashlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO

from drake_imp.sim.scenario import load_experiment
from drake_imp.sim.simulate import run_case

sys.path.insert(0, str(REPO / "tools"))
from store_trajectories import DURATION, OUT, SCENARIO, STABLE_CASES  # noqa: E402

#: x of the stable cases against the stored run [m].
TOLERANCE_M = 1e-9


@pytest.fixture(scope="module")
def paper_runs():
    exp = load_experiment(REPO / SCENARIO, duration=DURATION)
    return {c: run_case(s, c) for c, s in exp.cases.items()}


def check_against_stored(runs) -> dict:
    """Max |x - x_stored| [m] per stable case (raises AssertionError beyond TOLERANCE_M)."""
    stored = np.load(OUT)
    worst = {}
    for case in STABLE_CASES:
        x = runs[case]["x"]
        assert x.shape == stored[f"{case}/x"].shape, case
        worst[case] = float(np.abs(x - stored[f"{case}/x"]).max())
        assert worst[case] < TOLERANCE_M, f"{case}: x moved {worst[case]:.3g} m from the store"
    return worst


def check_physical_bounds(runs) -> dict:
    """The round-off-amplifying cases, against what the paper claims of them (1 s)."""
    nominal = runs["nominal"]["x"]
    dev = {c: float(np.linalg.norm(runs[c]["x"] - nominal, axis=1).max())
           for c in ("impedance", "ismc", "proposed")}
    assert dev["proposed"] < 1e-3, dev          # "considerably the same" as nominal (0.46 mm)
    assert dev["ismc"] < 0.03, dev              # ISMC alone: centimetres (17 mm)
    assert dev["impedance"] > 1.0, dev          # plain PD impedance is lost (2.2 m)
    return dev


def test_paper_runs_match_the_stored_trajectories(paper_runs):
    check_against_stored(paper_runs)
    check_physical_bounds(paper_runs)


def test_same_machine_runs_are_bit_identical(paper_runs):
    """Two runs in one session give identical bytes, the chaotic ISMC case included."""
    exp = load_experiment(REPO / SCENARIO, duration=DURATION)
    for case in ("nominal", "ismc"):
        again = run_case(exp.cases[case], case)
        for key in ("x", "q", "tau"):
            assert np.array_equal(again[key], paper_runs[case][key]), (case, key)


CHILD = """
import hashlib, json, sys
sys.path[:0] = [{tests!r}]
from test_regression import check_against_stored, check_physical_bounds
from drake_imp.sim.scenario import load_experiment
from drake_imp.sim.simulate import run_case
exp = load_experiment({scenario!r}, duration={duration!r})
runs = {{c: run_case(s, c) for c, s in exp.cases.items()}}
worst = check_against_stored(runs)
check_physical_bounds(runs)
digest = hashlib.sha256(runs["nominal"]["x"].tobytes()).hexdigest()
print(json.dumps({{"worst": worst, "sha": digest}}))
"""


def run_under_kernel(kernel):
    """The regression check in a fresh process with OPENBLAS_CORETYPE=kernel (None: the
    machine's own choice); returns its worst deviations and the SHA-256 of nominal x."""
    env = dict(os.environ)
    env.pop("OPENBLAS_CORETYPE", None)
    if kernel is not None:
        env["OPENBLAS_CORETYPE"] = kernel
    code = CHILD.format(tests=str(REPO / "tests"), scenario=str(REPO / SCENARIO),
                        duration=DURATION)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=600, cwd=REPO)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_the_blas_kernel_does_not_move_the_run(paper_runs):
    """Under OPENBLAS_CORETYPE=Sandybridge (and Prescott) the tolerance check passes and the
    paper's nominal run gives this session's bytes: no product of the controller goes
    through BLAS any more (one machine: a bit-identity check across BLAS kernels only)."""
    here = hashlib.sha256(paper_runs["nominal"]["x"].tobytes()).hexdigest()
    for kernel in ("Sandybridge", "Prescott"):
        other = run_under_kernel(kernel)
        assert max(other["worst"].values()) < TOLERANCE_M
        assert other["sha"] == here, kernel
