"""DOB, ISMC and the proposed controller: against known disturbances and the nominal loop."""
import numpy as np
import pytest
from conftest import REPO, scenario
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    Adder,
    ConstantVectorSource,
    LinearSystem,
    LogVectorOutput,
    Sine,
    ZeroOrderHold,
)

from drake_imp.control.blocks.dob import DisturbanceObserver, make_disturbance_observer
from drake_imp.control.blocks.ismc import IntegralSlidingMode
from drake_imp.control.blocks.tracking_error import make_tracking_error
from drake_imp.control.control_math import (
    DiscreteQFilter,
    ismc_control,
    operational_space_acceleration,
    operational_space_torque,
    task_space_terms_reference,
)
from drake_imp.sim.robot import make_controller_model
from drake_imp.sim.scenario import load_experiment
from drake_imp.sim.simulate import run_case
from drake_imp.studies.dmax import dmax_study

T = 0.001


def expm_taylor(A, terms=40):
    """exp(A) by scaling and squaring of a Taylor series (independent of the Q-filter code)."""
    k = max(0, int(np.ceil(np.log2(max(np.abs(A).sum(1).max(), 1e-16)))) + 1)
    As = A / 2 ** k
    E, term = np.eye(len(A)), np.eye(len(A))
    for i in range(1, terms):
        term = term @ As / i
        E = E + term
    for _ in range(k):
        E = E @ E
    return E


@pytest.mark.parametrize("order,tau", [(2, 0.005), (3, 0.002), (4, 0.01)])
def test_q_filter_is_the_exact_zoh_discretisation(order, tau):
    """[Phi Gamma] from exp([[A, B], [0, 0]] T) of the chain of lags, and unity DC gain."""
    A = (np.diag(np.ones(order - 1), -1) - np.eye(order)) / tau
    B = np.zeros(order)
    B[0] = 1 / tau
    aug = np.zeros((order + 1, order + 1))
    aug[:order, :order], aug[:order, order] = A, B
    E = expm_taylor(aug * T)
    q = DiscreteQFilter.design(tau, order, T)
    np.testing.assert_allclose(q.Phi, E[:order, :order], atol=1e-13)
    np.testing.assert_allclose(q.Gamma, E[:order, order], atol=1e-13)
    dc = np.linalg.solve(np.eye(order) - q.Phi, q.Gamma)[-1]
    assert dc == pytest.approx(1.0, abs=1e-12)


DOBS = {"python": lambda tau: DisturbanceObserver(2, tau, 2, T),
        "drake_primitives": lambda tau: make_disturbance_observer(2, tau, 2, T)}


def double_integrator_harness(d_source, tau=0.005, duration=0.2, u_amp=(0.3, -0.2),
                              dob_kind="python"):
    """Continuous x'' = u + d (2 axes), u a 1 kHz zero-order-held sinusoid; the DOB reads the
    velocity and the applied u. Returns (t, d_hat, d)."""
    b = DiagramBuilder()
    m = 2
    A = np.block([[np.zeros((m, m)), np.eye(m)], [np.zeros((m, m)), np.zeros((m, m))]])
    Bm = np.vstack([np.zeros((m, m)), np.eye(m)])
    C = np.hstack([np.zeros((m, m)), np.eye(m)])
    plant = b.AddSystem(LinearSystem(A, Bm, C, np.zeros((m, m))))
    u_src = b.AddSystem(Sine(np.array(u_amp), np.array([5.0, 7.0]), np.zeros(m), m))
    zoh = b.AddSystem(ZeroOrderHold(T, m))
    add = b.AddSystem(Adder(2, m))
    dist = b.AddSystem(d_source)
    dob = b.AddSystem(DOBS[dob_kind](tau))
    b.Connect(u_src.get_output_port(0), zoh.get_input_port())
    b.Connect(zoh.get_output_port(), add.get_input_port(0))
    b.Connect(dist.get_output_port(0), add.get_input_port(1))
    b.Connect(add.get_output_port(), plant.get_input_port())
    b.Connect(plant.get_output_port(), dob.GetInputPort("task_velocity"))
    b.Connect(zoh.get_output_port(), dob.GetInputPort("u_applied"))
    log_hat = LogVectorOutput(dob.GetOutputPort("disturbance_estimate"), b, T)
    log_d = LogVectorOutput(dist.get_output_port(0), b, T)
    sim = Simulator(b.Build())
    sim.get_mutable_integrator().set_maximum_step_size(T / 4)
    sim.get_mutable_integrator().set_target_accuracy(1e-10)
    sim.Initialize()
    sim.AdvanceTo(duration)
    ctx = sim.get_context()
    lh, ld = log_hat.FindLog(ctx), log_d.FindLog(ctx)
    return lh.sample_times(), lh.data().T, ld.data().T


@pytest.mark.parametrize("kind", sorted(DOBS))
def test_dob_converges_to_a_known_constant_disturbance(kind):
    tau = 0.005
    d = np.array([3.0, -1.5])
    t, d_hat, _ = double_integrator_harness(ConstantVectorSource(d), tau, dob_kind=kind)
    after = t >= 10 * tau
    assert np.all(np.abs(d_hat[after] - d) <= 0.01 * np.abs(d))
    assert np.abs(d_hat[0]).max() == 0.0          # no information at t = 0


@pytest.mark.parametrize("kind", sorted(DOBS))
@pytest.mark.parametrize("omega", [5.0, 30.0, 100.0])
def test_dob_frequency_response_matches_q(omega, kind):
    """d = sin(w t): d_hat's gain and phase vs d match Q(jw) = 1/(jw tau + 1)^2 with no extra
    sampling delay: the acceleration averaged over the last step lags by T/2, but the exact
    ZOH filter step treats that average as the input over that same step, which cancels it
    (measured: phase error < 1e-3 rad up to 100 rad/s)."""
    tau = 0.005
    src = Sine(np.ones(2), np.full(2, omega), np.zeros(2), 2)
    t, d_hat, d = double_integrator_harness(src, tau, duration=0.2 + 6 * np.pi / omega,
                                            dob_kind=kind)
    keep = t >= 0.15
    basis = np.stack([np.sin(omega * t[keep]), np.cos(omega * t[keep])], 1)
    coef, *_ = np.linalg.lstsq(basis, d_hat[keep, 0], rcond=None)
    H = complex(coef[0], coef[1])                  # d_hat = Re(H e^{j w t}) / j -> a + jb
    Q = 1 / (1j * omega * tau + 1) ** 2
    expected = Q
    assert abs(H) == pytest.approx(abs(expected), rel=0.01)
    assert np.angle(H / expected) == pytest.approx(0.0, abs=0.01)


def test_ismc_control_law():
    s = np.array([3.0, 4.0])
    np.testing.assert_allclose(ismc_control(s, 10.0), [-6.0, -8.0])
    np.testing.assert_allclose(ismc_control(np.zeros(2), 10.0), [0.0, 0.0])
    np.testing.assert_allclose(ismc_control(s, 10.0, boundary_layer=50.0), [-0.6, -0.8])
    np.testing.assert_allclose(ismc_control(s, 10.0, boundary_layer=1.0), [-6.0, -8.0])


def test_tracking_error_system():
    err = make_tracking_error(2)
    ctx = err.CreateDefaultContext()
    err.GetInputPort("task_state").FixValue(ctx, [0.3, -0.2, 1.5, 0.7])
    err.GetInputPort("reference").FixValue(ctx, [0.1, 0.1, -0.5, 0.2, 9.0, 9.0])
    np.testing.assert_allclose(err.GetOutputPort("error_state").Eval(ctx), [0.2, -0.3, 2.0, 0.5])


def test_sliding_variable_starts_exactly_at_zero():
    """FixValue a nonzero initial error; after the initialization event s(0) = 0 exactly,
    and z = -e_z(0)."""
    ismc = IntegralSlidingMode([400.0, 400.0], [40.0, 40.0], d_max=50.0, period=T)
    ctx = ismc.CreateDefaultContext()
    ismc.GetInputPort("error_state").FixValue(ctx, [0.2, -0.3, 2.0, 0.5])
    s_before = ismc.GetOutputPort("sliding_variable").Eval(ctx).copy()
    ismc.ExecuteInitializationEvents(ctx)
    np.testing.assert_array_equal(ismc.GetOutputPort("sliding_variable").Eval(ctx), [0.0, 0.0])
    np.testing.assert_array_equal(ismc.GetOutputPort("u_ismc").Eval(ctx), [0.0, 0.0])
    # z(0) = -e_z(0), e = x - x_d = (0.2, -0.3), e' = (2.0, 0.5)
    np.testing.assert_allclose(ctx.get_discrete_state(0).get_value(), [-0.2, 0.3, -2.0, -0.5])
    assert np.abs(s_before).max() > 0.1           # before initialization it was not zero


def test_sliding_variable_update_is_the_integral_of_the_error_dynamics():
    """One tick: z[k+1] = z[k] - T A_z e_z[k], checked with CalcForcedDiscreteVariableUpdate."""
    ismc = IntegralSlidingMode([400.0, 100.0], [40.0, 20.0], d_max=50.0, period=T)
    ctx = ismc.CreateDefaultContext()
    ismc.GetInputPort("error_state").FixValue(ctx, [0.2, -0.3, 2.0, 0.5])
    z = np.array([0.01, 0.02, -0.03, 0.04])
    ctx.SetDiscreteState(0, z)
    e = np.array([0.2, -0.3, 2.0, 0.5])
    zdot = -np.array([e[2], e[3], -400 * e[0] - 40 * e[2], -100 * e[1] - 20 * e[3]])
    update = ismc.EvalUniquePeriodicDiscreteUpdate(ctx)
    np.testing.assert_allclose(update.get_value(0), z + T * zdot, atol=1e-15)


def test_whole_loop_starts_on_the_surface():
    s = scenario("duration: 0.05\ncontroller: {ismc: {d_max: 50}}\n"
                 "robot: {initial_velocities: [0.3, -0.2, 0.1, 0, 0, 0, 0, 0.5]}\n"
                 "reference: {type: setpoint, position: [0.2, 0.1]}\n")
    r = run_case(s)
    np.testing.assert_array_equal(r["s"][0], [0.0, 0.0])
    assert np.linalg.norm(r["x"][0] - r["xd"][0]) > 0.2   # with a real initial error


@pytest.mark.parametrize("d_max,phi", [
    (92.0, 0.1),      # phi > d_max T: no discrete chattering
    (15.0, 0.0),      # unit vector: band d_max T / B = 0.4 mm
])
def test_ismc_without_disturbance_keeps_the_nominal_response(d_max, phi):
    """No disturbance: s stays near 0, so the ISMC case is the nominal response. With pure
    unit-vector control the discrete loop chatters in a band |s2| <= d_max T, which lets e
    wander by up to about d_max T / B (2.3 mm for d_max = 92 at 1 kHz, measured 1.5 mm), hence
    the two settings checked here."""
    text = "duration: 5.0\n"
    nominal = run_case(scenario(text))
    r = run_case(scenario(text + f"controller: {{ismc: {{d_max: {d_max}, "
                                 f"boundary_layer: {phi}}}}}\n"))
    dev = np.linalg.norm(r["x"] - nominal["x"], axis=1)
    assert dev.max() < 0.5e-3
    assert np.linalg.norm(r["s"], axis=1).max() <= 1.05 * d_max * T   # quasi-sliding band


def test_dob_estimates_the_true_task_disturbance_in_the_loop():
    """Against J A^-1 tau_dist of the simulated plant (ground truth the controller never sees)."""
    s = scenario("duration: 2.0\ndisturbance: {amplitude: 100.0}\n"
                 "controller: {dob: {time_constant: 0.005}, "
                 "nullspace: {dob_time_constant: 0.005}}\n")
    r = run_case(s)
    keep = r.t > 0.05
    err = np.linalg.norm(r["d_hat"][keep] - r["d_true"][keep], axis=1)
    size = np.linalg.norm(r["d_true"][keep], axis=1)
    assert size.max() > 100.0                         # a substantial disturbance
    assert np.sqrt(np.mean(err ** 2)) < 0.02 * np.sqrt(np.mean(size ** 2))


@pytest.mark.slow
def test_proposed_controller_recovers_the_exact_model_response_under_model_error():
    """30% heavier model links and a phantom 1 kg payload, no disturbance: PD impedance
    deviates by over 10 mm from the exact-model response, DOB + ISMC by under 2 mm."""
    exp = load_experiment(REPO / "scenarios/model_error.yaml", duration=8.0)
    exact = run_case(exp.cases["exact_model"], "exact_model")
    devs = {}
    for case in ("impedance", "proposed"):
        r = run_case(exp.cases[case], case)
        devs[case] = np.linalg.norm(r["x"] - exact["x"], axis=1)
    assert devs["impedance"].max() > 10e-3
    assert devs["proposed"].max() < 2e-3
    assert np.sqrt(np.mean(devs["proposed"] ** 2)) < 0.3e-3


def test_joint_dob_estimates_the_injected_joint_acceleration():
    """In the loop, d_hat_q converges to A^-1 tau_dist of the true plant (rad/s^2)."""
    s = scenario("duration: 1.0\ndisturbance: {amplitude: 100.0}\n"
                 "controller: {nullspace: {dob_time_constant: 0.005}}\n")
    r = run_case(s)
    plant, ctx = make_controller_model(s.robot.urdf, s.robot.gravity)   # exact, = the plant
    keep = np.flatnonzero(r.t > 0.05)[::10]
    err, size = [], []
    for k in keep:
        plant.SetPositions(ctx, r["q"][k])
        truth = np.linalg.solve(plant.CalcMassMatrix(ctx), r["tau_dist"][k])
        err.append(np.linalg.norm(r["d_hat_q"][k] - truth))
        size.append(np.linalg.norm(truth))
    assert np.max(size) > 100.0
    assert np.sqrt(np.mean(np.square(err))) < 0.02 * np.sqrt(np.mean(np.square(size)))


def test_operational_space_acceleration_gives_the_textbook_torque():
    """A q''_cmd + C q' + g = J^T Lambda (u - J'q') + C q' + g + N^T A a_null, and the
    null-space part does not reach the task: J q''_cmd = u - J'q'."""
    rng = np.random.default_rng(4)
    R = rng.normal(size=(8, 8))
    M = R @ R.T + np.eye(8)
    J = rng.normal(size=(2, 8))
    u, Jdv, a0, bias = rng.normal(size=2), rng.normal(size=2), rng.normal(size=8), \
        rng.normal(size=8)
    terms = task_space_terms_reference(M, J)
    qdd = operational_space_acceleration(terms, u, Jdv, a0)
    np.testing.assert_allclose(M @ qdd + bias,
                               operational_space_torque(J, terms, u, Jdv, bias, M @ a0),
                               atol=1e-9)
    np.testing.assert_allclose(J @ qdd, u - Jdv, atol=1e-10)


@pytest.mark.slow
def test_proposed_controller_keeps_the_nominal_response_on_the_paper_experiment():
    """Figs. 2-3: 40 s Lissajous, 500 sin t at all joints; DOB + ISMC with d_max <= 100."""
    exp = load_experiment(REPO / "scenarios/paper_fig2_3.yaml")
    proposed = exp.cases["proposed"]
    assert proposed.controller.ismc.d_max <= 100 and proposed.controller.dob is not None
    assert proposed.duration == 40.0 and proposed.disturbance[0].amplitude == [500.0]
    nominal = run_case(exp.cases["nominal"], "nominal")
    impedance = run_case(exp.cases["impedance"], "impedance")
    for case in ("proposed", "proposed_bl"):
        r = run_case(exp.cases[case], case)
        dev = np.linalg.norm(r["x"] - nominal["x"], axis=1)
        assert dev.max() <= 2e-3, case
        assert np.sqrt(np.mean(dev ** 2)) <= 0.5e-3, case
    dev_imp = np.linalg.norm(impedance["x"] - nominal["x"], axis=1)
    assert dev_imp.max() > 1.0


@pytest.mark.slow
def test_dob_lowers_the_needed_ismc_gain_by_90_percent():
    exp = load_experiment(REPO / "scenarios/paper_fig2_3.yaml", duration=1.0)
    study = dmax_study(exp.cases["proposed"], exp.cases["nominal"], threshold=0.01)
    assert study.with_dob.max_dev_m < 0.01 and study.without_dob.max_dev_m < 0.01
    assert study.reduction >= 0.90
    # The gain without DOB must cover the whole task-space disturbance (~2000 m/s^2 here).
    assert study.without_dob.d_max > 500.0
