"""Pure math of the controller: operational-space terms, impedance, Q filter, ISMC.

No Drake imports: every function here is testable with numpy alone. Units are SI; task
accelerations (u, u_nom, u_ismc, d_hat, d_max) in m/s^2, torques in N m.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from math import factorial
from typing import Optional

import numpy as np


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


def spd_inverse(G: np.ndarray, max_condition: float = 1e4, inverse=np.linalg.inv
                ) -> np.ndarray:
    """Inverse of a small SPD matrix G, singularity-robust. Exact when G is well conditioned
    (closed form for 1 x 1 and 2 x 2; larger G inverted by ``inverse`` when tr(G) tr(G^-1) <=
    max_condition, a bound on the condition number). Otherwise judged on the scaled
    Gs = D G D, D = diag(G)^-1/2, which does not see the units of the task axes (m against rad)
    nor the spread of the arm's inertia (an FR3's flange turns 1e5 times more easily about its
    axis than it moves: cond(G) ~ 1e5 away from any singularity), only a loss of rank: exact
    when Gs is well conditioned, else Gs = V diag(w) V^T has its eigenvalues below
    w_max / max_condition raised to that floor, G^-1 ~ D V diag(w)^-1 V^T D."""
    m = G.shape[0]
    if m == 1:
        return np.array([[1.0 / max(G[0, 0], 1e-300)]])
    if m == 2:
        a, b, c, d = G.ravel().tolist()         # plain floats: scalar math is cheapest here
        b = 0.5 * (b + c)
        half_tr = 0.5 * (a + d)
        root = ((0.5 * (a - d)) ** 2 + b * b) ** 0.5
        w_max, w_min = half_tr + root, half_tr - root
        if w_min >= w_max / max_condition:
            det = a * d - b * b
            return np.array(((d / det, -b / det), (-b / det, a / det)))
    else:
        Gi = inverse(G)
        step = slice(None, None, m + 1)                  # the diagonal of the flat array
        if sum(G.ravel()[step].tolist()) * sum(Gi.ravel()[step].tolist()) <= max_condition:
            return Gi                                    # (False for NaN: singular G)
    return _scaled_floor_inverse(G, max_condition)


def _scaled_floor_inverse(G: np.ndarray, max_condition: float) -> np.ndarray:
    """D (Gs floored)^-1 D, Gs = D G D, D = diag(G)^-1/2 (spd_inverse)."""
    d = 1.0 / np.sqrt(np.maximum(np.diag(G), 1e-300))
    Gs = 0.5 * (G + G.T) * d[:, None] * d[None, :]
    w, V = np.linalg.eigh(Gs)
    w = np.maximum(w, w[-1] / max_condition)
    return ((V / w) @ V.T) * d[:, None] * d[None, :]


def lambda_and_jbar(M_inv: np.ndarray, J: np.ndarray, max_condition: float = 1e4,
                    inverse=np.linalg.inv):
    """(Lambda, Jbar) from A^-1 (n x n) and J (m x n): X = A^-1 J^T, Lambda = (J X)^-1 by
    ``spd_inverse``, Jbar = X Lambda. Plain ndarray.dot products (cheaper than ``@`` on
    small arrays), no allocation beyond the results."""
    X = M_inv.dot(J.T)
    Lambda = spd_inverse(J.dot(X), max_condition, inverse)
    return Lambda, X.dot(Lambda)


def task_space_terms(M: np.ndarray, J: np.ndarray, max_condition: float = 1e4,
                     M_inv: np.ndarray | None = None, inverse=np.linalg.inv) -> TaskSpaceTerms:
    """Lambda and Jbar from the joint inertia M (n x n, SPD) and task Jacobian J (m x n).

    One inverse A^-1 per state (``M_inv`` when the caller already has it), shared by Lambda,
    Jbar and everything else that needs A^-1 (the posture term, the DOBs' applied
    acceleration); Lambda = (J A^-1 J^T)^-1 by ``spd_inverse``: near a kinematic singularity,
    where J A^-1 J^T loses rank and Lambda would blow up, the eigenvalues of its diagonally
    scaled form below w_max / ``max_condition`` are raised to that floor. Away from
    singularities the result is exact, whatever the units of the axes and the arm's inertia.
    """
    Lambda, Jbar = lambda_and_jbar(inverse(M) if M_inv is None else M_inv, J, max_condition,
                                   inverse)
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
    limit."""
    a = np.zeros(len(q))
    k, c = natural_frequency ** 2, 2.0 * natural_frequency
    hi = q - (upper - margin)
    lo = (lower + margin) - q
    up = np.isfinite(upper) & (hi > 0.0)
    down = np.isfinite(lower) & (lo > 0.0)
    a[up] -= k * hi[up] + c * np.maximum(v[up], 0.0)
    a[down] += k * lo[down] - c * np.minimum(v[down], 0.0)
    over = np.abs(v) - velocity_fraction * velocity
    fast = np.isfinite(velocity) & (over > 0.0)
    a[fast] -= velocity_damping * np.sign(v[fast]) * over[fast]
    return a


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
    the task yields along it."""
    out = np.array(qdd, dtype=float)
    free = ~held
    delta_s = target[held] - qdd[held]
    if weight is not None:
        delta_s = weight[held] * delta_s
    out[held] += delta_s
    b = -J[:, held].dot(delta_s)
    if free.any():
        Jf = J[:, free]
        W = np.linalg.inv(M[np.ix_(free, free)])
        WJt = W.dot(Jf.T)
        out[free] += WJt.dot(np.linalg.pinv(Jf.dot(WJt), rcond=1e-9, hermitian=True).dot(b))
    return out, J.dot(out - qdd)


@dataclass(frozen=True)
class LimitGuard:
    """limit_guard_acceleration with its thresholds computed once, and a quick test for the
    common case of every joint outside its zones (``acceleration`` then returns None)."""
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    margin: float
    natural_frequency: float
    velocity_fraction: float
    velocity_damping: float

    def __post_init__(self):
        # (lower + margin, upper - margin, fraction v_max) per joint, as Python floats: the
        # idle test on 2-7 joints is cheaper in scalar code than in numpy calls.
        object.__setattr__(self, "_zones", list(zip(
            (self.lower + self.margin).tolist(), (self.upper - self.margin).tolist(),
            (self.velocity_fraction * self.velocity).tolist())))

    def held(self, q: np.ndarray, v: np.ndarray, qdd: np.ndarray):
        """(mask, a_l, weight) of the joints to hold, or None: those inside their margin
        whose ``qdd`` (the command, through the null space) drives them into the limit
        harder than the guard's a_l(q, v) allows, each with the weight min(1, 2 d / margin)
        (d how far into the margin: 0 where the margin begins, so that the command stays
        continuous, 1 from half the margin on)."""
        if all(lo <= qi <= hi for (lo, hi, _), qi in zip(self._zones, q.tolist())):
            return None                 # every joint outside its margin (the common case)
        hi = q - (self.upper - self.margin)
        lo = (self.lower + self.margin) - q
        deep_hi = np.isfinite(self.upper) & (hi > 0.0)
        deep_lo = np.isfinite(self.lower) & (lo > 0.0)
        if not (deep_hi.any() or deep_lo.any()):
            return None
        a = limit_guard_acceleration(q, v, self.lower, self.upper, self.velocity,
                                     self.margin, self.natural_frequency,
                                     self.velocity_fraction, self.velocity_damping)
        mask = (deep_hi & (qdd > a)) | (deep_lo & (qdd < a))
        if not mask.any():
            return None
        depth = np.where(deep_hi, hi, np.where(deep_lo, lo, 0.0))
        return mask, a, np.minimum(1.0, depth / (0.5 * self.margin))

    def acceleration(self, q: np.ndarray, v: np.ndarray) -> Optional[np.ndarray]:
        """a_l [rad/s^2], or None where it is zero on every joint."""
        if all(lo <= qi <= hi and -fast <= vi <= fast for (lo, hi, fast), qi, vi in
               zip(self._zones, q.tolist(), v.tolist())):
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
    if frame is None:
        return xd_ddot - B * (xdot - xd_dot) - K * (x - xd)
    V = frame
    return xd_ddot - V @ (B * (V.T @ (xdot - xd_dot)) + K * (V.T @ (x - xd)))


def clip_reference(x: np.ndarray, reference: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """The reference [x_d; x_d'; x_d''] (3m) with x_d moved to within ``clip`` c (m, per
    task axis [m or rad]) of the task position x: x_d* = x - sat_c(x - x_d), so that
    e* = x - x_d* = sat_c(e) (controller.limits.task_error). x_d' and x_d'' are kept: the
    clip bounds the spring's pull K c, not the damping."""
    m = len(x)
    out = np.array(reference, dtype=float)
    e = x - out[:m]
    c = np.broadcast_to(np.asarray(clip, dtype=float), (m,))
    over = np.abs(e) > c            # only there (elsewhere x_d itself, to the bit)
    out[:m][over] = x[over] - np.copysign(c[over], e[over])
    return out


def ismc_control_floats(s2: list, d_max: float, boundary_layer: float = 0.0) -> list:
    """ismc_control on plain Python floats (a list in, a list out): for the 2-6 task axes,
    cheaper per tick than numpy calls, and the one place the law is written."""
    denom = max(math.sqrt(sum(v * v for v in s2)), boundary_layer)
    if denom == 0.0:
        return [0.0] * len(s2)
    return [-d_max * v / denom for v in s2]


def ismc_control(s2: np.ndarray, d_max: float, boundary_layer: float = 0.0) -> np.ndarray:
    """Unit-vector sliding-mode term u_ismc = -d_max s2 / max(|s2|, phi) (paper Eq. 21).

    |.| is the Euclidean norm; with phi = 0 the result is 0 when s2 = 0.
    """
    return np.array(ismc_control_floats(np.asarray(s2, dtype=float).tolist(), d_max,
                                        boundary_layer))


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


def _vee(S: np.ndarray) -> np.ndarray:
    """[S21 - S12, S02 - S20, S10 - S01] (twice the axial vector of S's skew part)."""
    return np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector w (angle * unit axis, |w| <= pi) with exp([w]x) = R [rad]."""
    cos = min(1.0, max(-1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    angle = math.acos(cos)
    if angle < 1e-6:                        # small: w = vee(R - R^T) / 2 (+ O(angle^3))
        return 0.5 * _vee(R)
    if math.pi - angle > 1e-3:
        return angle / (2.0 * math.sin(angle)) * _vee(R)
    # Near pi (sin -> 0): a a^T = (sym(R) - cos I) / (1 - cos) exactly; sign from vee(R).
    B = (0.5 * (R + R.T) - cos * np.eye(3)) / (1.0 - cos)
    k = int(np.argmax(np.diag(B)))
    axis = B[:, k] / math.sqrt(max(B[k, k], 1e-300))
    v = _vee(R)
    if v @ axis < 0:
        axis = -axis
    return angle * axis / np.linalg.norm(axis)


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues: the rotation matrix of rotation vector w [rad], R = I + a K + b K^2 with
    K = [w]x, a = sin|w| / |w|, b = (1 - cos|w|) / |w|^2 (scalar math: on the controller's
    tick, ~5x cheaper than numpy's 3 x 3 products)."""
    x, y, z = float(w[0]), float(w[1]), float(w[2])
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-9:
        a, b = 1.0, 0.0
    else:
        a, b = math.sin(angle) / angle, (1.0 - math.cos(angle)) / (angle * angle)
    xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
    return np.array(((1.0 - b * (yy + zz), b * xy - a * z, b * xz + a * y),
                     (b * xy + a * z, 1.0 - b * (xx + zz), b * yz - a * x),
                     (b * xz - a * y, b * yz + a * x, 1.0 - b * (xx + yy))))


def orientation_error(R: np.ndarray, r_d: np.ndarray, R_base: np.ndarray) -> np.ndarray:
    """SO(3) error e = log(R R_d^T) in world axes [rad], R_d = exp(r_d) R_base: the rotation
    that takes the desired hand orientation to the actual one (no Euler angles)."""
    return so3_log(R @ (so3_exp(r_d) @ R_base).T)
