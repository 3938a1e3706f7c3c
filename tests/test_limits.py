"""The joint-limit guard (controller.limits): its acceleration by hand, and on
scenarios/fr3_joint_limit.yaml (a posture that pulls the FR3's wrist past its limit) the
joint kept inside with the guard, in its limit (or stopped by the robot's reflex) without,
and the hand as it was."""
import numpy as np
import pytest
from conftest import REPO

from drake_imp.control.control_math import limit_guard_acceleration
from drake_imp.results.metrics import case_metrics
from drake_imp.sim.scenario import load_experiment
from drake_imp.sim.simulate import run_case

UPPER_7 = 3.0508            # the FR3's joint 7, models/fr3/fr3.urdf


def test_the_guard_is_a_spring_a_margin_inside_each_limit_damped_on_the_way_in():
    lo, hi = np.array([-1.0, -1.0, -np.inf, -1.0]), np.array([1.0, 1.0, np.inf, 1.0])
    vmax = np.array([2.0, 2.0, 2.0, np.inf])
    kw = dict(lower=lo, upper=hi, velocity=vmax, margin=0.1, natural_frequency=10.0,
              velocity_fraction=0.5, velocity_damping=30.0)
    q = np.array([0.95, -0.97, 5.0, 0.0])
    v = np.array([0.2, 0.3, 0.0, 0.0])
    a = limit_guard_acceleration(q, v, **kw)
    assert a[0] == pytest.approx(-100.0 * 0.05 - 20.0 * 0.2)     # moving in: damped
    assert a[1] == pytest.approx(100.0 * 0.07)                   # moving out: spring only
    assert a[2] == 0.0 and a[3] == 0.0                           # no limit / outside the zone
    fast = limit_guard_acceleration(np.zeros(4), np.array([1.5, -1.2, 0.9, 9.0]), **kw)
    assert fast[0] == pytest.approx(-30.0 * 0.5) and fast[1] == pytest.approx(30.0 * 0.2)
    assert fast[2] == 0.0 and fast[3] == 0.0                     # below 0.5 v_max; no limit


def test_the_guards_idle_test_changes_nothing():
    """LimitGuard (the controller's form: None where every joint is outside its zones) is
    limit_guard_acceleration on 2,000 random states, near and inside the zones."""
    from drake_imp.control.control_math import LimitGuard
    lo, hi, vmax = -np.full(7, 2.0), np.full(7, 2.0), np.full(7, 2.6)
    guard = LimitGuard(lo, hi, vmax, 0.15, 20.0, 0.8, 50.0)
    rng = np.random.default_rng(1)
    active = 0
    for _ in range(2000):
        q, v = rng.uniform(-2.2, 2.2, 7), rng.uniform(-3.0, 3.0, 7)
        a = guard.acceleration(q, v)
        b = limit_guard_acceleration(q, v, lo, hi, vmax, 0.15, 20.0, 0.8, 50.0)
        assert (a is None and not b.any()) or np.array_equal(a, b)
        active += a is not None
        # The hold's test (controller.limits.hold), the same idle shortcut: its mask by hand.
        qdd = rng.uniform(-50.0, 50.0, 7)
        h = guard.held(q, v, qdd)
        mask = ((q > hi - 0.15) & (qdd > b)) | ((q < lo + 0.15) & (qdd < b))
        assert (h is None and not mask.any()) or np.array_equal(h[0], mask)
    assert 0 < active < 2000


@pytest.fixture(scope="module")
def runs():
    exp = load_experiment(REPO / "scenarios" / "fr3_joint_limit.yaml")
    out = {}
    for case, s in exp.cases.items():
        out[case] = run_case(s, case)
        s.robot.driver.reflexes = None
        out[f"{case}_free"] = run_case(s, case)
    return out


def test_without_the_guard_the_wrist_reaches_its_limit_or_the_robot_stops_it(runs):
    assert runs["unguarded_free"]["q"][:, 6].max() >= UPPER_7 - 1e-6      # the plant's stop
    rep = case_metrics(runs["unguarded"])["reflex"]
    assert rep is not None and (rep["name"], rep["joint"]) == ("joint_velocity_violation",
                                                               "joint7")


def test_with_the_guard_it_stays_inside_and_the_hand_does_not_notice(runs):
    g, u = runs["guarded"], runs["unguarded_free"]
    assert case_metrics(g)["reflex"] is None
    assert g["q"][:, 6].max() < UPPER_7 - 0.1
    away = u["q"][:, 6] < UPPER_7 - 0.15                # before the guard's zone
    first = int(np.argmin(away))
    assert first > 0 and np.array_equal(g["x"][:first], u["x"][:first])
    assert np.abs(g["x"] - u["x"]).max() < 1e-3         # the hand, through the null space
