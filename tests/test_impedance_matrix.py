"""Full stiffness and damping matrices, and per-axis gains in a frame of the impedance's own
(controller.impedance: stiffness / damping as m x m matrices, damping_ratio, frame): the closed
loop against the coupled error dynamics e'' = -K e - B e' integrated independently, with
fixed gains and with a schedule, in both forms of the controller; bad matrices refused."""
import math

import numpy as np
import pytest
from conftest import REPO, gantry

from drake_imp.control.config import ImpedanceConfig, impedance_axes
from drake_imp.control.control_math import impedance_command
from drake_imp.results.metrics import storage_function
from drake_imp.sim.scenario import ScenarioError, load_experiment
from drake_imp.sim.simulate import run_case

T = 0.001
GOAL = np.array([0.03, -0.02])
GANTRY = gantry("IMPEDANCE", name="gantry_matrix", duration=0.8)
K_FULL = np.array([[150.0, 60.0], [60.0, 80.0]])


def sqrtm_2x2(M):
    """The principal square root of a 2 x 2 SPD matrix in closed form (not by eigenvectors):
    sqrt(M) = (M + sqrt(det M) I) / sqrt(tr M + 2 sqrt(det M))."""
    s = math.sqrt(np.linalg.det(M))
    return (M + s * np.eye(2)) / math.sqrt(np.trace(M) + 2.0 * s)


def loop_by_hand(gains, steps):
    """e'' = -K_k e - B_k e' on the gantry's discretisation (semi-implicit Euler at T), from
    rest at 0 towards GOAL; gains(k) -> (K_k, B_k) as 2 x 2 matrices."""
    x, v, xs = np.zeros(2), np.zeros(2), []
    for k in range(steps):
        K, B = gains(k)
        xs.append(x.copy())
        v = v + T * (-K @ (x - GOAL) - B @ v)
        x = x + T * v
    return np.array(xs)


def runs(text):
    exp = load_experiment(text=text)
    out = {c: run_case(s, c) for c, s in exp.cases.items()}
    out.update({f"{c}_fused": run_case(s, c, implementation="fused")
                for c, s in exp.cases.items()})
    return out


def turned_frame_runs(extra: str):
    """(V, runs) of the gantry with per-axis gains along a frame V turned by 30 degrees, each
    axis's stiffness a 37 rad/s sinusoid (100 +- 40, 60 +- 20) smoothed over 10 ms, B from a
    damping ratio of 0.3; ``extra``: more impedance keys (flow YAML, after a comma)."""
    c, s_ = math.cos(math.pi / 6), math.sin(math.pi / 6)
    text = GANTRY.replace("IMPEDANCE", (
        f"{{stiffness: 100.0, damping: 4.0, frame: [[{c!r}, {-s_!r}], [{s_!r}, {c!r}]], "
        "schedule: {mean: [100.0, 60.0], amplitude: [40.0, 20.0], angular_frequency: 37.0, "
        f"time_constant: 0.01, damping_ratio: 0.3}}{extra}}}"))
    return np.array([[c, -s_], [s_, c]]), runs(text)


def test_a_stiffness_matrix_gives_the_coupled_error_dynamics_and_s_stays_zero():
    """K a full 2 x 2 SPD matrix (coupling x and y), B = 2 zeta sqrt(K) with zeta 0.7: the
    nominal and the proposed loop, blocks and fused, equal e'' = -K e - B e' integrated by
    hand to 1e-9 m; s stays within 1e-9 of 0; the response is coupled (y moves toward a goal
    where an uncoupled law would send it straight)."""
    r = runs(GANTRY.replace("IMPEDANCE", "{stiffness: [[150.0, 60.0], [60.0, 80.0]], "
                                         "damping_ratio: 0.7}"))
    B = 1.4 * sqrtm_2x2(K_FULL)
    xs = loop_by_hand(lambda k: (K_FULL, B), len(r["nominal"].t))
    for case in ("nominal", "proposed", "nominal_fused", "proposed_fused"):
        assert np.abs(r[case]["x"] - xs).max() <= 1e-9, case
    for case in ("proposed", "proposed_fused"):
        assert np.abs(r[case]["s"]).max() <= 1e-9, case
    diagonal = loop_by_hand(lambda k: (np.diag(np.diag(K_FULL)), np.diag(np.diag(B))),
                            len(xs))
    assert np.abs(xs - diagonal).max() > 1e-3          # the coupling is there


def test_a_schedule_in_a_frame_of_its_own_is_followed_exactly():
    """Per-axis gains along a frame turned by 30 degrees (impedance.frame, a 2 x 2 matrix),
    the stiffness of each of its axes a 37 rad/s sinusoid smoothed over 10 ms, B from a
    damping ratio: the loop equals e'' = -V K_k V^T e - V B_k V^T e' by hand to 1e-9 m, in
    both forms, and the ISMC's s stays within 1e-9 of 0."""
    V, r = turned_frame_runs("")
    a = T / (T + 0.01)
    K_s, Ks = np.array([100.0, 60.0]), []
    for k in range(len(r["nominal"].t)):
        K_s = K_s + a * (np.array([100.0, 60.0]) + np.array([40.0, 20.0]) *
                         np.sin(37.0 * k * T) - K_s)
        Ks.append(K_s.copy())
    xs = loop_by_hand(lambda k: (V @ np.diag(Ks[k]) @ V.T,
                                 V @ np.diag(0.6 * np.sqrt(Ks[k])) @ V.T), len(Ks))
    for case in ("nominal", "proposed", "nominal_fused", "proposed_fused"):
        assert np.abs(r[case]["x"] - xs).max() <= 1e-9, case
    for case in ("proposed", "proposed_fused"):
        assert np.abs(r[case]["s"]).max() <= 1e-9, case


def test_a_frame_by_rpy_equals_the_matrix_it_stands_for():
    """Per-axis gains in a frame given by roll-pitch-yaw are the matrix V diag(K) V^T with
    V = Rz(yaw) Ry(pitch) Rx(roll), on the position and the rotation axes alike; the law is
    u = x_d'' - V (B * V^T e') - V (K * V^T e)."""
    axes = ["x", "y", "z", "rx", "ry", "rz"]
    rpy = [0.3, -0.2, 1.1]
    imp = ImpedanceConfig(stiffness=[100.0, 200.0, 300.0, 10.0, 20.0, 30.0],
                          damping=[20.0, 28.0, 35.0, 6.0, 9.0, 11.0], frame={"rpy": rpy})
    got = impedance_axes(imp, axes)
    cr, sr = math.cos(rpy[0]), math.sin(rpy[0])
    cp, sp = math.cos(rpy[1]), math.sin(rpy[1])
    cy, sy = math.cos(rpy[2]), math.sin(rpy[2])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    R = Rz @ Ry @ Rx
    V = np.zeros((6, 6))
    V[:3, :3] = V[3:, 3:] = R
    assert np.abs(got.frame - V).max() < 1e-12
    Km, Bm = got.matrices()
    assert np.abs(Km - V @ np.diag(imp.stiffness) @ V.T).max() < 1e-9
    # The same impedance given as its matrix resolves to the same matrices.
    again = impedance_axes(ImpedanceConfig(stiffness=Km.tolist(), damping=Bm.tolist()), axes)
    K2, B2 = again.matrices()
    assert np.abs(K2 - Km).max() < 1e-9 and np.abs(B2 - Bm).max() < 1e-9
    rng = np.random.default_rng(0)
    x, xd, v, vd, ad = (rng.normal(size=6) for _ in range(5))
    u = impedance_command(x, v, xd, vd, ad, got.K, got.B, got.frame)
    assert np.abs(u - (ad - Bm @ (v - vd) - Km @ (x - xd))).max() < 1e-9


def test_the_tank_counts_energy_in_the_frames_axes():
    """A tank under a schedule in a frame turned by 30 degrees: the logged storage, and the
    one the metrics and figures compute, is V = 1/2 e'^T e' + 1/2 e^T (R diag(K) R^T) e of
    the logged motion at every tick (blocks and fused), which it is not with diag(K) in the
    task axes."""
    R, r = turned_frame_runs(", tank: {initial: 0.01, max: 0.05}")
    for case in ("nominal", "proposed", "nominal_fused", "proposed_fused"):
        x = r[case]
        e, ed = x["x"] - x["xd"], x["xdot"] - x["xd_dot"]
        Ks = [R @ np.diag(k) @ R.T for k in x["K"]]
        V = [0.5 * v @ v + 0.5 * q @ K @ q for v, q, K in zip(ed, e, Ks)]
        assert np.abs(x["storage"][:, 0] - V).max() <= 1e-9, case
        assert np.abs(storage_function(x) - V).max() <= 1e-9, case      # metrics, figures
        wrong = [0.5 * v @ v + 0.5 * q @ (k * q) for v, q, k in zip(ed, e, x["K"])]
        assert np.abs(x["storage"][:, 0] - wrong).max() > 1e-6, case


@pytest.mark.parametrize("impedance, key, words", [
    ("{stiffness: [[100.0, 10.0], [0.0, 100.0]]}", "impedance.stiffness", "symmetric"),
    ("{stiffness: [[100.0, 200.0], [200.0, 100.0]]}", "impedance.stiffness",
     "positive semidefinite"),
    ("{stiffness: [[100.0, 0.0, 0.0], [0.0, 100.0, 0.0], [0.0, 0.0, 1.0]]}",
     "impedance.stiffness", "2 x 2"),
    ("{stiffness: [[150.0, 60.0], [60.0, 80.0]], damping: [[20.0, 0.0], [0.0, 30.0]]}",
     "impedance.damping", "principal axes"),
    ("{stiffness: [[150.0, 60.0], [60.0, 80.0]], damping: [20.0, 30.0]}",
     "impedance.damping", "one value, a matrix"),
    ("{stiffness: [100.0, 50.0], frame: [[1.0, 0.5], [0.0, 1.0]]}", "impedance.frame",
     "orthonormal"),
    ("{stiffness: [100.0, 50.0], frame: {rpy: [0.0, 0.0, 0.3]}}", "impedance.frame",
     "turns x, y, z together"),
    ("{stiffness: [[150.0, 60.0], [60.0, 80.0]], frame: [[1.0, 0.0], [0.0, 1.0]]}",
     "impedance.frame", "its own frame"),
    ("{stiffness: [[150.0, .nan], [.nan, 80.0]]}", "impedance.stiffness", "finite"),
])
def test_a_bad_matrix_or_frame_is_refused_at_load_in_one_line(impedance, key, words):
    with pytest.raises(ScenarioError) as e:
        load_experiment(text=GANTRY.replace("IMPEDANCE", impedance))
    msg = str(e.value)
    assert f"controller.{key}" in msg and words in msg and "\n" not in msg, msg


@pytest.mark.slow
def test_the_panda_keeps_a_six_by_six_stiffness_under_disturbance():
    """scenarios/panda_stiffness_matrix.yaml (K = 100 I + 1500 a a^T on the position rows,
    a tilted 30 degrees in the x-z plane, B = 2 sqrt(K)): the nominal's position error obeys
    e'' + B e' + K e = 0 with those matrices (B by the closed-form 2 x 2 root), to 0.5 % of
    |K e|, and not with their diagonals; under the disturbances and the 15 % heavy model the
    proposed case stays within 0.5 mm of it, plain impedance at least 20 times further."""
    from drake_imp.sim.robot import example_robot_data_root
    if example_robot_data_root() is None:
        pytest.skip("example-robot-data is not installed")
    exp = load_experiment(REPO / "scenarios" / "panda_stiffness_matrix.yaml")
    r = {c: run_case(exp.cases[c], c) for c in ("nominal", "impedance", "proposed")}
    a = np.array([math.cos(math.pi / 6), 0.0, math.sin(math.pi / 6)])
    K = 100.0 * np.eye(3) + 1500.0 * np.outer(a, a)
    B = np.diag([0.0, 20.0, 0.0])
    B[np.ix_([0, 2], [0, 2])] = 2.0 * sqrtm_2x2(K[np.ix_([0, 2], [0, 2])])
    n = r["nominal"]
    e, ed = n["x"][:, :3] - n["xd"][:, :3], n["xdot"][:, :3] - n["xd_dot"][:, :3]
    edd = np.diff(ed, axis=0) / T

    def residual(K_, B_):
        return np.abs(edd + ed[:-1] @ B_.T + e[:-1] @ K_.T).max()
    scale = np.abs(e @ K.T).max()
    assert residual(K, B) <= 5e-3 * scale, (residual(K, B), scale)
    assert residual(np.diag(np.diag(K)), np.diag(np.diag(B))) > 5 * residual(K, B)

    def dev(case):
        return np.abs(r[case]["x"][:, :3] - n["x"][:, :3]).max()
    print(f"max dev from the nominal: proposed {dev('proposed') * 1e3:.4f} mm, impedance "
          f"{dev('impedance') * 1e3:.2f} mm")
    assert dev("proposed") < 0.5e-3
    assert dev("impedance") > 20 * dev("proposed")


def test_the_robot_loop_runs_a_stiffness_matrix_as_run_does():
    """drake-imp control's loop (station and control in lockstep over memq://) on the
    Panda's 6 x 6 stiffness: run's trajectory, to 1e-9 m."""
    from drake_imp.apps.robot_io import lockstep_in_process
    from drake_imp.sim.robot import example_robot_data_root
    if example_robot_data_root() is None:
        pytest.skip("example-robot-data is not installed")
    s = load_experiment(REPO / "scenarios" / "panda_stiffness_matrix.yaml",
                        duration=0.3).cases["proposed"]
    s.controller.robot_compensates_gravity = True
    control, _ = lockstep_in_process(s, "panda")
    r = run_case(s, implementation="fused")
    k = len(control.t)
    assert k == len(r.t) - 1 and np.abs(control["x"] - r["x"][:k]).max() <= 1e-9
