"""The joint-limit guard's hold (controller.limits.hold): hold_joints against the constrained
least-change problem solved by its KKT system, and on scenarios/ur5_pan_limit.yaml (a 6-D
task on 6 joints whose circle needs shoulder_pan_joint 0.028 rad past its limit) the joint
kept inside, the task yielding on y, the torque smooth, and the DOB and the ISMC not wound
up."""
import copy

import numpy as np
import pytest
from conftest import REPO

from drake_imp.control.control_math import LimitGuard, hold_joints
from drake_imp.results.metrics import case_metrics, limit_hold_note, limit_hold_report
from drake_imp.sim.scenario import load_experiment
from drake_imp.sim.simulate import run_case

UPPER = 0.04                    # shoulder_pan_joint's limit in the scenario [rad]
MARGIN = 0.03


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
    np.testing.assert_allclose(out[held], target[held], atol=1e-12)
    np.testing.assert_allclose(J @ out, J @ qdd, atol=1e-9)
    np.testing.assert_allclose(residual, 0.0, atol=1e-9)
    np.testing.assert_allclose(out, _kkt(J, M, qdd, target, held), atol=1e-9)
    # Part of the way (a weight per joint): the held joints that far, the task still kept.
    weight = np.full(7, 0.25)
    part, residual = hold_joints(J, M, qdd, target, held, weight)
    np.testing.assert_allclose(part[held], qdd[held] + 0.25 * (target - qdd)[held], atol=1e-12)
    np.testing.assert_allclose(J @ part, J @ qdd, atol=1e-9)
    np.testing.assert_allclose(part - qdd, 0.25 * (out - qdd), atol=1e-9)   # linear in it


def test_without_them_the_task_yields_only_where_the_free_joints_cannot_reach():
    J, M, qdd, target = _problem(6, 6, 2)
    held = np.array([True, False, False, False, False, False])
    out, residual = hold_joints(J, M, qdd, target, held)
    assert out[0] == pytest.approx(target[0], abs=1e-12)
    assert np.linalg.norm(residual) > 1e-3                      # it yields...
    np.testing.assert_allclose(J[:, 1:].T @ residual, 0.0, atol=1e-9)   # ...off range(J_F)
    np.testing.assert_allclose(residual, J @ (out - qdd), atol=1e-12)


def test_a_joint_is_held_inside_its_margin_when_driven_in_weighted_by_its_depth():
    inf = np.full(2, np.inf)
    guard = LimitGuard(np.array([-1.0, -1.0]), np.array([1.0, 1.0]), inf, 0.2, 10.0, 0.8, 0.0)
    v = np.zeros(2)
    assert guard.held(np.array([0.75, 0.0]), v, np.array([50.0, 0.0])) is None  # outside
    mask, a, weight = guard.held(np.array([0.85, 0.0]), v, np.array([50.0, 0.0]))
    assert mask.tolist() == [True, False] and weight[0] == pytest.approx(0.5)   # 2 d / margin
    assert a[0] == pytest.approx(-100.0 * 0.05)
    mask, a, weight = guard.held(np.array([0.95, -0.95]), v, np.array([50.0, 50.0]))
    assert mask.tolist() == [True, False]        # joint 2 is driven out of its limit
    assert weight[0] == 1.0 and a[0] == pytest.approx(-100.0 * 0.15)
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


@pytest.mark.slow          # scenario runs of 3-4 s: make test runs them, test-fast not
def test_unguarded_the_joint_runs_into_its_stop_and_the_robust_parts_wind_up(runs):
    for case in ("nominal", "proposed"):
        assert runs[case]["q"][:, 0].max() > UPPER - 1e-3
    assert np.abs(runs["proposed"]["d_hat"]).max() > 100.0      # measured 838 m/s^2
    assert _error(runs["proposed"])[-1, :3].max() > 1e-3        # still 9.6 mm off at 4 s


@pytest.mark.slow          # scenario runs of 3-4 s: make test runs them, test-fast not
def test_guarded_the_joint_stays_inside_and_the_proposed_case_comes_back(runs):
    for case in ("nominal_guarded", "proposed_guarded"):
        assert runs[case]["q"][:, 0].max() < UPPER - 0.01       # measured 0.022 twice
    p = runs["proposed_guarded"]
    assert np.abs(p["d_hat"]).max() < 0.01 * np.abs(runs["proposed"]["d_hat"]).max()
    assert _error(p)[-1, :3].max() < 1e-4                       # measured 0.018 mm
    # The hold's weight grows from 0: the torque as smooth as without it (chatter: the mean
    # |change a tick|, 0.0037 N m against the unguarded nominal's 0.0058; stepped: 0.35).
    for case in ("nominal_guarded", "proposed_guarded"):
        assert case_metrics(runs[case])["chatter_Nm_per_step"] < 2 * case_metrics(
            runs["nominal"])["chatter_Nm_per_step"]
    # Until the first hold (the joint in its margin) nothing differs.
    first = int(np.argmax(runs["proposed"]["q"][:, 0] > UPPER - MARGIN))
    assert first > 50
    np.testing.assert_allclose(p["x"][:first], runs["proposed"]["x"][:first], atol=1e-9)


@pytest.mark.slow          # scenario runs of 3-4 s: make test runs them, test-fast not
def test_the_run_reports_the_hold_and_the_axis_the_task_yields_on(runs):
    rep = case_metrics(runs["nominal_guarded"])["limit_hold"]
    assert rep["joints"] == ["shoulder_pan_joint"] and rep["yielded"] == ["y"]
    g = runs["nominal_guarded"]
    entered = g.t[int(np.argmax(g["q"][:, 0] > UPPER - MARGIN))]     # into the margin
    assert rep["t"] == pytest.approx(entered, abs=1.5e-3) and rep["ticks"] > 10
    assert case_metrics(runs["fused"])["limit_hold"]["yielded"] == ["y"]
    assert "limit_hold" not in case_metrics(runs["nominal"])         # unguarded: no such log
    line = limit_hold_note(runs["nominal_guarded"])
    assert "held shoulder_pan_joint inside its margin from t = 0.06" in line
    assert "yielded on y " in line


@pytest.mark.slow          # scenario runs of 3-4 s: make test runs them, test-fast not
def test_the_fused_form_holds_as_the_blocks_do(runs):
    f, b = runs["fused"], runs["proposed_guarded"]
    np.testing.assert_allclose(f["q"], b["q"], rtol=0, atol=1e-8)
    np.testing.assert_allclose(f["d_hat"], b["d_hat"], rtol=0, atol=1e-6)


@pytest.mark.slow          # scenario runs of 3-4 s: make test runs them, test-fast not
def test_on_a_redundant_arm_the_other_joints_keep_the_task():
    """scenarios/fr3_joint_limit.yaml (the FR3's posture pulls joint 7 past its limit; a 3-D
    task on 7 joints) with a margin of 0.025 rad: the null space alone lets joint 7 to 3.0434
    rad, the hold keeps it at 3.0374, and the hand as it is without any guard."""
    from drake_imp.control.config import LimitsConfig
    exp = load_experiment(REPO / "scenarios" / "fr3_joint_limit.yaml")
    out = {}
    for name, limits in (("free", None), ("nullspace", LimitsConfig(position_margin=0.025,
                                                                    hold=False)),
                         ("hold", LimitsConfig(position_margin=0.025))):
        s = copy.deepcopy(exp.cases["guarded"])
        s.robot.driver.reflexes = None
        s.controller.limits = limits
        out[name] = run_case(s, "guarded")
    upper = 3.0508
    assert out["hold"]["q"][:, 6].max() < out["nullspace"]["q"][:, 6].max() - 0.002
    assert out["hold"]["q"][:, 6].max() < upper - 0.01
    rep = case_metrics(out["hold"])["limit_hold"]
    assert rep["joints"] == ["joint7"] and rep["yielded"] == [] and rep["ticks"] > 100
    assert rep["max_yield_mps2"] < 1e-9
    assert np.abs(out["hold"]["x"] - out["free"]["x"]).max() < 0.1e-3     # measured 0.029 mm
    assert "the other joints kept the task" in limit_hold_note(out["hold"])


def test_the_robot_loop_logs_the_hold_too():
    """The same guarded case in the robot loop (lockstep with the station over memq://):
    its log has the hold, and limit_hold names the joint and the axis as run does."""
    from drake_imp.apps.robot_io import lockstep_in_process
    s = load_experiment(REPO / "scenarios" / "ur5_pan_limit.yaml",
                        duration=0.6).cases["nominal_guarded"]
    r, _ = lockstep_in_process(s, "panda")
    rep = limit_hold_report(r)
    assert rep["joints"] == ["shoulder_pan_joint"] and rep["yielded"] == ["y"]
    assert rep["t"] == pytest.approx(0.067, abs=0.01)
    assert r["q"][:, 0].max() < UPPER - 0.01
