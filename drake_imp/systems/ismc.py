"""Integral sliding mode control with the impedance as sliding dynamics (paper Eqs. 14-21).

e_z = [e; e'], s = e_z + z, z' = -A_z e_z, z(0) = -e_z(0)  =>  s(0) = 0 (no reaching phase).
u_ismc = -d_max s2 / max(|s2|, phi), s2 = B_z^T s (the velocity half) [m/s^2].
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from ..control_math import error_state_matrix, ismc_control


class IntegralSlidingMode(LeafSystem):
    """Input ``error_state`` (2m: e_z = [x - x_d; x' - x_d'], see tracking_error) and, with
    anti-windup, ``saturated`` (1); outputs
    ``sliding_variable`` (m: s2 [m/s]) and ``u_ismc`` (m) [m/s^2].

    Discrete state z (2m), z(0) = -e_z(0) set by an initialization event, so s(0) = 0 exactly.
    z is integrated by the rectangle rule at the controller period T, z[k+1] = z[k] - T A_z
    e_z[k]. With that rule the velocity half obeys
        s2[k+1] - s2[k] = T (mean error acceleration over the step - u_nom[k]),
    so s2 stays exactly 0 when the loop moves like the undisturbed *digital* impedance loop
    (a discrete-time ISMC). A trapezoidal z would pull the loop toward the continuous ideal
    instead, i.e. away from the digital nominal by its own sampling error (0.75 mm on the
    paper's Lissajous at 1 kHz, measured).
    """

    ANTI_WINDUP = ("none", "freeze", "reset")

    def __init__(self, stiffness, damping, d_max: float, boundary_layer: float = 0.0,
                 period: float = 0.001, anti_windup: str = "none",
                 known_acceleration: bool = False, live: bool = False):
        super().__init__()
        K = np.asarray(stiffness, dtype=float)
        B = np.asarray(damping, dtype=float)
        m = self.m = len(K)
        self.T, self.d_max, self.phi = float(period), float(d_max), float(boundary_layer)
        self.A = error_state_matrix(K, B)
        self._TA = self.T * self.A
        self._e = self.DeclareVectorInputPort("error_state", 2 * m)
        # Force awareness: a known acceleration w (m; Lambda^-1 F_ext, or M_d^-1 F_ext with a
        # target inertia, over the last period) is part of the desired error dynamics
        # e'' + B e' + K e = w, so s2 = e' + z2 - W with W = T sum w (second state group).
        self._w = (self.DeclareVectorInputPort("known_acceleration", m) if known_acceleration
                   else None)
        if anti_windup not in self.ANTI_WINDUP:
            raise ValueError(f"anti_windup must be one of {self.ANTI_WINDUP}")
        self.anti_windup = anti_windup
        # Anti-windup under actuator saturation: input ``saturated`` (1: 1 when the applied
        # torque was clipped at this tick). "freeze": z holds; "reset": the surface is re-seated
        # at this tick, z = -e_z (then the usual step), so s restarts from 0.
        self._sat = (self.DeclareVectorInputPort("saturated", 1) if anti_windup != "none"
                     else None)
        # Live: inputs ``switches`` (3: DOB, ISMC, force awareness; ISMC off: u_ismc = 0 and
        # the surface is re-seated every tick, so switching on starts from s = 0, no jump) and
        # ``impedance_gains`` (2m: [K; B]). Any change of either re-seats the surface: from
        # then on the ISMC keeps the response of the controller as it now is, instead of
        # undoing what happened under the old one.
        self._switches = self.DeclareVectorInputPort("switches", 3) if live else None
        self._gains = self.DeclareVectorInputPort("impedance_gains", 2 * m) if live else None
        self.DeclareDiscreteState(2 * m)
        if self._w is not None:
            self.DeclareDiscreteState(m)      # W_prev = T sum_{j<k} w[j]
        if live:        # the last switches and gains seen
            self._last_group = int(self.DeclareDiscreteState(
                np.concatenate([[1.0, 1.0, 0.0], K, B])))
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        # The outputs depend on e_z and z only (not on ``saturated``, which acts on the update).
        deps = {self._e.ticket(), self.xd_ticket()}
        if self._w is not None:
            deps.add(self._w.ticket())
        u_deps = set(deps)
        if self._switches is not None:
            u_deps.add(self._switches.ticket())
        self._s = self.DeclareVectorOutputPort("sliding_variable", m, self._calc_s,
                                               prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("u_ismc", m, self._calc_u, prerequisites_of_calc=u_deps)

    def _force_integral(self, context: Context) -> np.ndarray:
        """W[k] = W_prev + T w[k] (m), the integral of the known acceleration up to now."""
        return context.get_discrete_state(1).get_value() + self.T * self._w.Eval(context)

    def full_sliding_variable(self, context: Context) -> np.ndarray:
        """s = e_z + z (2m), minus [0; W] with a known acceleration."""
        s = self._e.Eval(context) + context.get_discrete_state(0).get_value()
        if self._w is not None:
            s[self.m:] -= self._force_integral(context)
        return s

    def _calc_s(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.full_sliding_variable(context)[self.m:])

    def _calc_u(self, context: Context, output: BasicVector) -> None:
        if self._switches is not None and self._switches.Eval(context)[1] < 0.5:
            output.SetFromVector(np.zeros(self.m))
            return
        output.SetFromVector(ismc_control(self._s.Eval(context), self.d_max, self.phi))

    def _initialize(self, context: Context, discrete_state: DiscreteValues) -> None:
        discrete_state.set_value(0, -self._e.Eval(context))
        if self._w is not None:          # W(0) = 0: the initial tick's w is not integrated
            discrete_state.set_value(1, -self.T * self._w.Eval(context))

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        z = context.get_discrete_state(0).get_value()
        e = self._e.Eval(context)
        W = None
        if self._w is not None:
            W = self._force_integral(context)
            discrete_state.set_value(1, W)
        TA = self._TA
        reseat = self._sat is not None and self._sat.Eval(context)[0] > 0.5
        if reseat and self.anti_windup == "freeze":
            discrete_state.set_value(0, z)                 # z[k+1] = z[k]
            return
        if self._switches is not None:
            switches = self._switches.Eval(context)
            gains = self._gains.Eval(context)
            now = np.concatenate([switches, gains])
            last = context.get_discrete_state(self._last_group).get_value()
            if switches[1] < 0.5 or not np.array_equal(now, last):
                reseat = True
            discrete_state.set_value(self._last_group, now)
            m = self.m
            TA = self.T * error_state_matrix(gains[:m], gains[m:])
        if reseat:
            z = -e                                         # re-seat: s = 0 at this tick
            if W is not None:
                z = z.copy()
                z[self.m:] += W
        discrete_state.set_value(0, z - TA @ e)
