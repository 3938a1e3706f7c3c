"""Integral sliding mode control with the impedance as sliding dynamics (paper Eqs. 14-21).

e_z = [e; e'], s = e_z + z, z' = -A_z e_z, z(0) = -e_z(0)  =>  s(0) = 0 (no reaching phase).
u_ismc = -d_max s2 / max(|s2|, phi), s2 = B_z^T s (the velocity half) [m/s^2].
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from drake_imp.control import stages as st
from drake_imp.control.control_math import error_state_matrix, ismc_control, ismc_control_floats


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

    ``fast``: one output ``ismc_output`` = [s2; u_ismc] (2m) from one callback instead of the
    two ports (make_integral_sliding_mode splits it in C++).
    """

    ANTI_WINDUP = ("none", "freeze", "reset")

    def __init__(self, stiffness, damping, d_max: float, boundary_layer: float = 0.0,
                 period: float = 0.001, anti_windup: str = "none",
                 known_acceleration: bool = False, live: bool = False, fast: bool = False,
                 gains_input: bool = False, frame=None):
        super().__init__()
        K = np.asarray(stiffness, dtype=float)
        B = np.asarray(damping, dtype=float)
        m = self.m = len(K)
        self.T, self.d_max, self.phi = float(period), float(d_max), float(boundary_layer)
        # K, B per axis of ``frame`` (None: the task axes): A_z's -V diag(K) V^T (the sliding
        # law's |s2| does not depend on the frame).
        self.frame = None if frame is None else np.asarray(frame, dtype=float)
        self.A = error_state_matrix(K, B, self.frame)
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
        # the surface is re-seated every tick, so switching on starts from s = 0, no jump; any
        # change of them re-seats it) and ``impedance_gains`` (2m: [K; B], the gains the
        # impedance law uses at this tick). Gains that change are followed, not re-seated:
        # z integrates the time-varying nominal z[k+1] = z[k] - T A_z(K_k, B_k) e_z[k], so s2
        # stays exactly 0 while the loop moves like the digital impedance with the gains of
        # each tick (docs/variable_impedance.md).
        # ``gains_input`` (without ``live``): only ``impedance_gains``, a schedule's or a
        # policy's gains, followed the same way.
        self._switches = self.DeclareVectorInputPort("switches", 3) if live else None
        self._gains = (self.DeclareVectorInputPort("impedance_gains", 2 * m)
                       if live or gains_input else None)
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
        if fast:
            self.DeclareVectorOutputPort("ismc_output", 2 * m, self._calc_both,
                                         prerequisites_of_calc=u_deps)
            return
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

    def _control(self, context: Context, s2: np.ndarray) -> np.ndarray:
        """u_ismc for s2; 0 while a live switch has the ISMC off."""
        if self._switches is not None and self._switches.Eval(context)[1] < 0.5:
            return np.zeros(self.m)
        return ismc_control(s2, self.d_max, self.phi)

    def _calc_both(self, context: Context, output: BasicVector) -> None:
        s2 = self.full_sliding_variable(context)[self.m:]
        output.SetFromVector(np.concatenate((s2, self._control(context, s2))))

    def _calc_s(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.full_sliding_variable(context)[self.m:])

    def _calc_u(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._control(context, self._s.Eval(context)))

    def reseat(self, context: Context, s2: np.ndarray) -> None:
        """s2 = 0 at this context's inputs: z's velocity rows less ``s2``."""
        z = context.get_mutable_discrete_state(0).get_mutable_value()
        z[self.m:2 * self.m] -= np.asarray(s2, dtype=float)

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
        if self._gains is not None:
            gains = self._gains.Eval(context)
            m = self.m
            TA = self.T * error_state_matrix(gains[:m], gains[m:], self.frame)
        if self._switches is not None:
            switches = self._switches.Eval(context)
            last = context.get_discrete_state(self._last_group).get_value()
            if switches[1] < 0.5 or not np.array_equal(switches, last[:3]):
                reseat = True
            discrete_state.set_value(self._last_group, np.concatenate([switches, gains]))
        if reseat:
            z = -e                                         # re-seat: s = 0 at this tick
            if W is not None:
                z = z.copy()
                z[self.m:] += W
        discrete_state.set_value(0, z - st.mat_vec(TA, e))


class SlidingModeLaw(LeafSystem):
    """The output half of the fast ISMC; its integral z_int runs in a C++ LinearSystem.

    Inputs ``error_state`` e_z (2m), ``integral`` [z_int (2m); W_int (m, with a known
    acceleration)] (the integrator's state: z_int[k+1] = z_int[k] - T A_z e_z[k], W_int[k+1] =
    W_int[k] + T w[k], both 0 at t = 0) and ``known_acceleration`` w (m, optional). Output
    [s2; u_ismc] (2m). Discrete state: the seat c = [-e_z(0); -T w(0)], written once by the
    initialization event and never updated, so z = z_int + c is IntegralSlidingMode's z and
    s = e_z + z_int + c; s(0) = 0 exactly. No Python runs for the integral: one output callback
    per tick.
    """

    def __init__(self, m: int, d_max: float, boundary_layer: float = 0.0,
                 period: float = 0.001, known_acceleration: bool = False):
        super().__init__()
        self.m, self.T, self.d_max, self.phi = m, float(period), float(d_max), \
            float(boundary_layer)
        k = 3 * m if known_acceleration else 2 * m
        self._e = self.DeclareVectorInputPort("error_state", 2 * m)
        self._z = self.DeclareVectorInputPort("integral", k)
        self._w = (self.DeclareVectorInputPort("known_acceleration", m) if known_acceleration
                   else None)
        self.DeclareDiscreteState(k)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        deps = {p.ticket() for p in (self._e, self._z, self._w) if p is not None}
        deps.add(self.xd_ticket())
        self.DeclareVectorOutputPort("ismc_output", 2 * m, self._calc,
                                     prerequisites_of_calc=deps)

    def _initialize(self, context: Context, discrete_state: DiscreteValues) -> None:
        seat = -self._e.Eval(context)
        if self._w is not None:
            seat = np.concatenate([seat, -self.T * self._w.Eval(context)])
        discrete_state.set_value(0, seat)

    def reseat(self, context: Context, s2: np.ndarray) -> None:
        """s2 = 0 at this context's inputs: the seat's velocity rows less ``s2`` (s2 is
        e' + z_int,2 + c_2 - ...: its coefficient on c_2 is 1)."""
        seat = context.get_mutable_discrete_state(0).get_mutable_value()
        seat[self.m:2 * self.m] -= np.asarray(s2, dtype=float)

    def _calc(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(sliding_output(
            self._e.Eval(context).tolist(), self._z.Eval(context).tolist(),
            context.get_discrete_state_vector().value().tolist(), self.m, self.d_max,
            self.phi, None if self._w is None else self._w.Eval(context).tolist(), self.T))


def sliding_output(e: list, z: list, c: list, m: int, d_max: float, phi: float,
                   w: "list | None" = None, period: float = 0.0) -> list:
    """[s2; u_ismc] (2m) of the fast ISMC from e_z (2m), its integral [z_int; W_int] and the
    seat c = [-e_z(0); -T w(0)], s2 = e' + z_int,2 + c_2 (- (W_int + c_W + T w) with a known
    acceleration w): scalar math on Python floats, for 2-6 axes cheaper than numpy calls."""
    s2 = [e[m + i] + z[m + i] + c[m + i] for i in range(m)]
    if w is not None:               # W = W_int + c_W + T w (IntegralSlidingMode's W)
        k = 2 * m
        s2 = [s2[i] - ((z[k + i] + c[k + i]) + period * w[i]) for i in range(m)]
    return s2 + ismc_control_floats(s2, d_max, phi)


def make_integral_sliding_mode(stiffness, damping, d_max: float, boundary_layer: float = 0.0,
                               period: float = 0.001, anti_windup: str = "none",
                               known_acceleration: bool = False, live: bool = False,
                               name: str = "ismc", gains_input: bool = False, frame=None):
    """The fast ISMC, with the ports of IntegralSlidingMode: same inputs, outputs
    ``sliding_variable`` and ``u_ismc`` (a C++ Demultiplexer splits [s2; u_ismc]).

    Without anti-windup and live inputs: the integral z in a C++ LinearSystem and the
    SlidingModeLaw (one output callback per tick, no Python update). With them:
    IntegralSlidingMode(fast=True) (an output and an update callback), whose update
    re-seats or freezes z."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Demultiplexer, LinearSystem, Multiplexer

    K = np.atleast_1d(np.asarray(stiffness, dtype=float))
    m = len(K)
    T = float(period)
    b = DiagramBuilder()
    if anti_windup == "none" and not live and not gains_input:
        # The integral in C++: [z_int; W_int][k+1] = [z_int; W_int] + [-T A_z 0; 0 T I] [e_z; w]
        TA = T * error_state_matrix(K, np.asarray(damping, dtype=float), frame)
        k = 3 * m if known_acceleration else 2 * m
        Bz = -TA if not known_acceleration else np.block(
            [[-TA, np.zeros((2 * m, m))], [np.zeros((m, 2 * m)), T * np.eye(m)]])
        integral = b.AddSystem(LinearSystem(np.eye(k), Bz, np.eye(k), np.zeros((k, k)), T))
        integral.set_name("integral")
        leaf = b.AddSystem(SlidingModeLaw(m, d_max, boundary_layer, T, known_acceleration))
        b.ExportInput(leaf.GetInputPort("error_state"), "error_state")
        b.Connect(integral.get_output_port(), leaf.GetInputPort("integral"))
        if known_acceleration:
            mux = b.AddSystem(Multiplexer([2 * m, m]))
            b.Connect(mux.get_output_port(), integral.get_input_port())
            b.ConnectInput("error_state", mux.get_input_port(0))
            b.ExportInput(leaf.GetInputPort("known_acceleration"), "known_acceleration")
            b.ConnectInput("known_acceleration", mux.get_input_port(1))
        else:
            b.ConnectInput("error_state", integral.get_input_port())
    else:
        leaf = b.AddSystem(IntegralSlidingMode(stiffness, damping, d_max, boundary_layer,
                                               period, anti_windup, known_acceleration, live,
                                               fast=True, gains_input=gains_input,
                                               frame=frame))
        for i in range(leaf.num_input_ports()):
            port = leaf.get_input_port(i)
            b.ExportInput(port, port.get_name())
    leaf.set_name("sliding_mode")
    split = b.AddSystem(Demultiplexer([m, m]))
    split.set_name("split")
    b.Connect(leaf.get_output_port(), split.get_input_port())
    b.ExportOutput(split.get_output_port(0), "sliding_variable")
    b.ExportOutput(split.get_output_port(1), "u_ismc")
    diagram = b.Build()
    diagram.set_name(name)
    return diagram
