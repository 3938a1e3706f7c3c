"""Is the linear part of the loop stable behind a robot driver? One decoupled task axis,
exactly discretised at the controller period T:

    plant      x_{k+1} = x_k + T v_k + T^2/2 a_k,   v_{k+1} = v_k + T a_k     (x'' = a)
    law        u_k = -K x_k - B v_k - d_hat_k                                (impedance, e = x)
    DOB        d_hat_k = C xi_k + D v_k,  xi_{k+1} = A xi_k + B_v v_k + B_u w_k  (the
               product's own DiscreteQFilter.observer_matrices), w_k = u_k for a naive DOB,
               w_k = a_k for one told the torque that acts (controller.driver_model)
    driver     y_k = alpha u_k + (1 - alpha) y_{k-1} (low-pass),  a_k = y_{k-d} (delay)
    sensors    (a differentiated velocity, cutoff f_v) the law and the DOB read
               v_m,k = beta (x_k - x_{k-1}) / T + (1 - beta) v_m,k-1 instead of v_k
               (robot.driver.velocity.differentiate); a measurement delay adds to d (a delay
               anywhere in the loop has the same characteristic polynomial, and a
               driver-aware DOB replays the sum: DriverModelConfig.replica_delay)

With an exact model every task axis is such a double integrator (x'' = u + d), so the loop is
stable iff the spectral radius of its transition matrix is below 1. Left out: the ISMC and
the rate limit (nonlinear), encoder quantization and noise. The null space is checked mode
by mode with the same matrix (check_posture_loop).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from drake_imp.control.blocks.driver_model import lowpass_coefficient
from drake_imp.control.control_math import DiscreteQFilter


def loop_matrix(K: float, B: float, period: float, delay: int = 0,
                cutoff_hz: Optional[float] = None, dob_time_constant: Optional[float] = None,
                dob_order: int = 2, aware: bool = False,
                differentiate_hz: Optional[float] = None) -> np.ndarray:
    """The transition matrix of the decoupled linear loop (see the module docstring).
    State: [x, v, y_{k-1}, a-buffer (d), DOB state (r + 2)] and, with a differentiated
    velocity, [x_{k-1}, v_m,k-1]."""
    T, d = float(period), int(delay)
    alpha = lowpass_coefficient(T, cutoff_hz)
    if dob_time_constant is not None:
        Ad, Bv, Bu, Cd, Dd = DiscreteQFilter.design(dob_time_constant, dob_order,
                                                    T).observer_matrices(1)
    else:
        Ad = np.zeros((0, 0))
        Bv = Bu = np.zeros((0, 1))
        Cd, Dd = np.zeros((1, 0)), np.zeros((1, 1))
    nd = Ad.shape[0]
    ns = 2 if differentiate_hz else 0
    n = 3 + d + nd + ns
    ix, iv, iy, ib, io = 0, 1, 2, 3, 3 + d       # x, v, y_{k-1}, buffer y_{k-1..k-d}, DOB
    ip, im = 3 + d + nd, 4 + d + nd               # x_{k-1}, v_m,k-1 (differentiated v)

    # Each quantity of tick k as a row vector over the state.
    def unit(i):
        e = np.zeros(n)
        e[i] = 1.0
        return e
    if ns:                                        # the velocity the controller reads
        beta = lowpass_coefficient(T, differentiate_hz)
        v_row = beta * (unit(ix) - unit(ip)) / T + (1.0 - beta) * unit(im)
    else:
        v_row = unit(iv)
    dhat = Cd[0] @ np.eye(n)[io:io + nd] + Dd[0, 0] * v_row if nd else np.zeros(n)
    u = -K * unit(ix) - B * v_row - dhat
    y = alpha * u + (1.0 - alpha) * unit(iy)
    a = y if d == 0 else unit(ib + d - 1)         # y_{k-d}: the oldest in the buffer
    M = np.zeros((n, n))
    M[ix] = unit(ix) + T * unit(iv) + 0.5 * T * T * a
    M[iv] = unit(iv) + T * a
    if ns:
        M[ip] = unit(ix)
        M[im] = v_row
    M[iy] = y
    if d:
        M[ib] = y                                  # newest first
        for j in range(1, d):
            M[ib + j] = unit(ib + j - 1)
    if nd:
        w = a if aware else u
        M[io:io + nd] = Ad @ np.eye(n)[io:io + nd] + np.outer(Bv[:, 0], v_row) + \
            np.outer(Bu[:, 0], w)
    return M


def spectral_radius(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M)))) if M.size else 0.0


@dataclass
class LoopVerdict:
    stable: bool
    radius: float
    key: str = ""            # the key a fix changes (relative to the controller)
    fix: str = ""            # a setting that passes, as YAML
    part: str = "task"       # which loop: "task" (one task axis) or "posture" (null space)


def check_linear_loop(K, B, period: float, delay: int, cutoff_hz: Optional[float],
                      dob_time_constant: Optional[float], dob_order: int = 2,
                      aware: bool = False, differentiate_hz: Optional[float] = None
                      ) -> LoopVerdict:
    """Stable on every task axis (K, B one value per axis)? If not, a setting that passes:
    the DOB told the torque that acts (driver_model mirror), else a larger DOB time
    constant, else a lower impedance bandwidth (same damping ratio)."""
    K, B = np.atleast_1d(np.asarray(K, float)), np.atleast_1d(np.asarray(B, float))
    K, B = np.broadcast_arrays(K, B)

    def radius(tau=dob_time_constant, aware_=aware, scale=1.0) -> float:
        return max(spectral_radius(loop_matrix(k / scale ** 2, b / scale, period, delay,
                                               cutoff_hz, tau, dob_order, aware_,
                                               differentiate_hz))
                   for k, b in zip(K, B))
    rho = radius()
    if rho < 1.0 - 1e-12:
        return LoopVerdict(True, rho)
    if dob_time_constant is not None and not aware and radius(aware_=True) < 1.0 - 1e-12:
        return LoopVerdict(False, rho, "driver_model", "driver_model: {mirror: true}")
    if dob_time_constant is not None:
        for i in range(1, 40):
            tau = dob_time_constant * 1.25 ** i
            if radius(tau=tau) < 1.0 - 1e-12:
                return LoopVerdict(False, rho, "dob.time_constant",
                                   f"dob: {{time_constant: {tau:.3g}}}")
    for i in range(1, 40):
        scale = 1.25 ** i
        if radius(scale=scale) < 1.0 - 1e-12:
            k, b = float(K.max()) / scale ** 2, float(B.max()) / scale
            return LoopVerdict(False, rho, "impedance",
                               f"impedance: {{stiffness: {k:.4g}, damping: {b:.4g}}}")
    return LoopVerdict(False, rho)


def posture_modes(A: np.ndarray, Kp: np.ndarray, Kd: np.ndarray):
    """(K, B) of each mode of the posture PD q'' = A^-1 (-Kp q - Kd q'): the eigenvectors phi
    of A with K = phi^T Kp phi / phi^T A phi, B = phi^T Kd phi / phi^T A phi (exact for
    uniform gains; the fast modes of a light wrist are the ones a delay destabilises)."""
    lam, vec = np.linalg.eigh(A)
    Kp, Kd = np.diag(np.asarray(Kp, float)), np.diag(np.asarray(Kd, float))
    return [(float(p @ Kp @ p) / l, float(p @ Kd @ p) / l) for l, p in zip(lam, vec.T)]


def check_posture_loop(A, Kp, Kd, period: float, delay: int, cutoff_hz: Optional[float],
                       joint_dob_time_constant: Optional[float], aware: bool = False,
                       differentiate_hz: Optional[float] = None) -> LoopVerdict:
    """The null-space posture loop behind the driver, mode by mode (posture_modes), with the
    joint DOB (order 2) when the case has one. If unstable: driver_model (mirror) when that
    is stable, else the posture gains scaled down (same damping ratio) until stable: ``fix``
    holds the scale s (Kp / s^2, Kd / s)."""
    modes = posture_modes(A, Kp, Kd)

    def radius(aware_=aware, scale=1.0) -> float:
        return max(spectral_radius(loop_matrix(k / scale ** 2, b / scale, period, delay,
                                               cutoff_hz, joint_dob_time_constant, 2, aware_,
                                               differentiate_hz))
                   for k, b in modes)
    rho = radius()
    if rho < 1.0 - 1e-12:
        return LoopVerdict(True, rho, part="posture")
    if joint_dob_time_constant is not None and not aware and radius(aware_=True) < 1 - 1e-12:
        return LoopVerdict(False, rho, "driver_model", "driver_model: {mirror: true}",
                           "posture")
    for i in range(1, 60):
        scale = 1.25 ** i
        if radius(scale=scale) < 1.0 - 1e-12:
            return LoopVerdict(False, rho, "nullspace", f"{scale:.6g}", "posture")
    return LoopVerdict(False, rho, "nullspace", part="posture")
