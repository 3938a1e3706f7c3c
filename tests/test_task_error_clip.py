"""The task-error clip (controller.limits.task_error): by hand, then on the paper arm a
0.1 m step of the reference against the clipped ideal e'' + B e' + K sat_c(e) = 0, integrated
here by RK4 (K = 400, B = 40, c = 2 cm), with and without a disturbance, in both forms."""
import numpy as np
import pytest
from conftest import scenario

from drake_imp.control.control_math import clip_reference
from drake_imp.sim.scenario import ScenarioError
from drake_imp.sim.simulate import run_case

GOAL = [0.08, -0.06]            # a 0.1 m step from the paper arm's start, (0, 0)
CLIP = 0.02
PROPOSED = "dob: {}, ismc: {}"                  # the paper's DOB and ISMC (d_max 92)
DISTURBED = "disturbance: {type: sinusoid, amplitude: 100.0}\n"


def clipped_ideal(t, e0, c, K=400.0, B=40.0, dt=1e-5):
    """e(t) of e'' = -B e' - K clip(e, -c, c) per axis from e(0) = e0, e'(0) = 0 (RK4)."""
    def f(e, v):
        return v, -B * v - K * np.clip(e, -c, c)
    e, v, now, out = np.array(e0, dtype=float), np.zeros(len(e0)), 0.0, []
    for ti in t:
        while now < ti - 1e-12:
            k1 = f(e, v)
            k2 = f(e + dt / 2 * k1[0], v + dt / 2 * k1[1])
            k3 = f(e + dt / 2 * k2[0], v + dt / 2 * k2[1])
            k4 = f(e + dt * k3[0], v + dt * k3[1])
            e = e + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            v = v + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            now += dt
        out.append(e.copy())
    return np.array(out)


def step(controller: str = "", extra: str = ""):
    return run_case(scenario(f"duration: 1.0\nreference: {{type: setpoint, position: {GOAL}}}\n"
                             f"controller: {{{controller}}}\n{extra}"))


def test_the_clip_moves_only_the_reference_positions_too_far_from_the_hand():
    x = np.array([0.0, 1.0, 0.5])
    ref = np.array([0.3, 0.99, -0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    out = clip_reference(x, ref, np.array([0.1, 0.1, 0.2]))
    assert out[:3] == pytest.approx([0.1, 0.99, 0.3])        # x - sat_c(x - x_d)
    assert out[1] == ref[1] and np.array_equal(out[3:], ref[3:])     # within: to the bit
    assert clip_reference(x, ref, 0.1)[2] == pytest.approx(0.4)       # one value, all axes


@pytest.fixture(scope="module")
def runs():
    return {"plain": step(), "clipped": step(f"limits: {{task_error: {CLIP}}}"),
            "clipped_proposed": step(f"limits: {{task_error: {CLIP}}}, {PROPOSED}", DISTURBED),
            "clipped_impedance": step(f"limits: {{task_error: {CLIP}}}", DISTURBED)}


def _error(r):
    return r["x"] - r["xd"]


def _peak_speed(r):
    return np.linalg.norm(r["xdot"], axis=1).max()


def test_a_clipped_step_follows_the_saturated_spring_and_its_speed_is_bounded(runs):
    r = runs["clipped"]
    e = _error(r)
    assert e[0] == pytest.approx([-0.08, 0.06], abs=1e-9)
    dev = np.abs(e - clipped_ideal(r.t, e[0], CLIP)).max()
    assert dev < 0.5e-3, f"max |e - e_ideal| = {dev:.2e} m"     # measured 0.20 mm
    # While clipped, each axis closes at about K c / B = 0.2 m/s (the step unclipped:
    # 0.1 w / e = 0.74 m/s at its peak).
    assert _peak_speed(r) < 0.3 < 0.7 < _peak_speed(runs["plain"])
    assert np.abs(e[-1]).max() < 1e-5                           # and it still arrives


def test_the_proposed_controller_keeps_the_clipped_response_under_a_disturbance(runs):
    """The ISMC's surface integrates the clipped error (z2' = K sat_c(e) + B e'), so it holds
    the clipped nominal; the plain impedance's spring, bounded by K c = 8 m/s^2, loses the
    hand to 100 sin t N m."""
    r = runs["clipped_proposed"]
    e = _error(r)
    dev = np.abs(e - clipped_ideal(r.t, e[0], CLIP)).max()
    assert dev < 1e-3, f"max |e - e_ideal| = {dev:.2e} m"       # measured 0.45 mm
    assert np.abs(_error(runs["clipped_impedance"])).max() > 0.1


def test_a_clip_that_never_acts_changes_nothing():
    loose = step("limits: {task_error: 1.0}")
    plain = step("limits: {}")
    assert np.array_equal(loose["x"], plain["x"]) and np.array_equal(loose["tau"],
                                                                      plain["tau"])


def test_the_fused_form_clips_as_the_blocks_do(runs):
    fused = step(f"limits: {{task_error: {CLIP}}}, {PROPOSED}, implementation: fused",
                 DISTURBED)
    blocks = runs["clipped_proposed"]
    np.testing.assert_allclose(fused["xd"], blocks["xd"], rtol=0, atol=1e-12)   # x_d as sent
    np.testing.assert_allclose(fused["x"], blocks["x"], rtol=0, atol=1e-8)


@pytest.mark.parametrize("controller, says", [
    ("limits: {task_error: [0.01, 0.01, 0.01]}", "limits.task_error: needs 1 or 2 values"),
    ("limits: {task_error: 0.0}", "limits.task_error"),
    ("limits: {task_error: 0.01}, impedance: {tank: {}}", "cannot be combined with"),
])
def test_a_bad_clip_is_refused_naming_the_key(controller, says):
    with pytest.raises(ScenarioError, match=r"limits\.task_error") as err:
        scenario(f"controller: {{{controller}}}\n")
    assert says in str(err.value) and "\n" not in str(err.value)
