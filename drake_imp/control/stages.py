"""The controller's stages as small pure functions of arrays, compiled (``jit.stage``), and
the tick composed of them in the order of the equations (``controller_tick``): each stage is
called by the blocks, the fused form and the robot loop alike, so that every form computes it
with the same arithmetic.

    model        x, x', J, J'q', A^-1, Lambda, Jbar         stages.task_model
    reference    x_d* = x - sat_c(x - x_d)                  (limits.task_error)
    impedance    u_nom = x_d'' - B e' - K e                 (paper Eqs. 5-6; a frame, a tank)
    ISMC         s2 = e' + z_2 (- W),  u_ismc = -d_max s2 / max(|s2|, phi)   (Eqs. 14-21)
    task DOB     u = u_nom + u_ismc - d_hat                 (Eqs. 10-13, Q filter)
    actuator     q''_cmd = Jbar (u - J'q' - J a_0) + a_0,  tau = A q''_cmd + C q' + g
                 a_0: posture, joint DOB, the limit guard (and its hold)
    limits       torque limits, the robot's own gravity, the driver replica and its limit
    updates      the ISMC's z (re-seated where a limit acted), the DOBs, the monitor

The tick's output is FusedController's ``layout``: the torque, the command, the diagnostics
and the next held state. FusedController and the robot loop call this function; with
compiling off (DRAKE_IMP_JIT=0) the same source runs as Python.

Matrix products are summed here in one fixed order (each entry in order of its inner index),
whatever the BLAS of the machine. Units are SI, as in ``control_math``: torques [N m], joint
accelerations [rad/s^2], task accelerations [m/s^2 or rad/s^2]. One module: numba's cache of a
compiled function is renewed when its own file changes, not when a function it calls in
another file does.
"""
from __future__ import annotations

import math
from collections import namedtuple
from typing import Dict, List, Tuple

import numpy as np

from drake_imp.control.jit import stage


# --------------------------------------------------------------------------- linear algebra
@stage(inline=True)
def mat_vec(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A x, each row summed in column order (the columns in the outer loop: the rows'
    sums advance together, the same sums as one row at a time)."""
    rows, cols = A.shape
    y = np.zeros(rows)
    for j in range(cols):
        xj = x[j]
        for i in range(rows):
            y[i] += A[i, j] * xj
    return y


@stage(inline=True)
def mat_t_vec(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A^T x, each entry summed in row order."""
    rows, cols = A.shape
    y = np.zeros(cols)
    for i in range(rows):
        xi = x[i]
        for j in range(cols):
            y[j] += A[i, j] * xi
    return y


@stage
def mat_mul(A: np.ndarray, B: np.ndarray, transpose_b: bool) -> np.ndarray:
    """A B (or A B^T with ``transpose_b``), each entry summed in order of the inner index."""
    rows, inner = A.shape
    cols = B.shape[0] if transpose_b else B.shape[1]
    out = np.zeros((rows, cols))
    for k in range(inner):
        for i in range(rows):
            a = A[i, k]
            if transpose_b:
                for j in range(cols):
                    out[i, j] += a * B[j, k]
            else:
                for j in range(cols):
                    out[i, j] += a * B[k, j]
    return out


@stage
def spd_inverse_cholesky(G: np.ndarray):
    """(G^-1, ok) of a symmetric positive-definite G by its Cholesky factor L (G = L L^T,
    G^-1 = L^-T L^-1, symmetric by construction); ok False (and G^-1 zeros) where a pivot is
    not positive or not finite: G not SPD, or singular."""
    m = G.shape[0]
    L = np.zeros((m, m))
    out = np.zeros((m, m))
    for j in range(m):
        acc = G[j, j]
        for k in range(j):
            acc -= L[j, k] * L[j, k]
        if not acc > 0.0 or not math.isfinite(acc):
            return out, False
        L[j, j] = math.sqrt(acc)
        for i in range(j + 1, m):
            acc = 0.5 * (G[i, j] + G[j, i])
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
    Li = np.zeros((m, m))                       # L^-1, lower triangular
    for j in range(m):
        Li[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, m):
            acc = 0.0
            for k in range(j, i):
                acc -= L[i, k] * Li[k, j]
            Li[i, j] = acc / L[i, i]
    for k in range(m):                          # (L^-T L^-1)_ij = sum_k Li_ki Li_kj
        for i in range(k + 1):
            a = Li[k, i]
            for j in range(i + 1):
                out[i, j] += a * Li[k, j]
    for i in range(m):
        for j in range(i):
            out[j, i] = out[i, j]
    return out, True


@stage
def task_inertia(M: np.ndarray, J: np.ndarray, max_condition: float):
    """(A^-1, Lambda, Jbar, exact) from A = ``M`` (n x n) and J (m x n): X = A^-1 J^T,
    Lambda = (J X)^-1, Jbar = X Lambda (Khatib). ``exact`` False where J A^-1 J^T is not
    well conditioned, tr(G) tr(G^-1) > ``max_condition`` (a bound on its condition number),
    or not SPD: the caller then floors it (control_math.spd_inverse); A^-1 is returned
    either way (zeros if A is not SPD)."""
    Minv, ok = spd_inverse_cholesky(M)
    X = mat_mul(Minv, J, True)                  # A^-1 J^T (n x m)
    G = mat_mul(J, X, False)                    # J A^-1 J^T (m x m)
    Lam, spd = spd_inverse_cholesky(G)
    tr_g, tr_i = 0.0, 0.0
    for i in range(G.shape[0]):
        tr_g += G[i, i]
        tr_i += Lam[i, i]
    exact = ok and spd and tr_g * tr_i <= max_condition
    Jbar = mat_mul(X, Lam, False) if exact else np.zeros(X.shape)
    return Minv, Lam, Jbar, exact


# --------------------------------------------------------------------------- rotations
@stage
def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector w (angle * unit axis, |w| <= pi) with exp([w]x) = R [rad]."""
    v = np.array((R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]))
    cos = min(1.0, max(-1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    angle = math.acos(cos)
    if angle < 1e-6:                        # small: w = vee(R - R^T) / 2 (+ O(angle^3))
        return 0.5 * v
    if math.pi - angle > 1e-3:
        return angle / (2.0 * math.sin(angle)) * v
    # Near pi (sin -> 0): a a^T = (sym(R) - cos I) / (1 - cos) exactly; sign from vee(R).
    B = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            B[i, j] = (0.5 * (R[i, j] + R[j, i]) - (cos if i == j else 0.0)) / (1.0 - cos)
    k = 0
    for i in range(1, 3):
        if B[i, i] > B[k, k]:
            k = i
    axis = B[:, k] / math.sqrt(max(B[k, k], 1e-300))
    if v[0] * axis[0] + v[1] * axis[1] + v[2] * axis[2] < 0:
        axis = -axis
    norm = math.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2)
    return angle * axis / norm


@stage
def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues: R = I + a K + b K^2, K = [w]x, a = sin|w| / |w|, b = (1 - cos|w|) / |w|^2."""
    x, y, z = w[0], w[1], w[2]
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-9:
        a, b = 1.0, 0.0
    else:
        a, b = math.sin(angle) / angle, (1.0 - math.cos(angle)) / (angle * angle)
    xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = 1.0 - b * (yy + zz), b * xy - a * z, b * xz + a * y
    R[1, 0], R[1, 1], R[1, 2] = b * xy + a * z, 1.0 - b * (xx + zz), b * yz - a * x
    R[2, 0], R[2, 1], R[2, 2] = b * xz - a * y, b * yz + a * x, 1.0 - b * (xx + yy)
    return R


@stage
def orientation_error(R: np.ndarray, r_d: np.ndarray, R_base: np.ndarray) -> np.ndarray:
    """e = log(R R_d^T) in world axes [rad], R_d = exp(r_d) R_base."""
    return so3_log(mat_mul(R, mat_mul(so3_exp(r_d), R_base, False), True))


# --------------------------------------------------------------------------- the task model
@stage
def task_coordinates(p: np.ndarray, R: np.ndarray, spatial: bool, rows: np.ndarray,
                     rot_index: np.ndarray, rot_component: np.ndarray, r_d: np.ndarray,
                     R_base: np.ndarray) -> np.ndarray:
    """x (m) of the task axes ``rows``: the hand's position p (rows into [p] or, ``spatial``,
    into [0; p]), a rotation axis (task position ``rot_index``, component ``rot_component``)
    r_d + log(R R_d^T) so that x - x_d is the SO(3) error [m or rad]."""
    full = np.zeros(6 if spatial else 3)
    off = 3 if spatial else 0
    for i in range(3):
        full[off + i] = p[i]
    x = np.empty(len(rows))
    for i in range(len(rows)):
        x[i] = full[rows[i]]
    if len(rot_index):
        rd = np.zeros(3)
        for i in range(len(rot_index)):
            rd[rot_component[i]] = r_d[i]
        e = orientation_error(R, rd, R_base)
        for i in range(len(rot_index)):
            x[rot_index[i]] = r_d[i] + e[rot_component[i]]
    return x


@stage(inline=True)
def select_rows(A: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The rows ``rows`` of A (a new C-ordered array)."""
    out = np.empty((len(rows), A.shape[1]))
    for i in range(len(rows)):
        for j in range(A.shape[1]):
            out[i, j] = A[rows[i], j]
    return out


# --------------------------------------------------------------------------- the reference
@stage
def lissajous_reference(t: float, A: np.ndarray, w: np.ndarray, phase: np.ndarray,
                        center: np.ndarray, ramp: float) -> np.ndarray:
    """[x_d; x_d'; x_d''] of x_d = c + A sin(w tau + phi) on the time warp tau(t) that starts
    it from rest over ``ramp`` [s] (0: tau = t; sim/reference.py's start_from_rest):
    x_d' = x'(tau) tau', x_d'' = x''(tau) tau'^2 + x'(tau) tau''."""
    m = len(center)
    if ramp > 0.0:
        if t >= ramp:
            tau, dtau, ddtau = t - 0.5 * ramp, 1.0, 0.0
        else:
            s = max(t, 0.0) / ramp
            tau = ramp * (s ** 3 - 0.5 * s ** 4)
            dtau, ddtau = 3 * s ** 2 - 2 * s ** 3, (6 * s - 6 * s ** 2) / ramp
    else:
        tau, dtau, ddtau = t, 1.0, 0.0
    out = np.empty(3 * m)
    for i in range(m):
        arg = w[i] * tau + phase[i]
        sn, cs = math.sin(arg), math.cos(arg)
        x, v, a = center[i] + A[i] * sn, A[i] * w[i] * cs, -A[i] * w[i] ** 2 * sn
        out[i] = x
        if ramp > 0.0:
            out[m + i] = v * dtau
            out[2 * m + i] = a * dtau ** 2 + v * ddtau
        else:
            out[m + i] = v
            out[2 * m + i] = a
    return out


# --------------------------------------------------------------------------- the law
@stage
def impedance_law(x: np.ndarray, xdot: np.ndarray, ref: np.ndarray, K: np.ndarray,
                  B: np.ndarray, V: np.ndarray, has_frame: bool) -> np.ndarray:
    """u_nom = x_d'' - B (x' - x_d') - K (x - x_d), K and B per axis of frame V [m/s^2]."""
    m = len(x)
    if not has_frame:
        out = np.empty(m)
        for i in range(m):
            out[i] = ref[2 * m + i] - B[i] * (xdot[i] - ref[m + i]) - K[i] * (x[i] - ref[i])
        return out
    ev = mat_t_vec(V, xdot - ref[m:2 * m])
    e = mat_t_vec(V, x - ref[:m])
    return ref[2 * m:] - mat_vec(V, B * ev + K * e)


# --------------------------------------------------------------------------- the actuator
@stage
def posture_acceleration(M_inv: np.ndarray, gains: np.ndarray, state: np.ndarray,
                         offset: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """A^-1 tau_0, tau_0 = G sat(state - offset) (the null-space posture PD, G = -[Kp Kd],
    sat clipping the position half) [rad/s^2]."""
    k = len(state)
    e = np.empty(k)
    for i in range(k):
        e[i] = min(max(state[i] - offset[i], lo[i]), hi[i])
    return mat_vec(M_inv, mat_vec(gains, e))


@stage
def operational_space(M: np.ndarray, bias: np.ndarray, J: np.ndarray, Jbar: np.ndarray,
                      Jdot_v: np.ndarray, u: np.ndarray, a0: np.ndarray, null: bool):
    """(tau, q''_cmd): q''_cmd = Jbar (u - J'q' - J a_0) + a_0 (a_0 only with ``null``),
    tau = A q''_cmd + C q' + g [N m, rad/s^2]."""
    r = u - Jdot_v
    if null:
        r = r - mat_vec(J, a0)
    qdd = mat_vec(Jbar, r)
    if null:
        qdd = qdd + a0
    tau = mat_vec(M, qdd) + bias
    return tau, qdd


# --------------------------------------------------------------------------- the driver
@stage
def filter_and_limit(command: np.ndarray, y_prev: np.ndarray, r_prev: np.ndarray, a: float,
                     max_step: np.ndarray, limit: bool, franky: bool):
    """(y_k, r_k, limited) of the driver's torque path (driver_model's module docstring):
    libfranka's low-pass y = a c + (1 - a) y_prev then the rate limit r, or with ``franky``
    the step limit against y_prev before the filter (r = y); ``limited`` 1.0 where the limit
    changed the command beyond round-off [N m]."""
    n = len(command)
    y = np.empty(n)
    r = np.empty(n)
    limited = np.zeros(n)
    for i in range(n):
        c = command[i]
        if franky and limit:
            lo, hi = y_prev[i] - max_step[i], y_prev[i] + max_step[i]
            c2 = min(max(c, lo), hi)
            if abs(c - y_prev[i]) > max_step[i] * (1.0 + 1e-9):
                limited[i] = 1.0
            y[i] = c2 if a == 1.0 else a * c2 + (1.0 - a) * y_prev[i]
            r[i] = y[i]
            continue
        y[i] = c if a == 1.0 else a * c + (1.0 - a) * y_prev[i]
        if not limit:
            r[i] = y[i]
            continue
        step = min(max(y[i] - r_prev[i], -max_step[i]), max_step[i])
        if abs(y[i] - r_prev[i]) > max_step[i] * (1.0 + 1e-9):
            limited[i] = 1.0
        r[i] = r_prev[i] + step
    return y, r, limited


@stage
def driver_step(x: np.ndarray, command: np.ndarray, n: int, delay: int, a: float,
                max_step: np.ndarray, limit: bool, franky: bool):
    """One tick on DriverTorque's state x = [y; r; r_(k-1) ... r_(k-d)]: (the torque that
    acts now, where the rate limit acted, the next state)."""
    y, r, limited = filter_and_limit(command, x[:n], x[n:2 * n], a, max_step, limit, franky)
    new = np.empty(len(x))
    new[:n] = y
    new[n:2 * n] = r
    if delay:                                            # shift: newest first
        new[2 * n:3 * n] = r
        new[3 * n:] = x[2 * n:(1 + delay) * n]
        return x[(1 + delay) * n:].copy(), limited, new
    return r.copy(), limited, new


@stage
def own_step_limit(command: np.ndarray, y_prev: np.ndarray, u_prev: np.ndarray,
                   max_step: np.ndarray):
    """(the command within max_step of the last filtered torque and of the previous command,
    1.0 where that changed it beyond round-off): the controller's own limit on franky's path
    (never empty: |u_prev - y_prev| <= (1 - a) L T)."""
    n = len(command)
    out = np.empty(n)
    flags = np.zeros(n)
    for i in range(n):
        lo = max(y_prev[i] - max_step[i], u_prev[i] - max_step[i])
        hi = min(y_prev[i] + max_step[i], u_prev[i] + max_step[i])
        out[i] = min(max(command[i], lo), max(lo, hi))
        if abs(out[i] - command[i]) > max_step[i] * 1e-9:
            flags[i] = 1.0
    return out, flags


@stage
def symmetric_eigen(S: np.ndarray):
    """(w, V) of a small symmetric S = V diag(w) V^T, w ascending (cyclic Jacobi rotations
    to round-off: no LAPACK in the compiled code)."""
    m = S.shape[0]
    A = 0.5 * (S + S.T)
    V = np.eye(m)
    for _ in range(100):
        off = 0.0
        for i in range(m):
            for j in range(i + 1, m):
                off += A[i, j] * A[i, j]
        scale = 0.0
        for i in range(m):
            scale += A[i, i] * A[i, i]
        if off <= 1e-32 * scale or off == 0.0:
            break
        for p in range(m):
            for q in range(p + 1, m):
                if A[p, q] == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * A[p, q])
                t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + math.sqrt(theta * theta
                                                                              + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(m):                  # A <- J^T A J, V <- V J
                    akp, akq = A[k, p], A[k, q]
                    A[k, p], A[k, q] = c * akp - s * akq, s * akp + c * akq
                for k in range(m):
                    apk, aqk = A[p, k], A[q, k]
                    A[p, k], A[q, k] = c * apk - s * aqk, s * apk + c * aqk
                for k in range(m):
                    vkp, vkq = V[k, p], V[k, q]
                    V[k, p], V[k, q] = c * vkp - s * vkq, s * vkp + c * vkq
    w = np.empty(m)
    for i in range(m):
        w[i] = A[i, i]
    order = np.argsort(w)
    return w[order], V[:, order].copy()


@stage
def floored_inverse(G: np.ndarray, max_condition: float) -> np.ndarray:
    """D (Gs floored)^-1 D, Gs = D G D, D = diag(G)^-1/2: the eigenvalues of the scaled Gs
    below w_max / max_condition raised to that floor (control_math.spd_inverse)."""
    m = G.shape[0]
    d = np.empty(m)
    for i in range(m):
        d[i] = 1.0 / math.sqrt(max(G[i, i], 1e-300))
    Gs = np.empty((m, m))
    for i in range(m):
        for j in range(m):
            Gs[i, j] = 0.5 * (G[i, j] + G[j, i]) * d[i] * d[j]
    w, V = symmetric_eigen(Gs)
    floor = w[m - 1] / max_condition
    out = np.zeros((m, m))
    for i in range(m):
        for j in range(m):
            acc = 0.0
            for k in range(m):
                acc += V[i, k] * V[j, k] / max(w[k], floor)
            out[i, j] = acc * d[i] * d[j]
    return out


@stage
def task_model(M: np.ndarray, p: np.ndarray, R: np.ndarray, J_full: np.ndarray,
               Jdot_v_full: np.ndarray, v: np.ndarray, spatial: bool, rows: np.ndarray,
               rot_index: np.ndarray, rot_component: np.ndarray, r_d: np.ndarray,
               R_base: np.ndarray, max_condition: float):
    """The task-space model at one state, from pydrake's quantities (the hand's position p
    and orientation R, its Jacobian and bias acceleration, all rows, and A(q)): (x, x', J,
    J'q', A^-1, Lambda, Jbar) of the task axes ``rows`` (task_coordinates, task_inertia;
    Lambda floored near a singularity, floored_inverse)."""
    x = task_coordinates(p, R, spatial, rows, rot_index, rot_component, r_d, R_base)
    J = select_rows(J_full, rows)
    Jdv = np.empty(len(rows))
    for i in range(len(rows)):
        Jdv[i] = Jdot_v_full[rows[i]]
    xdot = mat_vec(J, v)
    Minv, Lam, Jbar, exact = task_inertia(M, J, max_condition)
    if not exact:
        X = mat_mul(Minv, J, True)                  # A^-1 J^T
        Lam = floored_inverse(mat_mul(J, X, False), max_condition)
        Jbar = mat_mul(X, Lam, False)
    return x, xdot, J, Jdv, Minv, Lam, Jbar


# --------------------------------------------------------------------------- the limit guard
@stage
def limit_guard_acceleration(q: np.ndarray, v: np.ndarray, lower: np.ndarray,
                             upper: np.ndarray, velocity: np.ndarray, margin: float,
                             natural_frequency: float, velocity_fraction: float,
                             velocity_damping: float) -> np.ndarray:
    """The joint-limit guard's a_l [rad/s^2] (control_math.limit_guard_acceleration)."""
    n = len(q)
    a = np.zeros(n)
    k, c = natural_frequency ** 2, 2.0 * natural_frequency
    for i in range(n):
        hi = q[i] - (upper[i] - margin)
        lo = (lower[i] + margin) - q[i]
        if math.isfinite(upper[i]) and hi > 0.0:
            a[i] -= k * hi + c * max(v[i], 0.0)
        if math.isfinite(lower[i]) and lo > 0.0:
            a[i] += k * lo - c * min(v[i], 0.0)
        over = abs(v[i]) - velocity_fraction * velocity[i]
        if math.isfinite(velocity[i]) and over > 0.0:
            a[i] -= velocity_damping * (1.0 if v[i] > 0 else (-1.0 if v[i] < 0 else 0.0)) \
                * over
    return a


@stage
def limit_guard_idle(q: np.ndarray, v: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                     velocity: np.ndarray, margin: float, velocity_fraction: float,
                     with_velocity: bool) -> bool:
    """Every joint outside its margin (and, ``with_velocity``, below its speed fraction):
    the guard's a_l is zero (LimitGuard's quick test)."""
    for i in range(len(q)):
        if not (lower[i] + margin <= q[i] <= upper[i] - margin):
            return False
        if with_velocity:
            fast = velocity_fraction * velocity[i]
            if not (-fast <= v[i] <= fast):
                return False
    return True


@stage
def hold_joints(J: np.ndarray, M: np.ndarray, qdd: np.ndarray, target: np.ndarray,
                held: np.ndarray, weight: np.ndarray):
    """(q''_new, J (q''_new - q'')): the joints ``held`` (0/1) moved toward ``target`` by
    ``weight``, the free ones F corrected by the least A_FF-weighted change that keeps J q''
    (control_math.hold_joints; (J_F W J_F^T)^+ by symmetric_eigen, rcond 1e-9)."""
    n, m = len(qdd), J.shape[0]
    out = qdd.copy()
    b = np.zeros(m)
    for i in range(n):
        if held[i]:
            delta = weight[i] * (target[i] - qdd[i])
            out[i] += delta
            for r in range(m):
                b[r] -= J[r, i] * delta
    free = np.empty(n, dtype=np.int64)
    nf = 0
    for i in range(n):
        if not held[i]:
            free[nf] = i
            nf += 1
    if nf:
        Mff = np.empty((nf, nf))
        Jf = np.empty((m, nf))
        for a in range(nf):
            for c in range(nf):
                Mff[a, c] = M[free[a], free[c]]
            for r in range(m):
                Jf[r, a] = J[r, free[a]]
        W, _ = spd_inverse_cholesky(Mff)
        WJt = mat_mul(W, Jf, True)                  # (nf, m)
        w, V = symmetric_eigen(mat_mul(Jf, WJt, False))
        cutoff = 1e-9 * max(abs(w[0]), abs(w[m - 1]))
        y = np.zeros(m)                             # (J_F W J_F^T)^+ b
        for k in range(m):
            if w[k] > cutoff:
                acc = 0.0
                for r in range(m):
                    acc += V[r, k] * b[r]
                for r in range(m):
                    y[r] += V[r, k] * acc / w[k]
        corr = mat_vec(WJt, y)
        for a in range(nf):
            out[free[a]] += corr[a]
    return out, mat_vec(J, out - qdd)


@stage
def limit_guard_held(q: np.ndarray, v: np.ndarray, qdd: np.ndarray, lower: np.ndarray,
                     upper: np.ndarray, velocity: np.ndarray, margin: float,
                     natural_frequency: float, velocity_fraction: float,
                     velocity_damping: float):
    """(mask (0/1, all 0: none held), a_l, weight) of LimitGuard.held: the joints inside
    their margin whose q'' drives them into the limit harder than a_l allows, weighted
    min(1, 2 d / margin)."""
    n = len(q)
    mask = np.zeros(n)
    weight = np.zeros(n)
    if limit_guard_idle(q, v, lower, upper, velocity, margin, velocity_fraction, False):
        return mask, weight, weight
    a = limit_guard_acceleration(q, v, lower, upper, velocity, margin, natural_frequency,
                                 velocity_fraction, velocity_damping)
    for i in range(n):
        hi = q[i] - (upper[i] - margin)
        lo = (lower[i] + margin) - q[i]
        deep_hi = math.isfinite(upper[i]) and hi > 0.0
        deep_lo = math.isfinite(lower[i]) and lo > 0.0
        if (deep_hi and qdd[i] > a[i]) or (deep_lo and qdd[i] < a[i]):
            mask[i] = 1.0
        depth = hi if deep_hi else (lo if deep_lo else 0.0)
        weight[i] = min(1.0, depth / (0.5 * margin))
    return mask, a, weight


# --------------------------------------------------------------------------- the tank
@stage
def tank_step(level: float, K_prev: np.ndarray, K_req: np.ndarray, B: np.ndarray,
              e: np.ndarray, edot: np.ndarray, period: float, lo: float, hi: float,
              refill: float):
    """(K_k, a dE, the next level) of the energy tank (blocks/tank.py's module docstring)."""
    m = len(e)
    dE = 0.0
    for i in range(m):
        dE += e[i] * ((K_req[i] - K_prev[i]) * e[i])
    dE *= 0.5
    scale = 1.0
    if dE > 0.0 and level - dE < lo:
        scale = max(level - lo, 0.0) / dE
    K = K_req.copy() if scale == 1.0 else K_prev + scale * (K_req - K_prev)
    added = scale * dE
    diss = 0.0
    for i in range(m):
        diss += edot[i] * (B[i] * edot[i])
    return K, added, min(hi, level - added + refill * period * diss)


@stage
def storage(K: np.ndarray, e: np.ndarray, edot: np.ndarray) -> float:
    """V = 1/2 e'^T e' + 1/2 e^T K e [J/kg]."""
    a, b = 0.0, 0.0
    for i in range(len(e)):
        a += edot[i] * edot[i]
        b += e[i] * (K[i] * e[i])
    return 0.5 * a + 0.5 * b


# --------------------------------------------------------------------------- the monitor
#: The collision reactions by code (blocks/collision.py's REACTIONS order).
YIELD_NULLSPACE, COMPLIANT, STOP, NO_REACTION = 0, 1, 2, 3


@stage
def momentum_residual(r_prev: np.ndarray, A_prev: np.ndarray, v_prev: np.ndarray,
                      h_minus_tau_prev: np.ndarray, v: np.ndarray, period: float, a_o: float,
                      sensed: np.ndarray, has_sensed: bool) -> np.ndarray:
    """r_k of the discrete momentum observer [N m]: w = A_(k-1) (q'_k - q'_(k-1)) / T +
    h_(k-1) - tau_(k-1) (- J_s^T F_k, ``sensed``), r_k = r_(k-1) + a_o (w - r_(k-1))."""
    w = mat_vec(A_prev, v - v_prev)
    r = np.empty(len(v))
    for i in range(len(v)):
        wi = w[i] / period + h_minus_tau_prev[i]
        if has_sensed:
            wi -= sensed[i]
        r[i] = (wi - r_prev[i]) * a_o + r_prev[i]
    return r


@stage
def monitor_step(x: np.ndarray, thresholds_inv: np.ndarray, period: float, a_o: float,
                 a_b: float, release_fraction: float, release_hold: float, v: np.ndarray,
                 M: np.ndarray, bias: np.ndarray, tau: np.ndarray, sensed: np.ndarray,
                 has_sensed: bool, t: float) -> np.ndarray:
    """One tick of the collision monitor (blocks/collision.py's module docstring and state
    layout): the momentum residual r, the baseline b, e = r - b, detection, the involved
    joints and the release rule (``release_fraction`` < 0: latch). The new state."""
    n = len(v)
    k = 6 * n + n * n
    new = x.copy()
    new[3 * n:4 * n] = v
    new[4 * n:5 * n] = bias - tau
    for i in range(n):
        for j in range(n):
            new[6 * n + i * n + j] = M[i, j]
    active, count, first, hold, started = x[k], x[k + 1], x[k + 2], x[k + 4], x[k + 5]
    new[k + 5] = min(started + 1.0, 2.0)
    if not started:
        return new
    r = momentum_residual(x[:n], x[6 * n:k].reshape((n, n)), x[3 * n:4 * n],
                          x[4 * n:5 * n], v, period, 1.0 if started == 1 else a_o, sensed,
                          has_sensed)
    b = r.copy() if started == 1 else x[n:2 * n].copy()
    e = r - b
    ratios = np.abs(e) * thresholds_inv
    ratio = ratios.max()
    hit = ratio > 1.0
    joints = x[5 * n:6 * n].copy()
    if active:
        if release_fraction >= 0.0 and ratio < release_fraction:
            hold += period
            if hold >= release_hold - 1e-12:
                active, hold, b = 0.0, 0.0, r.copy()
                joints = np.zeros(n)
        else:
            hold = 0.0
    elif hit:
        active, hold, count = 1.0, 0.0, count + 1.0
        if first < 0:
            first = t
    if active:
        for i in range(n):
            joints[i] = max(joints[i], 1.0 if ratios[i] >= 1.0 else 0.0)
    else:
        b = b + a_b * (r - b)
    new[:n], new[n:2 * n], new[2 * n:3 * n] = r, b, e
    new[5 * n:6 * n] = joints
    new[k], new[k + 1], new[k + 2], new[k + 3], new[k + 4] = active, count, first, ratio, hold
    return new


@stage
def reaction_values(reaction: int, c: float, active: bool, joints: np.ndarray,
                    posture_stiffness_scale: float, stiffness_scale: float) -> np.ndarray:
    """The reaction vector (gate, stiffness scale, stop, reseat; n joint gates; n posture
    scales) for blend c and the joints that carry the contact (blocks/collision.py)."""
    n = len(joints)
    out = np.ones(4 + 2 * n)
    out[2], out[3] = 0.0, 0.0
    if reaction == YIELD_NULLSPACE:
        for i in range(n):
            out[4 + i] = 1.0 - c * joints[i]
            out[4 + n + i] = 1.0 - c * joints[i] * (1.0 - posture_stiffness_scale)
    elif reaction == COMPLIANT:
        out[0], out[1] = 1.0 - c, 1.0 - c * (1.0 - stiffness_scale)
        out[3] = 1.0 if active or c > 0.0 else 0.0
        for i in range(n):
            out[4 + i] = 1.0 - c
    elif reaction == STOP:
        out[0] = 0.0 if active else 1.0
        out[2] = 1.0 if active else 0.0
        out[3] = 1.0 if active else 0.0
    return out


@stage
def monitor_tick(x: np.ndarray, blend: np.ndarray, reaction_now: np.ndarray, reaction: int,
                 a_c: float, posture_scale: float, stiffness_scale: float,
                 thresholds_inv: np.ndarray, period: float, a_o: float, a_b: float,
                 release_fraction: float, release_hold: float, v: np.ndarray, M: np.ndarray,
                 bias: np.ndarray, tau: np.ndarray, sensed: np.ndarray, has_sensed: bool,
                 t: float):
    """CollisionMonitor.tick: (monitor state, blend state [c, stopped, held joints],
    reaction vector) next (reaction_blend: c follows the latched collision; stop latches)."""
    n = len(v)
    k = 6 * n + n * n
    new = monitor_step(x, thresholds_inv, period, a_o, a_b, release_fraction, release_hold,
                       v, M, bias, tau, sensed, has_sensed, t)
    active = new[k] > 0.5
    if not active and not x[k] and blend[0] == 0.0 and not blend[1]:
        return new, blend.copy(), reaction_now.copy()     # normal and staying so
    joints = new[5 * n:6 * n]
    held = blend[2:]
    used = joints.copy() if active else held.copy()
    stopped = blend[1]
    if reaction == STOP:
        stopped = 1.0 if (active or stopped) else 0.0
        c = stopped
    else:
        c = blend[0] + a_c * ((1.0 if active else 0.0) - blend[0])
        if not active and c < 1e-6:
            c = 0.0
    nb = np.empty(2 + n)
    nb[0], nb[1] = c, stopped
    keep = stopped if reaction == STOP else c > 0
    for i in range(n):
        nb[2 + i] = used[i] if keep else 0.0
    return new, nb, reaction_values(reaction, c, active or stopped != 0.0, used,
                                    posture_scale, stiffness_scale)


# --------------------------------------------------------------------------- the robot loop
@stage
def status_check(state: np.ndarray, velocity_limits: np.ndarray) -> int:
    """A robot status [q; v] checked: -2 if not finite, the first joint over its speed limit
    |v_i| > limit_i, else -1."""
    if not all_finite(state):
        return -2
    n = len(velocity_limits)
    for i in range(n):
        if abs(state[n + i]) > velocity_limits[i]:
            return i
    return -1


@stage
def all_finite(x: np.ndarray) -> bool:
    """Whether every entry of x is finite (a command checked before it is sent)."""
    for v in x:
        if not math.isfinite(v):
            return False
    return True


# ------------------------------------------------------------------ the packed configuration
#: Integer settings, by position in the int array (flags are 0/1).
INTS = ("n", "m", "nx", "spatial", "clip", "frame", "variable", "live", "tank", "dob",
        "known_dob", "ismc", "zmode", "known_ismc", "force", "target_inertia", "monitor",
        "reaction", "gated", "posture_scale", "jgate", "posture", "jdob", "guard", "holds",
        "stop", "limits", "aw_ismc", "applied", "robot_gravity", "driver", "own", "franky",
        "delay", "rate", "rate_flags",
        # the robot loop's own call (loop_tick): how it finishes the bias, its reference
        # source, its log row
        "bias_mode", "ref_source", "anchored", "log_state",
        # state slices: start of each part of the held state
        "s_dob", "n_dob", "s_ismc", "n_ismc", "s_own", "s_replica", "n_replica", "s_mon",
        "n_mon", "s_blend", "s_react", "s_tank", "s_jdob", "n_jdob", "s_z", "s_w",
        "s_last")
I = namedtuple("IntIndex", INTS)(*range(len(INTS)))
#: Float scalars, by position.
SCALARS = ("T", "d_max", "phi", "max_condition", "a", "tank_hi", "tank_lo", "tank_refill",
           "margin", "guard_w", "guard_fraction", "guard_damping", "a_c", "mon_posture_scale",
           "mon_stiffness_scale", "mon_T", "a_o", "a_b", "release_fraction", "release_hold",
           "yield_tolerance", "ref_ramp")
S = namedtuple("ScalarIndex", SCALARS)(*range(len(SCALARS)))
#: Arrays, each (start, rows, cols) in the int table after INTS.
ARRAYS = ("K", "B", "g0", "g1", "g2", "g3", "D", "V", "c", "TA", "G", "offset", "lo", "hi",
          "kp", "posture_q", "lower", "upper", "velocity", "tau_limits", "stop_D", "own_step",
          "step", "md", "R_base", "thresholds_inv", "damping", "ref_A", "ref_w", "ref_phase",
          "ref_c", "ref_offset")
#: The observers' matrices, block-diagonal per axis or joint (85-90 % zeros): pack keeps
#: them by their nonzeros (``<name>_nz`` their values row by row, the int array
#: ``<name>_csr`` = [rows; row starts (rows + 1); columns]), which the tick multiplies
#: (csr_mat_vec: the same sums as the dense product).
SPARSE = ("Ad", "Bd", "Cd", "Aj", "Bj", "Cj")
SP = namedtuple("SparseIndex", SPARSE)(*range(len(SPARSE)))
ARRAYS = ARRAYS + tuple(f"{name}_nz" for name in SPARSE)
A = namedtuple("ArrayIndex", ARRAYS)(*range(len(ARRAYS)))
#: Integer arrays (row indices), each (start, length) in the int table after ARRAYS', their
#: values after the tables.
INT_ARRAYS = ("rows", "rot_index", "rot_component", "log_positions", "log_gather") + \
    tuple(f"{name}_csr" for name in SPARSE)
IA = namedtuple("IntArrayIndex", INT_ARRAYS)(*range(len(INT_ARRAYS)))


def _nonzeros(a) -> Tuple[np.ndarray, np.ndarray]:
    """(values, [rows; row starts; columns]) of a matrix's nonzeros, row by row."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    r, c = np.nonzero(a)                        # row-major: columns ascending in a row
    starts = np.searchsorted(r, np.arange(a.shape[0] + 1))
    return a[r, c], np.concatenate(([a.shape[0]], starts, c)).astype(np.int64)


def pack(values: Dict[str, object]) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ints, scalars, floats) of the settings ``values`` (names of INTS, SCALARS, ARRAYS,
    INT_ARRAYS and SPARSE, each name in one of them; missing ones 0 or empty): the kernel's
    configuration."""
    derived = {f"{n}_nz" for n in SPARSE} | {f"{n}_csr" for n in SPARSE}
    unknown = set(values) - set(INTS) - set(SCALARS) - set(ARRAYS) - set(INT_ARRAYS) - \
        set(SPARSE) | (set(values) & derived)
    if unknown:
        raise KeyError(f"stages.pack: unknown settings {sorted(unknown)}")
    values = dict(values)
    for name in SPARSE:
        if name in values:
            values[f"{name}_nz"], values[f"{name}_csr"] = _nonzeros(values.pop(name))
    index_arrays = [np.asarray(values.get(name, ()), dtype=np.int64).ravel()
                    for name in INT_ARRAYS]
    table = len(INTS) + 3 * len(ARRAYS)
    ints = np.zeros(table + 2 * len(INT_ARRAYS) + sum(len(a) for a in index_arrays),
                    dtype=np.int64)
    at = table + 2 * len(INT_ARRAYS)
    for k, a in enumerate(index_arrays):
        ints[table + 2 * k:table + 2 * k + 2] = (at, len(a))
        ints[at:at + len(a)] = a
        at += len(a)
    for name in INTS:
        ints[getattr(I, name)] = int(values.get(name, 0))
    scalars = np.array([float(values.get(name, 0.0)) for name in SCALARS])
    chunks: List[np.ndarray] = []
    at = 0
    for k, name in enumerate(ARRAYS):
        a = np.asarray(values.get(name, np.zeros((0, 0))), dtype=float)
        a = a.reshape(1, -1) if a.ndim <= 1 else a          # a vector: one row
        rows, cols = a.shape
        base = len(INTS) + 3 * k
        ints[base:base + 3] = (at, rows, cols)
        chunks.append(a.ravel())
        at += a.size
    return ints, scalars, np.concatenate(chunks) if chunks else np.zeros(0)


@stage(inline=True)
def vec(ints: np.ndarray, floats: np.ndarray, k: int) -> np.ndarray:
    """Array ``k`` of the packed configuration, flat (a view)."""
    base = len(INTS) + 3 * k
    start, rows, cols = ints[base], ints[base + 1], ints[base + 2]
    return floats[start:start + rows * cols]


@stage(inline=True)
def mat(ints: np.ndarray, floats: np.ndarray, k: int) -> np.ndarray:
    """Array ``k`` of the packed configuration as its matrix (a view)."""
    base = len(INTS) + 3 * k
    start, rows, cols = ints[base], ints[base + 1], ints[base + 2]
    return floats[start:start + rows * cols].reshape((rows, cols))


@stage(inline=True)
def index(ints: np.ndarray, k: int) -> np.ndarray:
    """Integer array ``k`` of the packed configuration (INT_ARRAYS: row indices; a view)."""
    base = len(INTS) + 3 * len(ARRAYS) + 2 * k
    start, length = ints[base], ints[base + 1]
    return ints[start:start + length]


# ------------------------------------------------------------------ the stages of the law
@stage(inline=True)
def clip_reference(x: np.ndarray, ref: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The reference with x_d moved to within c of x: x_d* = x - sat_c(x - x_d)."""
    out = ref.copy()
    for i in range(len(x)):
        e = x[i] - ref[i]
        if abs(e) > c[i]:
            out[i] = x[i] - math.copysign(c[i], e)
    return out


@stage(inline=True)
def impedance_fixed(stack, g0, g1, g2, g3, m: int) -> np.ndarray:
    """u_nom = ((((g0 x + g1 x') + g2 x_d) + g3 x_d') + x_d'') elementwise, as the block's
    MatrixGain sums its diagonal blocks."""
    u = g0 * stack[:m]
    u += g1 * stack[m:2 * m]
    u += g2 * stack[2 * m:3 * m]
    u += g3 * stack[3 * m:4 * m]
    u += stack[4 * m:]
    return u


@stage(inline=True)
def unit_vector_law(s2: np.ndarray, d_max: float, phi: float) -> np.ndarray:
    """u_ismc = -d_max s2 / max(|s2|, phi) (paper Eq. 21; 0 where s2 = 0 and phi = 0)."""
    acc = 0.0
    for v in s2:
        acc += v * v
    denom = max(math.sqrt(acc), phi)
    out = np.zeros(len(s2))
    if denom == 0.0:
        return out
    for i in range(len(s2)):
        out[i] = -d_max * s2[i] / denom
    return out


@stage(inline=True)
def csr_mat_vec(values: np.ndarray, index: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A x of a matrix packed by its nonzeros (pack's SPARSE: ``values`` row by row,
    ``index`` = [rows; row starts; columns]), each row summed in column order over its
    nonzeros: mat_vec's sums, since a zero's product adds nothing to a finite sum."""
    rows = index[0]
    y = np.zeros(rows)
    for i in range(rows):
        acc = 0.0
        for k in range(index[1 + i], index[2 + i]):
            acc += values[k] * x[index[rows + 2 + k]]
        y[i] = acc
    return y


@stage(inline=True)
def sparse(ints: np.ndarray, floats: np.ndarray, k: int, x: np.ndarray) -> np.ndarray:
    """A x of SPARSE[k] (SP) of the packed configuration (csr_mat_vec)."""
    return csr_mat_vec(vec(ints, floats, len(ARRAYS) - len(SPARSE) + k),
                       index(ints, len(INT_ARRAYS) - len(SPARSE) + k), x)


@stage
def error_state_matrix(K: np.ndarray, B: np.ndarray, V: np.ndarray, has_frame: bool,
                       T: float) -> np.ndarray:
    """T A_z, A_z = [[0, I], [-K, -B]] of the error state (paper Eq. 15), K and B per axis of
    frame V (V diag(K) V^T): the ISMC integral's step matrix for gains given at the tick."""
    m = len(K)
    Az = np.zeros((2 * m, 2 * m))
    for i in range(m):
        Az[i, m + i] = 1.0
    if has_frame:
        for i in range(m):
            for j in range(m):
                kk, bb = 0.0, 0.0
                for c in range(m):
                    kk += V[i, c] * K[c] * V[j, c]
                    bb += V[i, c] * B[c] * V[j, c]
                Az[m + i, j] = -kk
                Az[m + i, m + j] = -bb
    else:
        for i in range(m):
            Az[m + i, i] = -K[i]
            Az[m + i, m + i] = -B[i]
    return T * Az


@stage(inline=True)
def put(out: np.ndarray, k: int, part: np.ndarray) -> int:
    """``part`` written into ``out`` from ``k``; the position after it."""
    out[k:k + len(part)] = part
    return k + len(part)


@stage(inline=True)
def cat(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(len(a) + len(b))
    out[:len(a)] = a
    out[len(a):] = b
    return out


@stage
def measured_correction(ints: np.ndarray, sc: np.ndarray, x: np.ndarray, dtau: np.ndarray,
                        Minv: np.ndarray, J: np.ndarray) -> np.ndarray:
    """The held state (a new array) with the last period's torque corrected by ``dtau`` =
    tau_acted - tau_predicted [N m] (the robot's report, e.g. a late answer the robot did
    not apply in time): the joint DOB's q''_prev += A^-1 dtau, the task DOB's u_prev += J
    A^-1 dtau (both observers then see the torque that acted), the monitor's h - tau -=
    dtau, and the ISMC's integral z_2 -= T J A^-1 dtau, so that a known deficit of torque
    is not a disturbance to reject: its motion is left to the impedance."""
    n, m = ints[I.n], ints[I.m]
    x = x.copy()
    dqdd = mat_vec(Minv, dtau)
    du = mat_vec(J, dqdd)
    if ints[I.dob] and ints[I.applied]:
        end = ints[I.s_dob] + ints[I.n_dob]
        x[end - m:end] += du
    if ints[I.jdob] and ints[I.applied]:
        end = ints[I.s_jdob] + ints[I.n_jdob]
        x[end - n:end] += dqdd
    if ints[I.monitor]:
        s = ints[I.s_mon]
        x[s + 4 * n:s + 5 * n] -= dtau
    if ints[I.ismc]:
        s = ints[I.s_z] if ints[I.zmode] else ints[I.s_ismc]
        x[s + m:s + 2 * m] -= sc[S.T] * du
    return x


# ------------------------------------------------------------------ the composed tick
@stage
def controller_tick(ints: np.ndarray, sc: np.ndarray, fl: np.ndarray, x: np.ndarray,
                    seat: np.ndarray, t: float, state: np.ndarray, ref_in: np.ndarray,
                    M: np.ndarray, bias: np.ndarray, tau_g: np.ndarray, p: np.ndarray,
                    R: np.ndarray, J_full: np.ndarray, Jdv_full: np.ndarray, f: np.ndarray,
                    sensed: np.ndarray, has_sensed: bool, sw: np.ndarray, kb: np.ndarray,
                    dtau: np.ndarray, out: np.ndarray) -> None:
    """One tick of the controller (module docstring) into ``out`` (FusedController's
    layout) from the held state ``x``, the SlidingModeLaw's ``seat``, the time t [s], the
    estimated state [q; v], the reference [x_d; x_d'; x_d''] and pydrake's model quantities
    at the state (A, C q' - g + D q', tau_g, the hand's p, R, Jacobian and J'q' rows); the
    optional inputs (external wrench f, the F/T sensor's J_s^T F, a live session's switches
    sw, the gains kb) are empty where the case has none. ``dtau`` (n, or empty): the torque
    that acted over the last period less the one the driver replica predicted, as the robot
    reports it (controller.driver_model.measured); the observers' and the ISMC's memories of
    that period are corrected by it first (measured_correction)."""
    n, m = ints[I.n], ints[I.m]
    T = sc[S.T]
    q, v = state[:n], state[n:]
    has_frame = ints[I.frame] == 1
    V = mat(ints, fl, A.V)
    Kc = vec(ints, fl, A.K)
    # the model
    xt, xdot, J, Jdv, Minv, _, Jbar = task_model(
        M, p, R, J_full, Jdv_full, v, ints[I.spatial] == 1, index(ints, IA.rows),
        index(ints, IA.rot_index), index(ints, IA.rot_component),
        ref_in[index(ints, IA.rot_index)], mat(ints, fl, A.R_base),
        sc[S.max_condition])
    if len(dtau):
        x = measured_correction(ints, sc, x, dtau, Minv, J)
    task_state = cat(xt, xdot)
    ref = ref_in
    if ints[I.clip]:
        ref = clip_reference(xt, ref_in, vec(ints, fl, A.c))
    stack = cat(task_state, ref)
    e_z = cat(xt - ref[:m], xdot - ref[m:2 * m])
    nxt = out[len(out) - ints[I.nx]:]        # the next held state: out's last segment
    # The defaults of the parts a case does without (zeros), and the few vectors written
    # in place, as slices of one array: one allocation, not a dozen.
    zeros = np.zeros(3 + 6 * m + 5 * n + 1)
    zo = 0
    # the impedance law (gains of the tick with a variable impedance, through the tank)
    Kt, Bt = Kc, vec(ints, fl, A.B)
    tank_out, zo = zeros[zo:zo + 3], zo + 3
    if ints[I.variable]:
        Kt, Bt = kb[:m].copy(), kb[m:].copy()
        if ints[I.tank]:
            s0 = ints[I.s_tank]
            ez = e_z
            if has_frame:
                ez = cat(mat_t_vec(V, e_z[:m]), mat_t_vec(V, e_z[m:]))
            Kt, added, level = tank_step(x[s0], x[s0 + 1:s0 + 1 + m], kb[:m], kb[m:],
                                            ez[:m], ez[m:], T, sc[S.tank_lo],
                                            sc[S.tank_hi], sc[S.tank_refill])
            tank_out[0], tank_out[1] = x[s0], added
            tank_out[2] = storage(Kt, ez[:m], ez[m:])
            nxt[s0] = level
            nxt[s0 + 1:s0 + 1 + m] = Kt
        u_nom = impedance_law(xt, xdot, ref, Kt, Bt, V, has_frame)
    elif has_frame:
        u_nom = mat_vec(mat(ints, fl, A.D), stack)
    else:
        u_nom = impedance_fixed(stack, vec(ints, fl, A.g0), vec(ints, fl, A.g1),
                                vec(ints, fl, A.g2), vec(ints, fl, A.g3), m)
    u = u_nom.copy()
    # the collision monitor's reaction (the one the last update wrote)
    monitor = ints[I.monitor] == 1
    reaction_code = ints[I.reaction]
    react = np.ones(4 + 2 * n)
    if monitor:
        react = x[ints[I.s_react]:ints[I.s_react] + 4 + 2 * n].copy()
    gated = ints[I.gated] == 1
    live = ints[I.live] == 1
    # force awareness: Lambda^-1 F (to the DOB and the ISMC), M_d^-1 F with a target inertia
    w_dob = zeros[:0]
    w_ismc = zeros[:0]
    lam, zo = zeros[zo:zo + m], zo + m
    if ints[I.force]:
        lam = mat_vec(J, mat_vec(Minv, mat_t_vec(J, f)))
        if live:
            on = lam * (1.0 if sw[2] > 0.5 else 0.0)
            if ints[I.known_dob]:
                w_dob = on
            if ints[I.known_ismc]:
                w_ismc = on
        else:
            if ints[I.known_dob]:
                w_dob = lam
            if ints[I.known_ismc]:
                w_ismc = f / vec(ints, fl, A.md) if ints[I.target_inertia] else lam
    known = len(w_ismc) > 0
    # the ISMC
    s2, zo = zeros[zo:zo + m], zo + m
    u_ismc, zo = zeros[zo:zo + m], zo + m
    W, zo = zeros[zo:zo + m], zo + m
    zmode = ints[I.zmode] == 1
    s_i = ints[I.s_ismc]
    if ints[I.ismc]:
        if not zmode:                   # SlidingModeLaw: s2 = e' + z_int + c (- W)
            for i in range(m):
                s2[i] = e_z[m + i] + x[s_i + m + i] + seat[m + i]
            if known:
                for i in range(m):
                    s2[i] = s2[i] - ((x[s_i + 2 * m + i] + seat[2 * m + i]) + T * w_ismc[i])
        else:                           # IntegralSlidingMode: s = e_z + z - [0; W]
            sz = ints[I.s_z]
            for i in range(m):
                s2[i] = e_z[m + i] + x[sz + m + i]
            if known:
                sw_ = ints[I.s_w]
                for i in range(m):
                    W[i] = x[sw_ + i] + T * w_ismc[i]
                    s2[i] -= W[i]
        if not (live and sw[1] < 0.5):
            u_ismc = unit_vector_law(s2, sc[S.d_max], sc[S.phi])
        if not gated or react[0] == 1.0:
            u += u_ismc
        else:
            u += react[0] * u_ismc
    # the task DOB
    d_hat, zo = zeros[zo:zo + m], zo + m
    s_d = ints[I.s_dob]
    xd = x[s_d:s_d + ints[I.n_dob]]
    if ints[I.dob]:
        arg = cat(xd, task_state)
        if len(w_dob):
            arg = cat(arg, w_dob)
        d_hat = sparse(ints, fl, SP.Cd, arg)                    # C_d [x_d; task state]
        if live:
            u += -d_hat * (1.0 if sw[0] > 0.5 else 0.0)
        elif not gated or react[0] == 1.0:
            u += -d_hat
        else:
            u += react[0] * -d_hat
    if ints[I.force] and ints[I.target_inertia]:
        u += f / vec(ints, fl, A.md) - lam
    if gated and react[1] != 1.0:       # ImpedanceSoftening
        e = xt - ref[:m]
        if has_frame:
            u += (1.0 - react[1]) * mat_vec(V, Kc * mat_t_vec(V, e))
        else:
            u += (1.0 - react[1]) * (Kc * e)
    # the joint DOB
    dhat_q, zo = zeros[zo:zo + n], zo + n
    s_j = ints[I.s_jdob]
    xj = x[s_j:s_j + ints[I.n_jdob]]
    if ints[I.jdob]:
        dhat_q = sparse(ints, fl, SP.Cj, cat(xj, state))       # C_j [x_j; q; v]
    # the actuator: a_0 = A^-1 tau_0 - d_hat_q (+ a_l), then the operational-space torque
    null = False
    a0, zo = zeros[zo:zo + n], zo + n
    scale = react[4 + n:]
    if ints[I.posture]:
        null = True
        if ints[I.posture_scale] and np.any(scale != 1.0):
            tau0 = mat_vec(mat(ints, fl, A.G), np.minimum(np.maximum(
                state - vec(ints, fl, A.offset), vec(ints, fl, A.lo)),
                vec(ints, fl, A.hi)))
            pe = np.minimum(np.maximum(q - vec(ints, fl, A.posture_q), -math.pi), math.pi)
            tau0 = tau0 + (1.0 - scale) * vec(ints, fl, A.kp) * pe
            a0 = mat_vec(Minv, tau0)
        else:
            a0 = posture_acceleration(Minv, mat(ints, fl, A.G), state,
                                         vec(ints, fl, A.offset), vec(ints, fl, A.lo),
                                         vec(ints, fl, A.hi))
    if ints[I.jdob]:
        dq = dhat_q
        if ints[I.jgate]:
            gate = react[4:4 + n]
            if not np.all(gate == 1.0):
                if np.all(gate == gate[0]):
                    dq = gate * dhat_q
                else:
                    dq = mat_vec(Minv, gate * mat_vec(M, dhat_q))
        if null:
            a0 = a0 - dq
        else:
            a0 = -dq
        null = True
    lower, upper = vec(ints, fl, A.lower), vec(ints, fl, A.upper)
    velocity = vec(ints, fl, A.velocity)
    margin, gw = sc[S.margin], sc[S.guard_w]
    gfrac, gdamp = sc[S.guard_fraction], sc[S.guard_damping]
    if ints[I.guard] and not limit_guard_idle(q, v, lower, upper, velocity, margin,
                                                    gfrac, True):
        a_l = limit_guard_acceleration(q, v, lower, upper, velocity, margin, gw, gfrac,
                                          gdamp)
        a0 = a0 + a_l if null else a_l
        null = True
    tau_raw, qdd = operational_space(M, bias, J, Jbar, Jdv, u, a0 if null else bias, null)
    u_applied = u
    hold, zo = zeros[zo:zo + n + m + 1], zo + n + m + 1
    yields = False
    if ints[I.holds]:
        mask, a_h, weight = limit_guard_held(q, v, qdd, lower, upper, velocity, margin, gw,
                                                gfrac, gdamp)
        if mask.any():
            qdd2, residual = hold_joints(J, M, qdd, a_h, mask, weight)
            qdd = qdd2
            tau_raw = mat_vec(M, qdd) + bias
            u_applied = u + residual
            ymax = 0.0
            for i in range(m):
                ymax = max(ymax, abs(residual[i]))
            yields = ymax > sc[S.yield_tolerance]
            for i in range(n):
                hold[i] = weight[i] if mask[i] else 0.0
            hold[n:n + m] = residual
            hold[n + m] = 1.0 if yields else 0.0
    if reaction_code == STOP and react[2] >= 0.5:        # StopOverride
        tau_raw = -tau_g - vec(ints, fl, A.stop_D) * v
    # torque limits, the robot's gravity, the driver replica
    tau = tau_raw
    flags, zo = zeros[zo:zo + n], zo + n
    reseat = False
    if ints[I.limits]:
        lim = vec(ints, fl, A.tau_limits)
        tau = np.minimum(np.maximum(tau_raw, -lim), lim)
        for i in range(n):
            if abs(tau_raw[i]) > lim[i]:
                flags[i] = 1.0
                reseat = True
    command = tau + tau_g if ints[I.robot_gravity] else tau
    acting = tau
    if (reaction_code == COMPLIANT or reaction_code == STOP) and react[3] > 0.5:
        reseat = True
    reseat = reseat or yields
    if ints[I.driver]:
        raw = command
        s_o, s_r, nr = ints[I.s_own], ints[I.s_replica], ints[I.n_replica]
        own_clip, zo = zeros[zo:zo + n], zo + n
        franky = ints[I.franky] == 1
        own_step = vec(ints, fl, A.own_step)
        if ints[I.own] and franky:   # within L T of the replica's filtered torque
            command, own_clip = own_step_limit(raw, x[s_r:s_r + n], x[s_o:s_o + n],
                                                  own_step)
            nxt[s_o:s_o + n] = command
            nxt[s_o + n:s_o + 2 * n] = 0.0
        elif ints[I.own]:
            command, own_clip, own_next = driver_step(x[s_o:s_o + 2 * n], raw, n, 0, 1.0,
                                                         own_step, True, False)
            nxt[s_o:s_o + 2 * n] = own_next
        step = vec(ints, fl, A.step)
        rate = ints[I.rate] == 1
        applied, limited, rep_next = driver_step(x[s_r:s_r + nr], command, n,
                                                    ints[I.delay], sc[S.a],
                                                    step if rate else x[s_r:s_r + n], rate,
                                                    franky)
        nxt[s_r:s_r + nr] = rep_next
        acting = (applied + tau) + -raw
        if ints[I.rate_flags]:       # the robot's limiter, or the own one
            reseat = reseat or limited.any() or own_clip.any()
    u_dob = u_applied
    if ints[I.applied]:              # what the acting (clipped) torque commands
        qdd = mat_vec(Minv, acting - bias)
        u_dob = mat_vec(J, qdd) + Jdv
    # the ISMC's update
    if ints[I.ismc]:
        ni = ints[I.n_ismc]
        TA = mat(ints, fl, A.TA)
        if not zmode:                   # [z_int; W_int] += M [e_z; w]
            nxt[s_i:s_i + ni] = x[s_i:s_i + ni] + mat_vec(TA, cat(e_z, w_ismc)
                                                             if known else e_z)
        else:                           # IntegralSlidingMode: z re-seated where a limit acted
            nxt[s_i:s_i + ni] = x[s_i:s_i + ni]
            sz = ints[I.s_z]
            z = x[sz:sz + 2 * m].copy()
            if known:
                nxt[ints[I.s_w]:ints[I.s_w] + m] = W
            reseat = reseat and ints[I.aw_ismc] != 0
            if reseat and ints[I.aw_ismc] == 1:           # freeze
                nxt[sz:sz + 2 * m] = z
            else:
                if live:                # any change of the switches re-seats
                    sl = ints[I.s_last]
                    now = cat(sw, cat(Kt, Bt))
                    if now[1] < 0.5 or not (now[0] == x[sl] and now[1] == x[sl + 1]
                                            and now[2] == x[sl + 2]):
                        reseat = True
                    nxt[sl:sl + 3 + 2 * m] = now
                if reseat:
                    z = -e_z
                    if known:
                        for i in range(m):
                            z[m + i] += W[i]
                if ints[I.variable]:     # the gains of the tick (the tank's K)
                    TA = error_state_matrix(Kt, Bt, V, has_frame, T)
                step_z = mat_vec(TA, e_z)
                nxt[sz:sz + 2 * m] = z - step_z
    # the observers' updates
    if ints[I.dob]:
        arg = cat(task_state, u_dob)
        if len(w_dob):
            arg = cat(arg, w_dob)
        nxt[s_d:s_d + ints[I.n_dob]] = sparse(ints, fl, SP.Ad, xd) + \
            sparse(ints, fl, SP.Bd, arg)
    if ints[I.jdob]:
        nxt[s_j:s_j + ints[I.n_jdob]] = sparse(ints, fl, SP.Aj, xj) + \
            sparse(ints, fl, SP.Bj, cat(state, qdd))
    # write the tick
    k = put(out, 0, tau)
    k = put(out, k, command)
    k = put(out, k, task_state)
    k = put(out, k, ref_in)
    k = put(out, k, u_nom)
    k = put(out, k, u)
    k = put(out, k, d_hat)
    k = put(out, k, s2)
    k = put(out, k, u_ismc)
    k = put(out, k, dhat_q)
    k = put(out, k, tau_raw)
    k = put(out, k, flags)
    if ints[I.variable] and not live:
        out[k:k + m] = Kt
        out[k + m:k + 2 * m] = Bt
        k += 2 * m
    if ints[I.tank]:
        out[k:k + 3] = tank_out
        k += 3
    if ints[I.holds]:
        out[k:k + n + m + 1] = hold
        k += n + m + 1
    if monitor:
        s_m, nm = ints[I.s_mon], ints[I.n_mon]
        kk = 6 * n + n * n
        xm = x[s_m:s_m + nm]
        s_b = ints[I.s_blend]
        new_m, new_b, new_r = monitor_tick(
            xm, x[s_b:s_b + 2 + n], react, reaction_code, sc[S.a_c],
            sc[S.mon_posture_scale], sc[S.mon_stiffness_scale],
            vec(ints, fl, A.thresholds_inv),
            sc[S.mon_T], sc[S.a_o], sc[S.a_b], sc[S.release_fraction],
            sc[S.release_hold], v, M, bias, acting, sensed, has_sensed, t)
        nxt[s_m:s_m + nm] = new_m
        nxt[s_b:s_b + 2 + n] = new_b
        sr = ints[I.s_react]
        nxt[sr:sr + 4 + 2 * n] = new_r
        k = put(out, k, xm[kk:kk + 4])
        k = put(out, k, xm[2 * n:3 * n])
        k = put(out, k, xm[:n])
        k = put(out, k, xm[5 * n:6 * n])
        k = put(out, k, react)


@stage
def finish_bias(bias_in: np.ndarray, tau_g: np.ndarray, damping: np.ndarray,
                state: np.ndarray, mode: int) -> np.ndarray:
    """The model's bias from the one pydrake gives (task_state.model_calls; ``mode``,
    task_state.bias_mode): 0 as given (an inverse dynamics that is the bias), 1 C q' - tau_g,
    2 C q' (the robot's torque space); each + D q' where ``damping`` D is not empty [N m]."""
    if mode == 0:
        return bias_in
    n = len(bias_in)
    bias = np.empty(n)
    for i in range(n):
        b = bias_in[i] - tau_g[i] if mode == 1 else bias_in[i]
        bias[i] = b + damping[i] * state[n + i] if len(damping) else b
    return bias


@stage
def loop_tick(ints: np.ndarray, sc: np.ndarray, fl: np.ndarray, x: np.ndarray,
              seat: np.ndarray, t: float, state: np.ndarray, ref: np.ndarray, M: np.ndarray,
              bias_in: np.ndarray, tau_g: np.ndarray, Xt: np.ndarray, J_full: np.ndarray,
              Jdv_full: np.ndarray, sensed: np.ndarray, dtau: np.ndarray, out: np.ndarray,
              row: np.ndarray) -> bool:
    """The robot loop's tick as one compiled call, from pydrake's values as it gives them
    (task_state.model_calls: A, the bias before it is finished, tau_g, the hand's pose
    transposed, Xt = [R p]^T (4 x 3; 1 x 3: p alone; C-ordered either way, one compiled
    signature), its Jacobian and J'q'): the bias finished as
    model_quantities finishes it (finish_bias), the reference at t where the loop's source is a
    Lissajous curve (``ref_source``: lissajous_reference, + the anchor's offset where
    ``anchored``; written into ``ref``, else ``ref`` is the reference), controller_tick into
    ``out``, and the log ``row``: t, the state from column ``log_state``, the tick's logged
    outputs (``out[log_gather]`` at ``log_positions``). ``sensed`` (n, or empty): the F/T
    sensor's J_s^T F; ``dtau``: controller_tick's. Whether the command is finite (else the
    row is not the log's: the caller stops)."""
    n, m = ints[I.n], ints[I.m]
    bias = finish_bias(bias_in, tau_g, vec(ints, fl, A.damping), state, ints[I.bias_mode])
    if ints[I.ref_source] == 1:
        r = lissajous_reference(t, vec(ints, fl, A.ref_A), vec(ints, fl, A.ref_w),
                                vec(ints, fl, A.ref_phase), vec(ints, fl, A.ref_c),
                                sc[S.ref_ramp])
        offset = vec(ints, fl, A.ref_offset)
        for i in range(3 * m):
            ref[i] = r[i] + offset[i] if ints[I.anchored] else r[i]
    p = Xt[3].copy() if ints[I.spatial] else Xt[0].copy()
    R = np.eye(3)
    if ints[I.spatial]:
        for i in range(3):
            for j in range(3):
                R[i, j] = Xt[j, i]
    none = dtau[:0]                                 # no f, sw, kb in the robot loop
    controller_tick(ints, sc, fl, x, seat, t, state, ref, M, bias, tau_g, p, R, J_full,
                    Jdv_full, none, sensed, len(sensed) > 0, none, none, dtau, out)
    row[0] = t
    s0 = ints[I.log_state]
    for i in range(2 * n):
        row[s0 + i] = state[i]
    positions, gather = index(ints, IA.log_positions), index(ints, IA.log_gather)
    for i in range(len(positions)):
        row[positions[i]] = out[gather[i]]
    return all_finite(out[n:2 * n])
