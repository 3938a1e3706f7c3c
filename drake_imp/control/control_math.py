"""Pure math of the controller: operational-space terms, impedance, Q filter, ISMC.

No Drake imports: every function here is testable with numpy alone. Units are SI; task
accelerations (u, u_nom, u_ismc, d_hat, d_max) in m/s^2, torques in N m.
"""
from __future__ import annotations

from dataclasses import dataclass
from math import factorial
from typing import Optional

import numpy as np

from drake_imp.control import stages as st


@dataclass
class TaskSpaceTerms:
    """Khatib's operational-space quantities at one (q, v).

    Lambda = (J A^-1 J^T)^-1            task-space inertia [kg]
    Jbar   = A^-1 J^T Lambda            dynamically consistent generalized inverse
    N^T    = I - J^T Jbar^T             null-space projector for joint torques
    """
    Lambda: np.ndarray
    Jbar: np.ndarray
    J: np.ndarray

    @property
    def NT(self) -> np.ndarray:
        return np.eye(self.J.shape[1]) - self.J.T @ self.Jbar.T

    def project_null(self, tau0: np.ndarray) -> np.ndarray:
        """N^T tau0 = tau0 - J^T (Jbar^T tau0), without forming N^T."""
        return tau0 - self.J.T @ (self.Jbar.T @ tau0)


def spd_inverse(G: np.ndarray, max_condition: float = 1e4) -> np.ndarray:
    """Inverse of a small SPD matrix G, singularity-robust (the controller's own, the stages'):
    exact by Cholesky when tr(G) tr(G^-1) <= max_condition, a bound on the condition number.
    Otherwise judged on the scaled Gs = D G D, D = diag(G)^-1/2, which does not see the units
    of the task axes (m against rad) nor the spread of the arm's inertia (an FR3's flange
    turns 1e5 times more easily about its axis than it moves: cond(G) ~ 1e5 away from any
    singularity), only a loss of rank: Gs = V diag(w) V^T has its eigenvalues below
    w_max / max_condition raised to that floor, G^-1 ~ D V diag(w)^-1 V^T D
    (stages.spd_inverse_cholesky, stages.floored_inverse)."""
    G = _floats(G)
    Gi, ok = st.spd_inverse_cholesky(G)
    if ok and float(np.trace(G)) * float(np.trace(Gi)) <= max_condition:
        return Gi
    return st.floored_inverse(G, float(max_condition))


def _scaled_floor_inverse(G: np.ndarray, max_condition: float) -> np.ndarray:
    """D (Gs floored)^-1 D, Gs = D G D, D = diag(G)^-1/2 (spd_inverse)."""
    d = 1.0 / np.sqrt(np.maximum(np.diag(G), 1e-300))
    Gs = 0.5 * (G + G.T) * d[:, None] * d[None, :]
    w, V = np.linalg.eigh(Gs)
    w = np.maximum(w, w[-1] / max_condition)
    return ((V / w) @ V.T) * d[:, None] * d[None, :]


def lambda_and_jbar(M_inv: np.ndarray, J: np.ndarray, max_condition: float = 1e4):
    """(Lambda, Jbar) from A^-1 (n x n) and J (m x n): X = A^-1 J^T, Lambda = (J X)^-1 by
    ``spd_inverse``, Jbar = X Lambda."""
    X = st.mat_mul(_floats(M_inv), _floats(J), True)
    Lambda = spd_inverse(st.mat_mul(_floats(J), X, False), max_condition)
    return Lambda, st.mat_mul(X, Lambda, False)


def task_space_terms(M: np.ndarray, J: np.ndarray, max_condition: float = 1e4,
                     M_inv: np.ndarray | None = None) -> TaskSpaceTerms:
    """Lambda and Jbar from the joint inertia M (n x n, SPD) and task Jacobian J (m x n).

    One inverse A^-1 per state (``M_inv`` when the caller already has it); Lambda =
    (J A^-1 J^T)^-1 by ``spd_inverse``: near a kinematic singularity, where J A^-1 J^T loses
    rank and Lambda would blow up, the eigenvalues of its diagonally scaled form below
    w_max / ``max_condition`` are raised to that floor. Away from singularities the result is
    exact, whatever the units of the axes and the arm's inertia.
    """
    Lambda, Jbar = lambda_and_jbar(np.linalg.inv(M) if M_inv is None else M_inv, J,
                                   max_condition)
    return TaskSpaceTerms(Lambda=Lambda, Jbar=Jbar, J=J)


def task_space_terms_reference(M: np.ndarray, J: np.ndarray, max_condition: float = 1e4
                               ) -> TaskSpaceTerms:
    """The straightforward computation (Cholesky of M, eigen-decomposition of J M^-1 J^T),
    kept to pin that the fast path computes the same thing."""
    L = np.linalg.cholesky(M)
    X = np.linalg.solve(L, J.T)
    Lambda = _scaled_floor_inverse(X.T @ X, max_condition)
    return TaskSpaceTerms(Lambda=Lambda, Jbar=np.linalg.solve(L.T, X) @ Lambda, J=J)


def operational_space_torque(J: np.ndarray, terms: TaskSpaceTerms, u: np.ndarray,
                             Jdot_v: np.ndarray, bias: np.ndarray,
                             tau_null: np.ndarray | None = None) -> np.ndarray:
    """tau = J^T Lambda (u - J'q') + bias + N^T tau_null.

    ``bias`` = C(q, q') q' + g(q) (the torque that cancels Coriolis and gravity), ``u`` the
    commanded task acceleration [m/s^2], ``Jdot_v`` = J'(q, q') q' [m/s^2].
    """
    tau = J.T @ (terms.Lambda @ (u - Jdot_v)) + bias
    if tau_null is not None:
        tau = tau + terms.project_null(tau_null)
    return tau


def operational_space_acceleration(terms: TaskSpaceTerms, u: np.ndarray, Jdot_v: np.ndarray,
                                   a_null: np.ndarray | None = None) -> np.ndarray:
    """Commanded joint acceleration q''_cmd = Jbar (u - J'q') + (I - Jbar J) a_null [rad/s^2].

    The torque tau = A q''_cmd + C q' + g equals the textbook
    J^T Lambda (u - J'q') + C q' + g + N^T A a_null (operational_space_torque), because
    A Jbar = J^T Lambda and A (I - Jbar J) = N^T A; and A^-1 (tau - C q' - g) = q''_cmd, which
    the joint DOB compares with the measured acceleration.
    """
    qdd = terms.Jbar @ (u - Jdot_v)
    if a_null is not None:
        qdd = qdd + a_null - terms.Jbar @ (terms.J @ a_null)
    return qdd


def limit_guard_acceleration(q: np.ndarray, v: np.ndarray, lower: np.ndarray,
                             upper: np.ndarray, velocity: np.ndarray, margin: float,
                             natural_frequency: float, velocity_fraction: float,
                             velocity_damping: float) -> np.ndarray:
    """The joint-limit guard's joint acceleration a_l [rad/s^2] (controller.limits), per
    joint i with w = ``natural_frequency``:

        d_i = q_i - (upper_i - margin) > 0:  a_i = -w^2 d_i - 2 w max(v_i, 0)
        d_i = (lower_i + margin) - q_i > 0:  a_i = +w^2 d_i - 2 w min(v_i, 0)
        o_i = |v_i| - velocity_fraction velocity_i > 0:  a_i -= velocity_damping sign(v_i) o_i

    zero elsewhere (and for infinite limits): a spring that starts a margin away from each
    position limit, damped only on the way in, and a damper above a fraction of the speed
    limit. (stages.limit_guard_acceleration.)"""
    return st.limit_guard_acceleration(_floats(q), _floats(v), _floats(lower), _floats(upper),
                                       _floats(velocity), float(margin),
                                       float(natural_frequency), float(velocity_fraction),
                                       float(velocity_damping))


_EYE0 = np.zeros((0, 0))


def _floats(x) -> np.ndarray:
    return np.asarray(x, dtype=float)


def hold_joints(J: np.ndarray, M: np.ndarray, qdd: np.ndarray, target: np.ndarray,
                held: np.ndarray, weight: Optional[np.ndarray] = None):
    """The joints ``held`` (a boolean mask) moved from ``qdd`` toward the guard's acceleration
    ``target`` [rad/s^2] by ``weight`` (per joint in [0, 1]; None: 1, all the way), the free
    joints F corrected by the least A_FF-weighted change that keeps the task acceleration
    J q'' (one pass of saturation in the null space):

        delta_S = w_S (target_S - qdd_S),  b = -J_S delta_S,
        delta_F = W J_F^T (J_F W J_F^T)^+ b,  W = A_FF^-1;

    returns (q''_new, residual = J (q''_new - qdd), m). The residual is 0 where the free
    joints can move the hand as the held ones did (J_F of full row rank); where they cannot,
    the task yields along it. (stages.hold_joints.)"""
    n = len(qdd)
    return st.hold_joints(_floats(J), _floats(M), _floats(qdd), _floats(target),
                          np.asarray(held, dtype=float),
                          np.ones(n) if weight is None else _floats(weight))


@dataclass(frozen=True)
class LimitGuard:
    """The joint-limit guard's settings (controller.limits), with its tests and acceleration
    as the stages compute them (``acceleration`` None where every joint is outside its
    zones, the common case)."""
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    margin: float
    natural_frequency: float
    velocity_fraction: float
    velocity_damping: float

    def __post_init__(self):
        for name in ("lower", "upper", "velocity"):
            object.__setattr__(self, name, _floats(getattr(self, name)))

    def held(self, q: np.ndarray, v: np.ndarray, qdd: np.ndarray):
        """(mask, a_l, weight) of the joints to hold, or None: those inside their margin
        whose ``qdd`` (the command, through the null space) drives them into the limit
        harder than the guard's a_l(q, v) allows, each with the weight min(1, 2 d / margin)
        (d how far into the margin: 0 where the margin begins, so that the command stays
        continuous, 1 from half the margin on). (stages.limit_guard_held.)"""
        mask, a, weight = st.limit_guard_held(
            _floats(q), _floats(v), _floats(qdd), self.lower, self.upper, self.velocity,
            float(self.margin), float(self.natural_frequency), float(self.velocity_fraction),
            float(self.velocity_damping))
        if not mask.any():
            return None
        return mask > 0.5, a, weight

    def acceleration(self, q: np.ndarray, v: np.ndarray) -> Optional[np.ndarray]:
        """a_l [rad/s^2], or None where it is zero on every joint."""
        q, v = _floats(q), _floats(v)
        if st.limit_guard_idle(q, v, self.lower, self.upper, self.velocity,
                               float(self.margin), float(self.velocity_fraction), True):
            return None
        return limit_guard_acceleration(q, v, self.lower, self.upper, self.velocity,
                                        self.margin, self.natural_frequency,
                                        self.velocity_fraction, self.velocity_damping)


def gain_matrices(K: np.ndarray, B: np.ndarray, frame: Optional[np.ndarray] = None):
    """(V diag(K) V^T, V diag(B) V^T) of per-axis gains along the columns of ``frame`` V
    (m x m orthonormal; None: the task axes, diag(K) and diag(B))."""
    K, B = np.asarray(K, dtype=float), np.asarray(B, dtype=float)
    if frame is None:
        return np.diag(K), np.diag(B)
    V = np.asarray(frame, dtype=float)
    return (V * K) @ V.T, (V * B) @ V.T


def impedance_gain_matrix(K: np.ndarray, B: np.ndarray,
                          frame: Optional[np.ndarray] = None) -> np.ndarray:
    """D with u_nom = D [x; x'; x_d; x_d'; x_d''] (the impedance law as one linear map)."""
    Km, Bm = gain_matrices(K, B, frame)
    return np.hstack([-Km, -Bm, Km, Bm, np.eye(len(Km))])


def impedance_command(x: np.ndarray, xdot: np.ndarray, xd: np.ndarray, xd_dot: np.ndarray,
                      xd_ddot: np.ndarray, K: np.ndarray, B: np.ndarray,
                      frame: Optional[np.ndarray] = None) -> np.ndarray:
    """u_nom = x_d'' - B e' - K e with e = x - x_d (paper Eq. 6, B_K e' not e''); K and B
    per axis of ``frame`` V (None: the task axes): x_d'' - V (B * V^T e') - V (K * V^T e)."""
    m = len(x)
    return st.impedance_law(_floats(x), _floats(xdot),
                            np.concatenate((xd, xd_dot, xd_ddot)).astype(float),
                            np.broadcast_to(_floats(K), (m,)).copy(),
                            np.broadcast_to(_floats(B), (m,)).copy(),
                            _EYE0 if frame is None else _floats(frame), frame is not None)


def clip_reference(x: np.ndarray, reference: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """The reference [x_d; x_d'; x_d''] (3m) with x_d moved to within ``clip`` c (m, per
    task axis [m or rad]) of the task position x: x_d* = x - sat_c(x - x_d), so that
    e* = x - x_d* = sat_c(e) (controller.limits.task_error). x_d' and x_d'' are kept: the
    clip bounds the spring's pull K c, not the damping. (stages.clip_reference.)"""
    m = len(x)
    return st.clip_reference(_floats(x), _floats(reference),
                             np.broadcast_to(_floats(clip), (m,)).copy())


def ismc_control_floats(s2: list, d_max: float, boundary_layer: float = 0.0) -> list:
    """ismc_control on a list of floats (a list out)."""
    return st.unit_vector_law(np.array(s2, dtype=float), float(d_max),
                              float(boundary_layer)).tolist()


def ismc_control(s2: np.ndarray, d_max: float, boundary_layer: float = 0.0) -> np.ndarray:
    """Unit-vector sliding-mode term u_ismc = -d_max s2 / max(|s2|, phi) (paper Eq. 21).

    |.| is the Euclidean norm; with phi = 0 the result is 0 when s2 = 0.
    (stages.unit_vector_law.)"""
    return st.unit_vector_law(_floats(s2), float(d_max), float(boundary_layer))


def error_state_matrix(K: np.ndarray, B: np.ndarray,
                       frame: Optional[np.ndarray] = None) -> np.ndarray:
    """A_z = [[0, I], [-K, -B]] of the error state e_z = [e; e'] (paper Eq. 15); K, B per
    axis of ``frame`` (gain_matrices)."""
    Km, Bm = gain_matrices(K, B, frame)
    m = len(Km)
    A = np.zeros((2 * m, 2 * m))
    A[:m, m:] = np.eye(m)
    A[m:, :m] = -Km
    A[m:, m:] = -Bm
    return A


@dataclass
class DiscreteQFilter:
    """Exact ZOH discretisation of the binomial low-pass Q(s) = 1 / (tau s + 1)^r.

    Realised as r identical first-order lags in series, xi_1' = (a - xi_1)/tau,
    xi_i' = (xi_{i-1} - xi_i)/tau, output xi_r. With h = T/tau, for a piecewise-constant input:
    xi[k+1] = Phi xi[k] + Gamma a[k], Phi_ij = e^-h h^(i-j)/(i-j)! (i >= j),
    Gamma_i = 1 - e^-h sum_{j<=i} h^j/j!  (0-based i). Unity DC gain.
    """
    Phi: np.ndarray     # (r, r)
    Gamma: np.ndarray   # (r,)
    order: int
    time_constant: float
    period: float

    @classmethod
    def design(cls, time_constant: float, order: int, period: float) -> "DiscreteQFilter":
        if order < 1 or time_constant <= 0 or period <= 0:
            raise ValueError("Q filter needs order >= 1, time_constant > 0, period > 0")
        h = period / time_constant
        e = np.exp(-h)
        Phi = np.zeros((order, order))
        for i in range(order):
            for j in range(i + 1):
                Phi[i, j] = e * h ** (i - j) / factorial(i - j)
        partial = np.cumsum([h ** j / factorial(j) for j in range(order)])
        Gamma = 1.0 - e * partial
        return cls(Phi=Phi, Gamma=Gamma, order=order, time_constant=time_constant,
                   period=period)

    def step(self, xi: np.ndarray, a: np.ndarray) -> np.ndarray:
        """One update for a vector signal: xi has shape (r, k), a shape (k,)."""
        return self.Phi @ xi + self.Gamma[:, None] * a

    def observer_matrices(self, m: int):
        """The DOB of an m-axis double integrator as one linear discrete system.

        State x = [xi (r m, row-major); v_prev (m); u_prev (m)], a = (v - v_prev)/T - u_prev:
            x[k+1] = Ad x[k] + Bv v[k] + Bu u[k],   d_hat[k] = Cd x[k] + Dd v[k],
        where d_hat[k] is the last row of xi after the step with a[k] (no feedthrough from u).
        Returns (Ad, Bv, Bu, Cd, Dd).
        """
        r, T = self.order, self.period
        I = np.eye(m)
        KPhi = np.kron(self.Phi, I)                      # (r m, r m)
        KGam = np.kron(self.Gamma[:, None], I)           # (r m, m)
        row = np.hstack([KPhi, -KGam / T, -KGam])        # xi_new = row @ x + (KGam / T) v
        nx = r * m + 2 * m
        Ad = np.zeros((nx, nx))
        Ad[:r * m] = row
        Bv = np.vstack([KGam / T, I, np.zeros((m, m))])
        Bu = np.vstack([np.zeros((r * m + m, m)), I])
        sel = slice((r - 1) * m, r * m)
        return Ad, Bv, Bu, row[sel], (KGam / T)[sel]

    def known_acceleration_matrices(self, m: int):
        """(Bw, Dw) of a known acceleration w[k] subtracted from the residual,
        a = (v - v_prev)/T - u_prev - w: x[k+1] += Bw w[k], d_hat[k] += Dw w[k]."""
        r = self.order
        KGam = np.kron(self.Gamma[:, None], np.eye(m))
        Bw = np.vstack([-KGam, np.zeros((2 * m, m))])
        return Bw, -KGam[(r - 1) * m:r * m]


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector w (angle * unit axis, |w| <= pi) with exp([w]x) = R [rad]
    (stages.so3_log)."""
    return st.so3_log(_floats(R))


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues: the rotation matrix of rotation vector w [rad], R = I + a K + b K^2 with
    K = [w]x, a = sin|w| / |w|, b = (1 - cos|w|) / |w|^2 (stages.so3_exp)."""
    return st.so3_exp(_floats(w))


def orientation_error(R: np.ndarray, r_d: np.ndarray, R_base: np.ndarray) -> np.ndarray:
    """SO(3) error e = log(R R_d^T) in world axes [rad], R_d = exp(r_d) R_base: the rotation
    that takes the desired hand orientation to the actual one (no Euler angles;
    stages.orientation_error)."""
    return st.orientation_error(_floats(R), _floats(r_d), _floats(R_base))
