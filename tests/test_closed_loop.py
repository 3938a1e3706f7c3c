"""Whole diagram, short simulations, against analytic impedance responses."""
import numpy as np
import pytest
from conftest import scenario

from drake_imp.sim.diagram import build_diagram
from drake_imp.sim.robot import make_controller_model
from drake_imp.sim.simulate import run_case

OMEGA = 20.0   # sqrt(K) for K = 400, B = 40 (critically damped)


def lissajous_ideal(t, xd_dot0):
    """e(t) of e'' + 40 e' + 400 e = 0 from e(0) = 0, e'(0) = -x_d'(0)."""
    return np.outer(t * np.exp(-OMEGA * t), -np.asarray(xd_dot0))


def step_ideal(t, e0):
    """e(t) from e(0) = e0, e'(0) = 0: e0 (1 + w t) exp(-w t)."""
    return np.outer((1 + OMEGA * t) * np.exp(-OMEGA * t), e0)


@pytest.mark.parametrize("plant", [
    "plant_config: {time_step: 0.001}",
    "plant_config: {time_step: 0.0}\n"
    "simulator_config: {integration_scheme: runge_kutta3, max_step_size: 0.001, accuracy: 1.0e-6}",
])
def test_undisturbed_lissajous_follows_the_ideal_impedance_response(plant):
    s = scenario(f"duration: 10.0\n{plant}\n")
    r = run_case(s)
    e = r["x"] - r["xd"]
    ideal = lissajous_ideal(r.t, [2.5 * 0.2, 2.5 * 0.37])
    dev = np.linalg.norm(e - ideal, axis=1)
    assert r.t[-1] == pytest.approx(10.0)
    assert np.abs(ideal).max() > 0.015          # a real transient: ~19 mm peak
    assert dev.max() < 1e-3, f"max |e - e_ideal| = {dev.max():.2e} m"


def _step_deviation(plant: str, goal) -> float:
    s = scenario(f"duration: 1.0\n{plant}\nreference: {{type: setpoint, position: "
                 f"[{goal[0]}, {goal[1]}]}}\n")
    r = run_case(s)
    e = r["x"] - r["xd"]
    assert np.linalg.norm(e[-1]) < 1e-4        # settled at the goal
    return np.linalg.norm(e - step_ideal(r.t, -np.asarray(goal)), axis=1).max()


@pytest.mark.parametrize("plant", [
    "plant_config: {time_step: 0.001}",
    "plant_config: {time_step: 0.0}\nsimulator_config: {integration_scheme: runge_kutta5, "
    "max_step_size: 0.001, accuracy: 1.0e-7}",
])
def test_setpoint_step_is_critically_damped(plant):
    """A 0.1 m step from rest follows e0 (1 + w t) exp(-w t) within 1 mm."""
    dev = _step_deviation(plant, [0.08, -0.06])
    assert dev < 1e-3, f"max |e - e_ideal| = {dev:.2e} m"


def test_residual_is_first_order_sampling_error():
    """What remains of the ideal response is the 1 kHz sampling: 10x faster control and
    plant step give ~10x less deviation (measured 0.6 mm -> 0.06 mm for a 0.1 m step)."""
    goal = [0.08, -0.06]
    slow = _step_deviation("plant_config: {time_step: 0.001}", goal)
    fast = _step_deviation("plant_config: {time_step: 0.0001}\ncontroller: {period: 0.0001}",
                           goal)
    assert 7.0 < slow / fast < 13.0


def test_plant_applies_the_logged_torque_in_the_same_step():
    """No sample offset between controller and discrete plant: v[k+1] - v[k] equals
    T A(q[k])^-1 (tau[k] + tau_dist[k] - C v - g) with the torque logged at tick k."""
    s = scenario("duration: 0.2\ndisturbance: {type: sinusoid, amplitude: 20.0}\n")
    r = run_case(s)
    plant, ctx = make_controller_model(s.robot.urdf, s.robot.gravity)
    T = s.controller.period
    worst_same, worst_shifted = 0.0, 0.0
    for k in range(5, 150, 7):
        plant.SetPositionsAndVelocities(ctx, np.concatenate([r["q"][k], r["v"][k]]))
        A = plant.CalcMassMatrix(ctx)
        bias = plant.CalcBiasTerm(ctx) - plant.CalcGravityGeneralizedForces(ctx)
        acc = (r["v"][k + 1] - r["v"][k]) / T
        same = np.linalg.solve(A, r["tau"][k] + r["tau_dist"][k] - bias)
        shifted = np.linalg.solve(A, r["tau"][k - 1] + r["tau_dist"][k] - bias)
        worst_same = max(worst_same, np.abs(acc - same).max())
        worst_shifted = max(worst_shifted, np.abs(acc - shifted).max())
    assert worst_same < 1e-6
    assert worst_shifted > 1e3 * worst_same     # the test can tell a one-step offset


def test_disturbance_breaks_the_plain_impedance():
    """500 sin t N m at all joints, no robust terms: "greatly affected", but finite."""
    s = scenario("duration: 4.0\ndisturbance: {type: sinusoid, amplitude: 500.0}\n")
    r = run_case(s)
    err = np.linalg.norm(r["x"] - r["xd"], axis=1)
    assert err.max() > 0.1
    assert all(np.all(np.isfinite(a)) for a in r.signals.values())
    np.testing.assert_allclose(r["tau_dist"][:, 3], 500 * np.sin(r.t), atol=1e-9)


def test_diagram_has_the_designed_systems_and_ports():
    loop = build_diagram(scenario("controller: {dob: {}, ismc: {}}\n"))
    names = {sys.get_name() for sys in loop.diagram.GetSystems()}
    assert {"plant", "controller", "reference", "disturbance"} <= names
    blocks = {sys.get_name() for sys in loop.controller.GetSystems()}
    assert {"task_model", "impedance_law", "ismc", "dob", "u_sum",
            "task_space_actuator"} <= blocks
    act = loop.controller.GetSubsystemByName("task_space_actuator")
    assert act.get_output_port(0).get_name() == "joint_torque"
    dob = loop.controller.GetSubsystemByName("dob")
    # No algebraic loop: d_hat does not depend on the command it corrects.
    assert not dob.HasDirectFeedthrough(dob.GetInputPort("u_applied").get_index(),
                                        dob.GetOutputPort("disturbance_estimate").get_index())


@pytest.mark.parametrize("plant", [
    # continuous plant, ZeroOrderHold on the torque
    "plant_config: {time_step: 0.0}\n"
    "simulator_config: {integration_scheme: runge_kutta3, max_step_size: 0.0005, accuracy: 1.0e-6}",
    # plant stepping twice per controller tick (ZeroOrderHold, one plant step of delay)
    "plant_config: {time_step: 0.0005}",
])
def test_proposed_controller_on_other_plant_discretisations(plant):
    """DOB + ISMC + joint DOB also reject 300 sin t with a continuous plant and with a plant
    that steps faster than the controller."""
    text = f"duration: 2.0\n{plant}\n"
    robust = ("disturbance: {amplitude: 300.0}\ncontroller: {dob: {}, ismc: {d_max: 60, "
              "boundary_layer: 0.1}, nullspace: {dob_time_constant: 0.005}}\n")
    nominal = run_case(scenario(text))
    r = run_case(scenario(text + robust))
    plain = run_case(scenario(text + "disturbance: {amplitude: 300.0}\n"))
    dev = np.linalg.norm(r["x"] - nominal["x"], axis=1)
    assert dev.max() < 1e-3, f"max dev {dev.max():.2e} m"      # measured 0.34-0.37 mm
    assert np.linalg.norm(plain["x"] - nominal["x"], axis=1).max() > 0.5
