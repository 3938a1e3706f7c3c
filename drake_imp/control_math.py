"""Pure math of the controller: operational-space terms, impedance, Q filter, ISMC.

No Drake imports: every function here is testable with numpy alone. Units are SI; task
accelerations (u, u_nom, u_ismc, d_hat, d_max) in m/s^2, torques in N m.
"""
from __future__ import annotations

from dataclasses import dataclass
from math import factorial

import numpy as np


@dataclass
class TaskSpaceTerms:
    """Khatib's operational-space quantities at one (q, v).

    Lambda = (J A^-1 J^T)^-1            task-space inertia [kg]
    Jbar   = A^-1 J^T Lambda            dynamically consistent generalized inverse
    NT     = I - J^T Jbar^T             null-space projector for joint torques
    """
    Lambda: np.ndarray
    Jbar: np.ndarray
    NT: np.ndarray


def task_space_terms(M: np.ndarray, J: np.ndarray, max_condition: float = 1e4
                     ) -> TaskSpaceTerms:
    """Lambda, Jbar and N^T from the joint inertia M (n x n, SPD) and task Jacobian J (m x n).

    Uses a Cholesky factor of M (never an explicit inverse of M). Near a kinematic singularity
    J M^-1 J^T = V diag(w) V^T loses rank and Lambda = V diag(1/w) V^T blows up; eigenvalues
    below w_max / ``max_condition`` are raised to that floor (a singularity-robust Lambda).
    Away from singularities (cond < max_condition) the result is exact.
    """
    L = np.linalg.cholesky(M)
    X = np.linalg.solve(L, J.T)                  # L^-1 J^T   (n x m)
    G = X.T @ X                                  # J M^-1 J^T (m x m)
    w, V = np.linalg.eigh(G)
    w_floor = w[-1] / max_condition
    if w[0] < w_floor:
        w = np.maximum(w, w_floor)
    Lambda = (V / w) @ V.T
    Minv_JT = np.linalg.solve(L.T, X)            # M^-1 J^T
    Jbar = Minv_JT @ Lambda
    NT = np.eye(M.shape[0]) - J.T @ Jbar.T
    return TaskSpaceTerms(Lambda=Lambda, Jbar=Jbar, NT=NT)


def operational_space_torque(J: np.ndarray, terms: TaskSpaceTerms, u: np.ndarray,
                             Jdot_v: np.ndarray, bias: np.ndarray,
                             tau_null: np.ndarray | None = None) -> np.ndarray:
    """tau = J^T Lambda (u - J'q') + bias + N^T tau_null.

    ``bias`` = C(q, q') q' + g(q) (the torque that cancels Coriolis and gravity), ``u`` the
    commanded task acceleration [m/s^2], ``Jdot_v`` = J'(q, q') q' [m/s^2].
    """
    tau = J.T @ (terms.Lambda @ (u - Jdot_v)) + bias
    if tau_null is not None:
        tau = tau + terms.NT @ tau_null
    return tau


def impedance_command(x: np.ndarray, xdot: np.ndarray, xd: np.ndarray, xd_dot: np.ndarray,
                      xd_ddot: np.ndarray, K: np.ndarray, B: np.ndarray) -> np.ndarray:
    """u_nom = x_d'' - B e' - K e with e = x - x_d (paper Eq. 6, B_K e' not e'')."""
    return xd_ddot - B * (xdot - xd_dot) - K * (x - xd)


def ismc_control(s2: np.ndarray, d_max: float, boundary_layer: float = 0.0) -> np.ndarray:
    """Unit-vector sliding-mode term u_ismc = -d_max s2 / max(|s2|, phi) (paper Eq. 21).

    |.| is the Euclidean norm; with phi = 0 the result is 0 when s2 = 0.
    """
    norm = float(np.linalg.norm(s2))
    denom = max(norm, boundary_layer)
    if denom == 0.0:
        return np.zeros_like(s2)
    return -d_max * s2 / denom


def error_state_matrix(K: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A_z = [[0, I], [-K, -B]] of the error state e_z = [e; e'] (paper Eq. 15)."""
    m = len(K)
    A = np.zeros((2 * m, 2 * m))
    A[:m, m:] = np.eye(m)
    A[m:, :m] = -np.diag(K)
    A[m:, m:] = -np.diag(B)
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
        return self.Phi @ xi + np.outer(self.Gamma, a)

    @staticmethod
    def output(xi: np.ndarray) -> np.ndarray:
        return xi[-1]

    def frequency_response(self, omega: np.ndarray) -> np.ndarray:
        """Discrete transfer function a -> output at z = exp(j omega T)."""
        out = []
        r = self.order
        for w in np.atleast_1d(omega):
            z = np.exp(1j * w * self.period)
            x = np.linalg.solve(z * np.eye(r) - self.Phi, self.Gamma.astype(complex))
            out.append(x[-1])
        return np.array(out)
