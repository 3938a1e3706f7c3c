"""The controller's model against an independent planar-chain computation (numpy, no Drake)."""
import numpy as np
import pytest
from conftest import REPO

from drake_imp.control.blocks.task_state import TaskSpaceModel
from drake_imp.sim.models import octagon_configuration, paper_arm_urdf, planar_arm_urdf
from drake_imp.sim.robot import make_controller_model

G = np.array([0.0, -9.81])


def planar_chain(q, v, L, m):
    """Hand-derived planar chain: links are uniform rods (com at L/2, Izz = m L^2/12).

    Returns M, g(q) (gravity torque to cancel), C(q,v)v, tip position p, J, Jdot v."""
    n = len(q)
    th = np.cumsum(q)
    w = np.cumsum(v)
    u = np.stack([np.cos(th), np.sin(th)], 1)        # link directions
    up = np.stack([-np.sin(th), np.cos(th)], 1)      # their derivatives wrt th

    def com_jac(theta):
        uu = np.stack([np.cos(theta), np.sin(theta)], 1)
        uup = np.stack([-np.sin(theta), np.cos(theta)], 1)
        Jc = np.zeros((n, 2, n))
        for i in range(n):
            for k in range(i + 1):
                Jc[i, :, k] = sum(L[j] * uup[j] for j in range(k, i)) + L[i] / 2 * uup[i]
        return Jc, uu

    def mass_matrix(qq):
        Jc, _ = com_jac(np.cumsum(qq))
        M = np.zeros((n, n))
        for i in range(n):
            Jw = np.array([1.0 if k <= i else 0.0 for k in range(n)])
            M += m[i] * Jc[i].T @ Jc[i] + m[i] * L[i] ** 2 / 12 * np.outer(Jw, Jw)
        return M

    Jc, _ = com_jac(th)
    M = mass_matrix(q)
    g = -sum(m[i] * Jc[i].T @ G for i in range(n))
    # C(q,v) v = Mdot v - 1/2 d/dq (v^T M v), by central differences of the analytic M.
    h = 1e-6
    Mdot = (mass_matrix(q + h * v) - mass_matrix(q - h * v)) / (2 * h)
    dKE = np.array([(v @ mass_matrix(q + h * e) @ v - v @ mass_matrix(q - h * e) @ v) / (2 * h)
                    for e in np.eye(n)])
    Cv = Mdot @ v - 0.5 * dKE
    p = sum(L[j] * u[j] for j in range(n))
    J = np.zeros((2, n))
    for k in range(n):
        J[:, k] = sum(L[j] * up[j] for j in range(k, n))
    Jdv = -sum(L[j] * u[j] * w[j] ** 2 for j in range(n))
    return M, g, Cv, p, J, Jdv


def model_dynamics(urdf, q, v, mass_scale=1.0):
    plant, ctx = make_controller_model(urdf, [0.0, -9.81, 0.0], mass_scale)
    sys = TaskSpaceModel(plant, ctx, "ee", ["x", "y"])
    c = sys.CreateDefaultContext()
    sys.get_input_port(0).FixValue(c, np.concatenate([q, v]))
    d = sys.GetOutputPort("task_dynamics").Eval(c)
    xs = sys.GetOutputPort("task_state").Eval(c)
    return d, xs


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_paper_arm_matches_hand_derived_chain(seed):
    rng = np.random.default_rng(seed)
    q, v = rng.uniform(-np.pi, np.pi, 8), rng.uniform(-2, 2, 8)
    d, xs = model_dynamics(REPO / "models/planar_8link.urdf", q, v)
    M, g, Cv, p, J, Jdv = planar_chain(q, v, np.ones(8), np.ones(8))
    np.testing.assert_allclose(d.M, M, atol=1e-9)
    np.testing.assert_allclose(d.J, J, atol=1e-9)
    np.testing.assert_allclose(d.Jdot_v, Jdv, atol=1e-9)
    np.testing.assert_allclose(xs, np.concatenate([p, J @ v]), atol=1e-9)
    # bias = C(q,v) v + g(q); g exact, C v to the finite-difference accuracy.
    np.testing.assert_allclose(d.bias - Cv, g, atol=1e-6)
    plant, ctx = make_controller_model(REPO / "models/planar_8link.urdf", [0, -9.81, 0])
    plant.SetPositions(ctx, q)
    np.testing.assert_allclose(-plant.CalcGravityGeneralizedForces(ctx), g, atol=1e-9)


def test_generated_arm_with_unequal_links(tmp_path):
    L, m = [0.7, 1.3, 0.4, 0.9], [2.0, 0.5, 1.5, 0.8]
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(planar_arm_urdf(L, m))
    rng = np.random.default_rng(5)
    q, v = rng.uniform(-3, 3, 4), rng.uniform(-1, 1, 4)
    d, _ = model_dynamics(urdf, q, v)
    M, g, Cv, p, J, Jdv = planar_chain(q, v, np.array(L), np.array(m))
    np.testing.assert_allclose(d.M, M, atol=1e-9)
    np.testing.assert_allclose(d.J, J, atol=1e-9)
    np.testing.assert_allclose(d.Jdot_v, Jdv, atol=1e-9)


def test_mass_scale_perturbs_only_the_controller_model():
    q, v = octagon_configuration(8), np.full(8, 0.3)
    d1, _ = model_dynamics(REPO / "models/planar_8link.urdf", q, v, 1.0)
    d2, _ = model_dynamics(REPO / "models/planar_8link.urdf", q, v, 1.3)
    np.testing.assert_allclose(d2.M, 1.3 * d1.M, rtol=1e-12)
    np.testing.assert_allclose(d2.bias, 1.3 * d1.bias, rtol=1e-12)
    np.testing.assert_allclose(d2.J, d1.J, rtol=1e-12)


def test_task_space_terms_are_consistent():
    """Lambda = (J A^-1 J^T)^-1, J Jbar = I and J A^-1 N^T = 0 (null space is dynamically
    consistent)."""
    q = octagon_configuration(8) + 0.1
    d, _ = model_dynamics(REPO / "models/planar_8link.urdf", q, np.zeros(8))
    Minv = np.linalg.inv(d.M)
    np.testing.assert_allclose(d.terms.Lambda, np.linalg.inv(d.J @ Minv @ d.J.T), rtol=1e-9)
    np.testing.assert_allclose(d.J @ d.terms.Jbar, np.eye(2), atol=1e-10)
    np.testing.assert_allclose(d.J @ Minv @ d.terms.NT, 0.0, atol=1e-10)


def test_shipped_urdf_is_the_generated_table1_robot():
    assert (REPO / "models/planar_8link.urdf").read_text() == paper_arm_urdf()


def test_octagon_puts_the_tip_at_the_base():
    q = octagon_configuration(8)
    np.testing.assert_allclose(q[0], -7 * np.pi / 8)
    np.testing.assert_allclose(q[1:], np.pi / 4)
    _, _, _, p, _, _ = planar_chain(q, np.zeros(8), np.ones(8), np.ones(8))
    np.testing.assert_allclose(p, 0.0, atol=1e-12)
