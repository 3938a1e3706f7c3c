"""The joint-limit guard's hold (controller.limits.hold): hold_joints against the constrained
least-change problem solved by its KKT system, and on scenarios/ur5_pan_limit.yaml (a 6-D
task on 6 joints whose circle needs shoulder_pan_joint 0.028 rad past its limit) the joint
kept inside, the task yielding on y, and the DOB and the ISMC not wound up."""
import copy

import numpy as np
import pytest
from conftest import REPO

from drake_imp.control.control_math import LimitGuard, hold_joints
from drake_imp.sim.scenario import load_experiment
from drake_imp.sim.simulate import run_case

UPPER = 0.04                    # shoulder_pan_joint's limit in the scenario [rad]
MARGIN = 0.04


def _problem(m, n, seed):
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(m, n))
    L = rng.normal(size=(n, n))
    return J, L @ L.T + n * np.eye(n), rng.normal(size=n), rng.normal(size=n)


def _kkt(J, M, qdd, target, held):
    """The same correction from min 1/2 d_F^T A_FF d_F s.t. J_F d_F = -J_S (t_S - qdd_S)."""
    free = ~held
    Jf, Aff = J[:, free], M[np.ix_(free, free)]
    b = -J[:, held] @ (target[held] - qdd[held])
    k, m = int(free.sum()), J.shape[0]
    K = np.block([[Aff, Jf.T], [Jf, np.zeros((m, m))]])
    sol = np.linalg.solve(K, np.concatenate([np.zeros(k), b]))
    out = qdd.copy()
    out[held] = target[held]
    out[free] += sol[:k]
    return out


def test_with_free_joints_to_spare_the_hold_keeps_the_task_acceleration():
    J, M, qdd, target = _problem(3, 7, 1)
    held = np.array([False, False, True, False, False, True, False])
    out, residual = hold_joints(J, M, qdd, target, held)
    assert np.array_equal(out[held], target[held])
    np.testing.assert_allclose(J @ out, J @ qdd, atol=1e-9)
    np.testing.assert_allclose(residual, 0.0, atol=1e-9)
    np.testing.assert_allclose(out, _kkt(J, M, qdd, target, held), atol=1e-9)


def test_without_them_the_task_yields_only_where_the_free_joints_cannot_reach():
    J, M, qdd, target = _problem(6, 6, 2)
    held = np.array([True, False, False, False, False, False])
    out, residual = hold_joints(J, M, qdd, target, held)
    assert out[0] == target[0]
    assert np.linalg.norm(residual) > 1e-3                      # it yields...
    np.testing.assert_allclose(J[:, 1:].T @ residual, 0.0, atol=1e-9)   # ...off range(J_F)
    np.testing.assert_allclose(residual, J @ (out - qdd), atol=1e-12)


def test_a_joint_is_held_only_deep_in_its_margin_and_driven_into_the_limit():
    inf = np.full(2, np.inf)
    guard = LimitGuard(np.array([-1.0, -1.0]), np.array([1.0, 1.0]), inf, 0.2, 10.0, 0.8, 0.0)
    v = np.zeros(2)
    assert guard.held(np.array([0.85, 0.0]), v, np.array([50.0, 0.0])) is None   # not deep
    mask, a = guard.held(np.array([0.95, -0.95]), v, np.array([50.0, 50.0]))
    assert mask.tolist() == [True, False]        # joint 2 is driven out of its limit
    assert a[0] == pytest.approx(-100.0 * 0.15) and a[1] == pytest.approx(100.0 * 0.15)
    assert guard.held(np.array([0.95, 0.0]), v, np.array([-20.0, 0.0])) is None  # pulled out


@pytest.fixture(scope="module")
def runs():
    exp = load_experiment(REPO / "scenarios" / "ur5_pan_limit.yaml")
    out = {case: run_case(s, case) for case, s in exp.cases.items()}
    s = copy.deepcopy(exp.cases["proposed_guarded"])
    s.controller.implementation = "fused"
    out["fused"] = run_case(s, "proposed_guarded")
    return out


def _error(r):
    return np.abs(r["x"] - r["xd"])


def test_unguarded_the_joint_runs_into_its_stop_and_the_robust_parts_wind_up(runs):
    for case in ("nominal", "proposed"):
        assert runs[case]["q"][:, 0].max() > UPPER - 1e-3
    assert np.abs(runs["proposed"]["d_hat"]).max() > 100.0      # measured 843 m/s^2
    assert _error(runs["proposed"])[-1, :3].max() > 1e-3        # still 11 mm off at 4 s


def test_guarded_the_joint_stays_inside_and_the_proposed_case_comes_back(runs):
    for case in ("nominal_guarded", "proposed_guarded"):
        assert runs[case]["q"][:, 0].max() < UPPER - 0.005      # measured 0.022, 0.031
    p = runs["proposed_guarded"]
    assert np.abs(p["d_hat"]).max() < 0.2 * np.abs(runs["proposed"]["d_hat"]).max()
    assert _error(p)[-1, :3].max() < 1e-4                       # measured 0.016 mm
    # Until the first hold (the joint half its margin from the limit) nothing differs.
    first = int(np.argmax(runs["proposed"]["q"][:, 0] > UPPER - MARGIN / 2))
    assert first > 50
    np.testing.assert_allclose(p["x"][:first], runs["proposed"]["x"][:first], atol=1e-9)


def test_the_task_yields_on_the_axis_the_held_joint_moves_said_once(capsys):
    s = load_experiment(REPO / "scenarios" / "ur5_pan_limit.yaml",
                        duration=1.0).cases["nominal_guarded"]
    run_case(s, "nominal_guarded")
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "joint-limit guard holds" in line]
    assert len(lines) == 1 and "shoulder_pan_joint" in lines[0]
    assert "the task yields on y " in lines[0]


def test_the_fused_form_holds_as_the_blocks_do(runs):
    f, b = runs["fused"], runs["proposed_guarded"]
    np.testing.assert_allclose(f["q"], b["q"], rtol=0, atol=1e-8)
    np.testing.assert_allclose(f["d_hat"], b["d_hat"], rtol=0, atol=1e-6)
