"""Real actuators and plant-side model errors: torque limits, anti-windup, friction, payload."""
import numpy as np
import pytest
from conftest import OCTAGON, REPO, scenario
from pydrake.multibody.tree import BodyIndex
from test_controller import paper_plant, torque_at_rest

from drake_imp import ControllerConfig, ModelConfig, NullspaceConfig, RobustImpedanceController
from drake_imp.control.blocks.ismc import IntegralSlidingMode
from drake_imp.control.blocks.torque_limits import TorqueLimiter
from drake_imp.sim.diagram import build_diagram
from drake_imp.sim.robot import example_robot_data_root, make_controller_model
from drake_imp.sim.scenario import ScenarioError, load_experiment
from drake_imp.sim.simulate import run_case
from drake_imp.sim.systems.disturbance import DisturbanceSource
from drake_imp.sim.systems.joint_friction import JointFriction, friction_torque

needs_erd = pytest.mark.skipif(example_robot_data_root() is None,
                               reason="example-robot-data is not installed")


def test_torque_limiter_clips_and_flags():
    lim = TorqueLimiter([10.0, 2.0, 5.0])
    ctx = lim.CreateDefaultContext()
    lim.GetInputPort("joint_torque_raw").FixValue(ctx, [12.0, -1.0, -7.5])
    np.testing.assert_array_equal(lim.GetOutputPort("joint_torque").Eval(ctx), [10, -1, -5])
    np.testing.assert_array_equal(lim.GetOutputPort("saturation").Eval(ctx), [1, 0, 1])
    assert lim.GetOutputPort("saturated").Eval(ctx)[0] == 1.0
    lim.GetInputPort("joint_torque_raw").FixValue(ctx, [9.0, 2.0, 0.0])
    assert lim.GetOutputPort("saturated").Eval(ctx)[0] == 0.0


@pytest.mark.parametrize("mode", ["none", "freeze", "reset"])
def test_ismc_anti_windup_modes(mode):
    """On a clipped sample: none integrates, freeze holds z, reset re-seats s = 0."""
    K, B, T = [400.0], [40.0], 0.001
    ismc = IntegralSlidingMode(K, B, 10.0, 0.0, T, anti_windup=mode)
    ctx = ismc.CreateDefaultContext()
    e = np.array([0.01, 0.2])
    ismc.GetInputPort("error_state").FixValue(ctx, e)
    z0 = np.array([0.3, -0.4])
    ctx.SetDiscreteState(z0)
    if mode != "none":
        ismc.GetInputPort("saturated").FixValue(ctx, [1.0])
    z1 = ismc.EvalUniquePeriodicDiscreteUpdate(ctx).get_value()
    A = np.array([[0, 1], [-400, -40]])
    expected = {"none": z0 - T * A @ e, "freeze": z0, "reset": -e - T * A @ e}[mode]
    np.testing.assert_allclose(z1, expected, rtol=1e-14)
    if mode == "reset":         # s[k+1] with e unchanged = -T A e: the surface restarts at 0
        np.testing.assert_allclose(e + z1, -T * A @ e, atol=1e-15)


def test_joint_friction_system_is_the_formula():
    f = JointFriction(3, viscous=[1.0, 2.0, 0.5], coulomb=0.7, stribeck_velocity=0.02)
    ctx = f.CreateDefaultContext()
    v = np.array([0.5, -0.01, 0.0])
    f.get_input_port().FixValue(ctx, np.concatenate([np.zeros(3), v]))
    tau = f.get_output_port().Eval(ctx)
    np.testing.assert_allclose(tau, [-(0.5 + 0.7 * np.tanh(25)), -(-0.02 + 0.7 * np.tanh(-0.5)),
                                     0.0], rtol=1e-14)
    np.testing.assert_allclose(tau, friction_torque(v, np.array([1, 2, 0.5]), 0.7, 0.02))


def test_noise_is_reproducible_and_held_per_period():
    a = DisturbanceSource(4, "noise", std=2.0, seed=7, period=0.001)
    b = DisturbanceSource(4, "noise", std=2.0, seed=7, period=0.001)
    c = DisturbanceSource(4, "noise", std=2.0, seed=8, period=0.001)
    for t in (0.0, 0.0004, 0.0123, 1.7):
        np.testing.assert_array_equal(a.torque(t), b.torque(t))
        assert not np.array_equal(a.torque(t), c.torque(t))
    np.testing.assert_array_equal(a.torque(0.0120), a.torque(0.01299))      # held over T
    samples = np.array([a.torque(k * 1e-3) for k in range(4000)])
    assert samples.std() == pytest.approx(2.0, rel=0.05) and abs(samples.mean()) < 0.1


def test_noise_disturbance_runs_are_bit_identical():
    text = ("duration: 0.5\ndisturbance: [{type: noise, std: 20.0, seed: 3}, "
            "{type: sinusoid, amplitude: 50.0}]\ncontroller: {dob: {}, ismc: {}}\n")
    a, b = run_case(scenario(text)), run_case(scenario(text))
    assert np.array_equal(a["x"], b["x"]) and np.array_equal(a["tau"], b["tau"])
    c = run_case(scenario(text.replace("seed: 3", "seed: 4")))
    assert not np.array_equal(a["x"], c["x"])
    # The logged disturbance is the sum of both terms.
    d = a["tau_dist"] - 50.0 * np.sin(a.t)[:, None]
    assert 15 < d.std() < 25


def test_wrench_disturbance_is_estimated_as_lambda_inverse_f():
    """A 20 N push on the hand (unmeasured): the DOB estimate converges to the task
    acceleration it causes, J A^-1 J^T F = Lambda^-1 F, computed here from the logged q."""
    s = scenario("duration: 0.6\ncontroller: {dob: {}}\ndisturbance: {type: wrench, force: "
                 "[20.0, -10.0, 0.0], start: 0.1}\nreference: {type: setpoint, position: "
                 "[0.0, 0.0]}\n")
    r = run_case(s)
    plant, ctx = make_controller_model(s.robot.urdf, s.robot.gravity)
    plant.SetPositions(ctx, r["q"][-1])
    from pydrake.multibody.tree import JacobianWrtVariable
    J = plant.CalcJacobianTranslationalVelocity(ctx, JacobianWrtVariable.kV,
                                                plant.GetFrameByName("ee"), np.zeros(3),
                                                plant.world_frame(), plant.world_frame())
    expected = J[:2] @ np.linalg.solve(plant.CalcMassMatrix(ctx), J.T @ [20.0, -10.0, 0.0])
    np.testing.assert_allclose(r["d_hat"][-1], expected, rtol=1e-3)
    np.testing.assert_allclose(r["d_true"][-1], expected, rtol=1e-6)
    assert np.all(r["wrench"][r.t < 0.1 - 1e-9] == 0) and r["wrench"][-1, 3] == 20.0


def test_mass_scale_by_link_and_com_offset_change_only_that_link():
    """Gravity torque of the last joint at rest: m8 g (0.5 + dx) cos(sum q) scaled by the
    link's mass scale (the hand-derived rod; other links do not act on joint 8)."""
    q = np.asarray(OCTAGON) + 0.1
    base = ControllerConfig(nullspace=NullspaceConfig(posture=list(q)))
    tau0 = torque_at_rest(RobustImpedanceController(paper_plant(), base), q)
    assert tau0[7] == pytest.approx(9.81 * 0.5 * np.cos(q.sum()), rel=1e-9)
    plant = paper_plant()
    bodies = [plant.get_body(BodyIndex(i)).name() for i in range(1, plant.num_bodies())]
    scales = [1.0] * len(bodies)
    scales[bodies.index("link8")] = 1.5
    cfg = ControllerConfig(nullspace=NullspaceConfig(posture=list(q)), model=ModelConfig(
        mass_scale=scales, com_offset={"link8": [0.2, 0.0, 0.0]}))
    tau = torque_at_rest(RobustImpedanceController(plant, cfg), q)
    assert tau[7] == pytest.approx(1.5 * 9.81 * 0.7 * np.cos(q.sum()), rel=1e-9)
    # YAML: mass_scale by link name.
    s = scenario("controller: {model: {mass_scale: {link8: 1.5}}}\n")
    assert s.controller.model.mass_scale[bodies.index("link8")] == 1.5
    assert sum(s.controller.model.mass_scale) == len(bodies) + 0.5
    with pytest.raises(ScenarioError, match="controller.model.mass_scale.link9: no link"):
        scenario("controller: {model: {mass_scale: {link9: 1.5}}}\n")


def test_no_limits_means_no_limiter_blocks():
    """Without torque_limits the controller is the one the paper runs are regression-checked
    on (test_regression)."""
    loop = build_diagram(scenario("controller: {dob: {}, ismc: {}}\n"))
    names = {s.get_name() for s in loop.controller.GetSystems()}
    assert "torque_limits" not in names and "applied_acceleration" not in names
    assert "tau_raw" not in loop.signals


@needs_erd
def test_urdf_torque_limits_resolve_and_bad_ones_are_refused():
    exp = load_experiment(REPO / "scenarios/panda_saturation.yaml", duration=0.1)
    assert exp.cases["proposed"].controller.torque_limits == [87.0] * 4 + [12.0] * 3
    with pytest.raises(ScenarioError, match=r"controller.torque_limits: needs 1 or 8"):
        scenario("controller: {torque_limits: [1, 2]}\n")
    with pytest.raises(ScenarioError, match="the URDF gives no <limit effort>"):
        scenario("controller: {torque_limits: urdf}\n")       # the paper arm has none


def _pulse_runs():
    exp = load_experiment(REPO / "scenarios/panda_saturation.yaml", duration=4.0)
    return {c: run_case(exp.cases[c], c) for c in
            ("nominal", "impedance", "proposed", "proposed_no_aw", "proposed_freeze")}


def _settle_after(r, nominal, t_end: float, tol: float = 1e-3) -> float:
    """Seconds after t_end until the position deviation stays below tol (inf: never)."""
    dev = np.linalg.norm(r["x"][:, :3] - nominal["x"][:, :3], axis=1)
    after = np.flatnonzero((r.t >= t_end) & (dev >= tol))
    if len(after) == 0:
        return 0.0
    return np.inf if after[-1] == len(r.t) - 1 else float(r.t[after[-1] + 1] - t_end)


@needs_erd
@pytest.mark.slow
def test_pulse_with_and_without_anti_windup():
    runs = _pulse_runs()
    nominal, aw, raw = runs["nominal"], runs["proposed"], runs["proposed_no_aw"]
    limits = np.array([87.0] * 4 + [12.0] * 3)
    # The plant never receives more than the limits (Drake's net_actuation port).
    for r in runs.values():
        assert np.all(np.abs(r["tau_net"]) <= limits + 1e-9)
        np.testing.assert_array_equal(r["tau_net"], r["tau"])
    assert np.any(aw["saturated"] > 0.5)                     # the pulse does saturate
    assert np.abs(aw["tau_raw"]).max() > 2 * 87.0
    # With anti-windup: back within 1 mm in 0.6 s, joint rates <= 10 rad/s, |d_hat| bounded
    # on the linear axes [m/s^2] (measured 0.34 s, 9.9 rad/s, 57 m/s^2).
    rec_aw = _settle_after(aw, nominal, 2.5)
    assert rec_aw <= 0.6
    assert np.abs(aw["v"]).max() <= 10.0
    peak_aw = np.linalg.norm(aw["d_hat"][:, :3], axis=1).max()
    assert peak_aw <= 100.0
    # The rotation axes follow the true disturbance (no windup): within 1.5x of J A^-1 tau.
    assert (np.linalg.norm(aw["d_hat"][:, 3:], axis=1).max()
            <= 1.5 * np.linalg.norm(aw["d_true"][:, 3:], axis=1).max())
    # Without: the DOB winds up >= 10x and the loop recovers more slowly (here: never).
    assert np.linalg.norm(raw["d_hat"][:, :3], axis=1).max() >= 10 * peak_aw
    assert _settle_after(raw, nominal, 2.5) > rec_aw
    # Freezing the ISMC integral instead of re-seating it recovers more slowly (measured
    # 1.0 s against 0.34 s).
    assert _settle_after(runs["proposed_freeze"], nominal, 2.5) > rec_aw


@needs_erd
@pytest.mark.slow
def test_friction_and_payload_are_rejected_by_the_proposed_controller():
    exp = load_experiment(REPO / "scenarios/panda_friction_payload.yaml", duration=5.0)
    runs = {c: run_case(exp.cases[c], c) for c in ("nominal", "impedance", "proposed")}
    dev = {c: np.linalg.norm(runs[c]["x"][:, :3] - runs["nominal"]["x"][:, :3], axis=1).max()
           for c in ("impedance", "proposed")}
    assert dev["proposed"] < 1e-3                      # measured 0.10 mm
    assert dev["impedance"] >= 10 * dev["proposed"]    # measured 13 mm
    assert np.abs(runs["proposed"]["tau_friction"]).max() > 1.0     # friction did act


@needs_erd
def test_plant_side_effort_limits_clamp_like_a_real_drive():
    """robot.effort_limits: urdf with no controller limits: the controller's command exceeds
    the limits during the pulse, Drake's plant applies at most the limits."""
    exp = load_experiment(REPO / "scenarios/panda_saturation.yaml", duration=2.3)
    s = exp.cases["impedance"]
    s.controller.torque_limits = None
    s.robot.effort_limits = "urdf"
    r = run_case(s)
    limits = np.array([87.0] * 4 + [12.0] * 3)
    assert np.abs(r["tau_raw"]).max(axis=0)[3] > 87.0            # demanded more ...
    assert np.all(np.abs(r["tau_net"]) <= limits + 1e-9)         # ... the drive gave less
    assert not np.any(r["saturated"])                            # the controller did not clip
