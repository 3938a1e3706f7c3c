"""The fast implementation computes the same physics as the straightforward one."""
import numpy as np
import pytest

from drake_imp.control_math import (impedance_command, impedance_gain_matrix, spd_inverse,
                                    task_space_terms, task_space_terms_reference,
                                    DiscreteQFilter)
from drake_imp.scenario import load_experiment
from drake_imp.simulate import run_case

from conftest import REPO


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
