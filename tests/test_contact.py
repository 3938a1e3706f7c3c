"""Contact with the environment, the F/T sensor, and force-aware DOB / ISMC."""
import numpy as np
import pytest
from conftest import REPO, scenario
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator

from drake_imp.sim.diagram import build_diagram
from drake_imp.sim.reference import minimum_jerk
from drake_imp.sim.robot import make_controller_model
from drake_imp.sim.scenario import ScenarioError, load_experiment
from drake_imp.sim.schema import robot_description
from drake_imp.sim.simulate import run_case
from drake_imp.sim.systems.ft_sensor import contact_wrench_on_robot

WALL = REPO / "scenarios/contact_wall.yaml"
PUSH = REPO / "scenarios/push_compliance.yaml"
K = 400.0


def task_inertia(s, q) -> np.ndarray:
    """Lambda(q) = (J A^-1 J^T)^-1 on x, y from the (exact) model, at the logged q."""
    plant, ctx = make_controller_model(robot_description(s.robot))
    plant.SetPositions(ctx, q)
    J = plant.CalcJacobianTranslationalVelocity(
        ctx, JacobianWrtVariable.kV, plant.GetFrameByName(s.robot.end_effector_frame),
        np.zeros(3), plant.world_frame(), plant.world_frame())[:2]
    return np.linalg.inv(J @ np.linalg.solve(plant.CalcMassMatrix(ctx), J.T))


def test_minimum_jerk_reference():
    x0, x1 = np.array([0.0, 1.0]), np.array([0.1, 0.4])
    assert np.array_equal(minimum_jerk(0.2, x0, x1, 0.5, 1.5)[0], x0)
    x, v, a = minimum_jerk(1.0, x0, x1, 0.5, 1.5)
    np.testing.assert_allclose(x, 0.5 * (x0 + x1))            # symmetric profile
    np.testing.assert_allclose(v, 1.875 * (x1 - x0))           # peak speed 15/8 d / T
    np.testing.assert_allclose(a, 0.0, atol=1e-12)
    h = 1e-6
    xp, vp, _ = minimum_jerk(0.8 + h, x0, x1, 0.5, 1.5)
    xm, vm, _ = minimum_jerk(0.8 - h, x0, x1, 0.5, 1.5)
    np.testing.assert_allclose(minimum_jerk(0.8, x0, x1, 0.5, 1.5)[1], (xp - xm) / (2 * h),
                               rtol=1e-6)
    np.testing.assert_allclose(minimum_jerk(0.8, x0, x1, 0.5, 1.5)[2], (vp - vm) / (2 * h),
                               rtol=1e-5)
    assert np.array_equal(minimum_jerk(3.0, x0, x1, 0.5, 1.5)[0], x1)


def test_sensor_holds_the_force_the_plant_applied_over_the_last_period():
    s = load_experiment(WALL).cases["impedance"]
    loop = build_diagram(s)
    sim = Simulator(loop.diagram)
    ctx = sim.get_mutable_context()
    plant = loop.plant
    plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), s.robot.initial_positions)
    sim.AdvanceTo(1.3)                                          # in contact since ~1.0 s
    sensor = loop.systems["ft_sensor"]
    ee = plant.GetFrameByName("ee")
    T = s.controller.period
    for k in range(5):
        pc = plant.GetMyContextFromRoot(ctx)
        p_WE = plant.CalcPointsPositions(pc, ee, np.zeros(3), plant.world_frame())[:, 0]
        w, *_ = contact_wrench_on_robot(plant.get_contact_results_output_port().Eval(pc),
                                       ee.body().index(), p_WE)
        assert np.linalg.norm(w[3:]) > 10.0                      # really pushing
        sim.AdvanceTo(ctx.get_time() + T)
        held = sensor.GetOutputPort("external_wrench").Eval(sensor.GetMyContextFromRoot(ctx))
        np.testing.assert_allclose(held, w[3:5], rtol=1e-12, atol=1e-12)
        # ... and not the force of the step that starts now.
        pc = plant.GetMyContextFromRoot(ctx)
        w_next, *_ = contact_wrench_on_robot(plant.get_contact_results_output_port().Eval(pc),
                                            ee.body().index(), p_WE)
        assert not np.allclose(held, w_next[3:5], rtol=1e-9, atol=0)


@pytest.mark.slow
def test_wall_contact_force_and_force_aware_robust_control():
    exp = load_experiment(WALL)
    imp = run_case(exp.cases["impedance"], "impedance")
    # Plain impedance: the steady wall force is Lambda(q) K (x_d - x), the matrix product.
    F = -imp["f_ext"][-1]                                        # robot on the wall
    L = task_inertia(exp.cases["impedance"], imp["q"][-1])
    e = imp["xd"][-1] - imp["x"][-1]
    assert np.linalg.norm(F - L @ (K * e)) <= 1e-3 * np.linalg.norm(F)   # measured 1.6e-4
    assert np.linalg.norm(F - np.diag(L) * K * e) > 0.1 * np.linalg.norm(F)   # scalar: 58 %
    assert 15 < F[0] < 30 and abs(imp["x"][-1, 1]) > 0.03        # 22 N; slid 4.8 cm
    # The naive DOB cancels the contact force: >= 10x.
    naive = run_case(exp.cases["dob_naive"], "dob_naive")
    touching = imp.t >= 2.0
    f_imp = np.linalg.norm(imp["f_ext"][touching], axis=1).mean()
    assert np.linalg.norm(naive["f_ext"][touching], axis=1).mean() >= 10 * f_imp   # 3.7 kN
    # Force-aware proposed under 30 sin t at every joint: the impedance force and position.
    aware = run_case(exp.cases["proposed_aware_dist"], "proposed_aware_dist")
    assert np.abs(aware["ft_wrench"][:, 3:] - imp["ft_wrench"][:, 3:]).max() <= 1.0   # 0.71 N
    assert np.linalg.norm(aware["x"] - imp["x"], axis=1).max() <= 1e-3             # 0.45 mm


def test_contact_runs_are_deterministic():
    s = load_experiment(WALL, duration=1.3).cases["proposed_aware_dist"]
    a, b = run_case(s), run_case(s)
    assert np.abs(a["f_ext"]).max() > 10.0
    for key in ("x", "f_ext", "tau", "penetration"):
        assert np.array_equal(a[key], b[key]), key


def test_force_awareness_needs_a_sensor():
    with pytest.raises(ScenarioError, match="controller.external_force: needs a force sensor"):
        scenario("controller: {dob: {}, external_force: {dob: true}}\n")


def push_runs():
    exp = load_experiment(PUSH)
    return exp, {c: run_case(s, c) for c, s in exp.cases.items()}


@pytest.mark.slow
def test_measured_push_compliance():
    exp, runs = push_runs()
    Fv = np.array([10.0, 5.0])
    t0 = 0.5
    # Target inertia M_d = 2 kg: M_d e'' + M_d B e' + M_d K e = F, critically damped step.
    r = runs["target_inertia"]
    e = r["x"] - r["xd"]
    offset = Fv / (2.0 * K)
    np.testing.assert_allclose(e[-1], offset, rtol=0.01)
    tau = np.maximum(r.t - t0 - 0.001, 0.0)        # the sensor reports F one period later
    ideal = np.outer(1 - (1 + 20 * tau) * np.exp(-20 * tau), offset)
    assert np.abs(e - ideal).max() <= 0.05 * np.abs(offset).max()
    # Natural inertia: the offset is (Lambda K)^-1 F.
    n = runs["natural"]
    L = task_inertia(exp.cases["natural"], n["q"][-1])
    expected = np.linalg.solve(L * K, Fv)
    np.testing.assert_allclose(n["x"][-1] - n["xd"][-1], expected, rtol=0.01)
    # A naive DOB rejects the push instead.
    naive = runs["dob_naive"]
    assert np.linalg.norm(naive["x"][-1] - naive["xd"][-1]) < 0.1 * np.linalg.norm(expected)


@pytest.mark.slow
def test_panda_table_force_aware_keeps_the_impedance_force_with_friction():
    from drake_imp.sim.robot import example_robot_data_root
    if example_robot_data_root() is None:
        pytest.skip("example-robot-data is not installed")
    exp = load_experiment(REPO / "scenarios/panda_table.yaml", duration=3.0)
    runs = {c: run_case(exp.cases[c], c) for c in
            ("impedance", "proposed_naive_dist", "proposed_aware_dist")}
    imp, aware, naive = (runs[c] for c in ("impedance", "proposed_aware_dist",
                                           "proposed_naive_dist"))
    pressing = imp.t >= 1.0
    f_imp = np.linalg.norm(imp["ft_wrench"][pressing, 3:], axis=1)
    assert f_imp.min() > 5.0                                     # in contact, ~16 N
    tangential = np.abs(imp["ft_wrench"][pressing, 3]).max()
    assert tangential > 1.0                                      # friction while sliding
    assert np.abs(aware["ft_wrench"][:, 3:] - imp["ft_wrench"][:, 3:]).max() <= 1.0   # 0.84 N
    assert np.linalg.norm(aware["x"][:, :3] - imp["x"][:, :3], axis=1).max() <= 5e-4
    assert np.linalg.norm(naive["ft_wrench"][pressing, 3:], axis=1).mean() >= 10 * f_imp.mean()


def test_sensor_noise_and_low_pass():
    """The F/T reading of a measured 10 N push: held noise of the given std, reproducible;
    a first-order low-pass follows F (1 - exp(-(t - t0) / tau))."""
    base = load_experiment(PUSH, duration=0.8).cases["natural"]
    base.disturbance = base.disturbance[:1]                   # the push only
    base.controller.dob = base.controller.ismc = None
    base.controller.external_force.dob = base.controller.external_force.ismc = False
    noisy = load_experiment(PUSH, duration=0.8).cases["natural"]
    noisy.disturbance, noisy.controller = base.disturbance, base.controller
    noisy.robot.ft_sensor.noise_std = [0.5]
    noisy.robot.ft_sensor.seed = 4
    a, b = run_case(noisy), run_case(noisy)
    assert np.array_equal(a["f_ext"], b["f_ext"])
    on = a.t > 0.6
    residual = a["f_ext"][on] - a["ft_wrench"][on][:, 3:5]
    assert residual.std() == pytest.approx(0.5, rel=0.1) and abs(residual.mean()) < 0.05
    filtered = load_experiment(PUSH, duration=0.8).cases["natural"]
    filtered.disturbance, filtered.controller = base.disturbance, base.controller
    filtered.robot.ft_sensor.time_constant = 0.02
    r = run_case(filtered)
    t = r.t - 0.501                                           # first reading of the push
    ideal = np.where(t >= 0, 10.0 * (1 - np.exp(-(np.maximum(t, 0) + 0.001) / 0.02)), 0.0)
    assert np.abs(r["f_ext"][:, 0] - ideal).max() < 1e-9     # exact: alpha = 1 - exp(-T/tau)
