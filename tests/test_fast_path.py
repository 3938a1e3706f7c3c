"""The fast implementation computes the same physics as the straightforward one."""
import numpy as np
import pytest
from conftest import REPO

from drake_imp.control.control_math import (
    DiscreteQFilter,
    impedance_command,
    impedance_gain_matrix,
    spd_inverse,
    task_space_terms,
    task_space_terms_reference,
)
from drake_imp.sim.scenario import load_experiment
from drake_imp.sim.simulate import run_case


@pytest.mark.parametrize("case", ["proposed_bl", "impedance"])
def test_fast_trajectory_equals_the_straightforward_computation(case):
    """C++ primitives + closed-form Lambda vs Python LeafSystems + Cholesky/eigen Lambda.

    (Not the pure unit-vector case: -d_max s2/|s2| is discontinuous at s2 = 0, so round-off
    differences of 1e-16 in s2 change the control and grow to ~1e-9 m in 0.4 s; measured.)"""
    s = load_experiment(REPO / "scenarios/paper_fig2_3.yaml", duration=0.5).cases[case]
    fast = run_case(s, case, implementation="fast")
    ref = run_case(s, case, implementation="reference")
    assert np.abs(fast["x"] - fast["xd"]).max() > 1e-3         # a non-trivial motion
    np.testing.assert_allclose(fast["x"], ref["x"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast["tau"], ref["tau"], rtol=1e-9, atol=1e-6)


def test_fast_setpoint_and_step_disturbance_paths_agree():
    text = ("duration: 0.3\nreference: {type: setpoint, position: [0.2, -0.1]}\n"
            "robot: {initial_velocities: [0.3, -0.2, 0.1, 0, 0, 0.2, 0, 0.5]}\n"
            "disturbance: {type: step, value: 20.0, start: 0.1}\n"
            "controller: {dob: {}, ismc: {d_max: 30, boundary_layer: 0.03}}\n")
    s = load_experiment(text=text).cases["main"]
    a = run_case(s, implementation="fast")
    b = run_case(s, implementation="reference")
    np.testing.assert_allclose(a["x"], b["x"], rtol=0, atol=1e-9)
    assert np.all(a["tau_dist"][a.t < 0.1 - 1e-9] == 0) and np.all(a["tau_dist"][-1] == 20.0)


def test_closed_form_lambda_matches_the_reference_and_guards_singularity():
    rng = np.random.default_rng(3)
    for _ in range(20):
        R = rng.normal(size=(8, 8))
        M = R @ R.T + 0.5 * np.eye(8)
        J = rng.normal(size=(2, 8))
        a, b = task_space_terms(M, J), task_space_terms_reference(M, J)
        np.testing.assert_allclose(a.Lambda, b.Lambda, rtol=1e-9)
        np.testing.assert_allclose(a.Jbar, b.Jbar, rtol=1e-9, atol=1e-12)
        tau0 = rng.normal(size=8)
        np.testing.assert_allclose(a.project_null(tau0), b.NT @ tau0, atol=1e-10)
    # Rank-deficient G: eigenvalues are floored at w_max / 1e4, so Lambda stays bounded.
    G = np.array([[1.0, 1.0], [1.0, 1.0]])
    L = spd_inverse(G)
    assert np.isfinite(L).all() and np.linalg.eigvalsh(L).max() == pytest.approx(1e4 / 2)


def test_impedance_gain_matrix_is_the_impedance_law():
    rng = np.random.default_rng(0)
    K, B = np.array([400.0, 100.0]), np.array([40.0, 20.0])
    x, xd, xdd, r, rd, rdd = (rng.normal(size=2) for _ in range(6))
    D = impedance_gain_matrix(K, B)
    np.testing.assert_allclose(D @ np.concatenate([x, xd, r, rd, rdd]),
                               impedance_command(x, xd, r, rd, rdd, K, B), atol=1e-12)


def test_observer_matrices_reproduce_the_filter_steps():
    q = DiscreteQFilter.design(0.005, 3, 0.001)
    Ad, Bv, Bu, Cd, Dd = q.observer_matrices(2)
    rng = np.random.default_rng(1)
    xi = np.zeros((3, 2))
    v_prev, u_prev = np.zeros(2), np.zeros(2)
    x = np.zeros(3 * 2 + 4)
    for _ in range(50):
        v, u = rng.normal(size=2), rng.normal(size=2)
        xi_new = q.step(xi, (v - v_prev) / 0.001 - u_prev)
        np.testing.assert_allclose(Cd @ x + Dd @ v, xi_new[-1], rtol=1e-9, atol=1e-9)
        x = Ad @ x + Bv @ v + Bu @ u
        xi, v_prev, u_prev = xi_new, v, u
        np.testing.assert_allclose(x[:6], xi.ravel(), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("known", [False, True])
@pytest.mark.parametrize("phi", [0.0, 0.02])
def test_fast_ismc_steps_like_the_python_one(known, phi):
    """The fast ISMC (C++ LinearSystem integral + one Python output) against the plain
    IntegralSlidingMode, tick by tick on random error states (and known accelerations):
    s(0) = 0 exactly in both, then equal to round-off (the integral is summed differently)."""
    from drake_imp.control.blocks.ismc import IntegralSlidingMode, make_integral_sliding_mode
    fast = make_integral_sliding_mode([400.0, 100.0], [40.0, 20.0], 50.0, phi, 0.001,
                                      known_acceleration=known)
    ref = IntegralSlidingMode([400.0, 100.0], [40.0, 20.0], 50.0, phi, 0.001,
                              known_acceleration=known)
    cf, cr = fast.CreateDefaultContext(), ref.CreateDefaultContext()
    rng = np.random.default_rng(0)

    def inputs():
        e, w = rng.normal(size=4), rng.normal(size=2)
        for system, ctx in ((fast, cf), (ref, cr)):
            system.GetInputPort("error_state").FixValue(ctx, e)
            if known:
                system.GetInputPort("known_acceleration").FixValue(ctx, w)

    def outputs(system, ctx):
        return np.concatenate([system.GetOutputPort("sliding_variable").Eval(ctx),
                               system.GetOutputPort("u_ismc").Eval(ctx)])

    inputs()
    fast.ExecuteInitializationEvents(cf)
    ref.ExecuteInitializationEvents(cr)
    integral = fast.GetSubsystemByName("integral")
    ic = integral.GetMyMutableContextFromRoot(cf)
    for k in range(50):
        a, b = outputs(fast, cf), outputs(ref, cr)
        if k == 0:
            np.testing.assert_array_equal(a, 0.0)
            np.testing.assert_array_equal(b, 0.0)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        update = ref.EvalUniquePeriodicDiscreteUpdate(cr)
        for g in range(update.num_groups()):
            cr.SetDiscreteState(g, update.get_value(g))
        ic.SetDiscreteState(integral.EvalUniquePeriodicDiscreteUpdate(ic).get_value())
        inputs()
    assert np.abs(a).max() > 0.1                  # a non-trivial surface


def test_fast_actuator_is_the_textbook_operational_space_torque():
    """[tau; q''_cmd] of the fast actuator (shared A^-1, regrouped null-space term, posture on
    the whole state) = J^T Lambda (u - J'q') + C q' + g + N^T (tau_0 - A d_hat) and
    A^-1 (tau - C q' - g), from the reference math (Cholesky Lambda, textbook formula)."""
    from drake_imp.control.blocks.task_space_actuator import make_task_space_actuator
    from drake_imp.control.blocks.task_state import compute_task_dynamics
    from drake_imp.control.control_math import operational_space_torque
    from drake_imp.sim.robot import make_controller_model
    plant, ctx = make_controller_model(REPO / "models/planar_8link.urdf", [0, -9.81, 0])
    rng = np.random.default_rng(4)
    q0 = rng.normal(size=8)
    kp, kd = rng.uniform(1, 5, 8), rng.uniform(0.1, 1, 8)
    act = make_task_space_actuator(8, 2, posture=q0, stiffness=kp, damping=kd, joint_dob=True)
    actx = act.CreateDefaultContext()
    from drake_imp.control.blocks.task_state import ModelScratch
    for _ in range(5):
        state = np.concatenate([q0 + rng.normal(scale=4.0, size=8), rng.normal(size=8)])
        d = compute_task_dynamics(plant, ctx, plant.GetFrameByName("ee"), slice(0, 2), state,
                                  scratch=ModelScratch(plant))
        ref = compute_task_dynamics(plant, ctx, plant.GetFrameByName("ee"), slice(0, 2),
                                    state, reference_math=True)
        u, dhat = rng.normal(size=2), rng.normal(size=8)
        act.GetInputPort("task_dynamics").FixValue(actx, d)
        act.GetInputPort("u_command").FixValue(actx, u)
        act.GetInputPort("joint_acceleration_disturbance_estimate").FixValue(actx, dhat)
        e = np.clip(state[:8] - q0, -np.pi, np.pi)          # the posture error saturates
        tau0 = -kp * e - kd * state[8:]
        tau = operational_space_torque(ref.J, ref.terms, u, ref.Jdot_v, ref.bias,
                                       tau0 - ref.M @ dhat)
        np.testing.assert_allclose(act.GetOutputPort("joint_torque").Eval(actx), tau,
                                   rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(act.GetOutputPort("joint_acceleration_command").Eval(actx),
                                   np.linalg.solve(ref.M, tau - ref.bias), rtol=1e-8,
                                   atol=1e-8)


def test_fast_bias_carries_only_the_compensated_damping(tmp_path):
    """The fast task model's C q' + g (one inverse dynamics with the context's force elements)
    = CalcBiasTerm - gravity + D_comp q', with D_comp the URDF damping where it is
    compensated and 0 elsewhere (the context's joint damping is set to exactly that)."""
    import re

    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    from drake_imp.control.blocks.task_state import TaskSpaceModel
    text = (REPO / "models/planar_8link.urdf").read_text()
    for j, D in (("joint2", 3.0), ("joint5", 0.7)):
        text = re.sub(rf'(<joint name="{j}"[^>]*>)', rf'\1<dynamics damping="{D}"/>', text)
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(text, "urdf")
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    comp = np.zeros(8)
    comp[4] = 0.7                                  # joint5 compensated, joint2 left out
    model = TaskSpaceModel(plant, ctx, "ee", ["x", "y"], damping=comp)
    mctx = model.CreateDefaultContext()
    state = np.concatenate([np.linspace(-2, 1, 8), np.linspace(0.5, -0.5, 8)])
    model.get_input_port().FixValue(mctx, state)
    d = model.dynamics(mctx)
    check = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(check, state)
    expected = (plant.CalcBiasTerm(check) - plant.CalcGravityGeneralizedForces(check)
                + comp * state[8:])
    np.testing.assert_allclose(d.bias, expected, rtol=1e-12, atol=1e-12)
    # Not what the URDF's own damping would give: the force elements of a default context
    # carry D = 3.0 on joint2 as well.
    from pydrake.multibody.tree import MultibodyForces_
    forces = MultibodyForces_[float](plant)
    plant.CalcForceElementsContribution(check, forces)
    urdf = plant.CalcInverseDynamics(check, np.zeros(8), forces)
    assert abs((urdf - d.bias)[1] - 3.0 * state[9]) < 1e-9 and abs(3.0 * state[9]) > 0.1


def test_spd_inverse_of_larger_matrices_floors_only_when_ill_conditioned():
    """m >= 3: the plain inverse when tr(G) tr(G^-1) <= max_condition, else the eigenvalue
    floor of the diagonally scaled G; both against the eigen-decomposition formula."""
    rng = np.random.default_rng(5)

    def floored(G, c=1e4):
        d = 1.0 / np.sqrt(np.diag(G))
        w, V = np.linalg.eigh(G * np.outer(d, d))
        return (V / np.maximum(w, w[-1] / c)) @ V.T * np.outer(d, d)

    for cond in (10.0, 1e3, 1e6, 1e9):
        Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
        G = (Q * np.geomspace(1.0, 1.0 / cond, 6)) @ Q.T
        np.testing.assert_allclose(spd_inverse(G), floored(G), rtol=1e-8,
                                   atol=1e-8 * np.abs(floored(G)).max())
    d = np.sqrt(np.diag(G))
    assert np.linalg.eigvalsh(spd_inverse(G) * np.outer(d, d)).max() == pytest.approx(
        1e4 / np.linalg.eigvalsh(G * np.outer(1 / d, 1 / d)).max(), rel=1e-6)


def test_spd_inverse_is_exact_for_axes_of_other_units_and_a_light_wrist():
    """An SPD G whose condition number (1e5) comes from the scale of its axes, not from a
    loss of rank (the FR3's J A^-1 J^T at its start posture: m/s^2 per N against rad/s^2 per
    N m through a flange of 1e-4 kg m^2), is inverted exactly; a rank-deficient one is still
    floored."""
    rng = np.random.default_rng(7)
    Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    C = (Q * np.geomspace(1.0, 0.2, 6)) @ Q.T              # well conditioned (cond 5)
    S = np.diag([0.3, 0.3, 0.3, 40.0, 40.0, 9000.0]) ** 0.5
    G = S @ C @ S
    assert np.linalg.cond(G) > 1e4
    np.testing.assert_allclose(spd_inverse(G) @ G, np.eye(6), atol=1e-9)
    singular = S @ (Q[:, :5] @ Q[:, :5].T) @ S            # rank 5
    assert np.isfinite(spd_inverse(singular)).all()


def test_dob_reading_the_state_equals_the_dob_reading_the_velocity():
    """make_disturbance_observer(state_port=...) (x' selected by its matrices) gives the same
    estimate as the observer fed x' (bitwise: the zero columns add exact zeros)."""
    from drake_imp.control.blocks.dob import make_disturbance_observer
    a = make_disturbance_observer(2, 0.005, 2, 0.001)
    b = make_disturbance_observer(2, 0.005, 2, 0.001, state_port="task_state")
    ca, cb = a.CreateDefaultContext(), b.CreateDefaultContext()
    rng = np.random.default_rng(6)
    for _ in range(20):
        xs, u = rng.normal(size=4), rng.normal(size=2)
        a.GetInputPort("task_velocity").FixValue(ca, xs[2:])
        b.GetInputPort("task_state").FixValue(cb, xs)
        for sys_, c in ((a, ca), (b, cb)):
            sys_.GetInputPort("u_applied").FixValue(c, u)
        np.testing.assert_allclose(b.GetOutputPort("disturbance_estimate").Eval(cb),
                                   a.GetOutputPort("disturbance_estimate").Eval(ca),
                                   rtol=1e-14, atol=1e-14)
        for sys_, c in ((a, ca), (b, cb)):
            for sub in sys_.GetSystems():
                if sub.num_discrete_state_groups():
                    sc = sub.GetMyMutableContextFromRoot(c)
                    sc.SetDiscreteState(sub.EvalUniquePeriodicDiscreteUpdate(sc).get_value())


@pytest.mark.parametrize("path,case,duration", [
    ("scenarios/contact_wall.yaml", "proposed_aware_dist", 1.5),   # contact, force-aware
    ("scenarios/panda_saturation.yaml", "proposed", 2.6),          # clipping, ISMC reset
    ("scenarios/panda_saturation.yaml", "proposed_freeze", 2.6),   # clipping, ISMC freeze
    ("scenarios/panda_circle.yaml", "proposed", 0.5),              # 6-D task, null space
    ("scenarios/elbow_bump.yaml", "monitor_yield", 1.0),           # collision, yield
    ("scenarios/elbow_bump.yaml", "monitor_compliant", 1.0),       # collision, compliant
])
def test_fast_equals_reference_with_contact_limits_and_orientation(path, case, duration):
    """The fast path (shared A^-1, C++ ISMC integral or the combined Python ISMC under
    anti-windup, force-aware blocks on A^-1) against the reference math where the paper's
    case does not go: force-aware contact, torque saturation with both ISMC anti-windups,
    and the Panda's 6-D task."""
    from drake_imp.sim.robot import example_robot_data_root
    if "panda" in path and example_robot_data_root() is None:
        pytest.skip("example-robot-data is not installed")
    s = load_experiment(REPO / path, duration=duration).cases[case]
    fast = run_case(s, case, implementation="fast")
    ref = run_case(s, case, implementation="reference")
    if "contact" in path:
        assert np.abs(fast["f_ext"]).max() > 10.0                  # in contact
    if "saturation" in path:
        assert fast["saturated"].any()                              # clipped
    if "elbow" in path:
        assert fast["collision"].any() and ref["collision"].any()   # detected, reacting
    np.testing.assert_allclose(fast["x"], ref["x"], rtol=0, atol=1e-9)
    # The links' stiff contact (1e6 N/m) amplifies the two computations' round-off at the
    # impact: 3e-6 N m of 80 (measured); elsewhere 1e-6 holds.
    atol = 1e-5 if "elbow" in path else 1e-6
    np.testing.assert_allclose(fast["tau"], ref["tau"], rtol=1e-9, atol=atol)
    if "elbow" in path:
        assert np.array_equal(fast["collision"], ref["collision"])
