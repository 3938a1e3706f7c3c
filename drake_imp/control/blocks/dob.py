"""Task-space disturbance observer on the nominal plant x'' = u + d (paper Eqs. 10-13).

d_hat = Q(s) (x'' - u_applied), Q(s) = 1/(tau s + 1)^r, discretised exactly (ZOH) at the
controller period T. The acceleration over the last period comes from the measured task
velocity, a[k] = (x'[k] - x'[k-1]) / T - u[k-1], so only one derivative is taken and it is exact
for a discrete plant. Units: m/s^2.
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from drake_imp.control.control_math import DiscreteQFilter

#: Port names of the task-space DOB: (velocity input, applied-command input, estimate output).
PORTS = ("task_velocity", "u_applied", "disturbance_estimate")
#: The same observer on the joints (docs/paper.md, null space): x = q, u = q''_cmd, d in rad/s^2.
JOINT_PORTS = ("joint_velocity", "joint_acceleration_command",
               "joint_acceleration_disturbance_estimate")


class DisturbanceObserver(LeafSystem):
    """Inputs ``task_velocity`` (m) [m/s] and ``u_applied`` (m) [m/s^2, the total command,
    -d_hat included]; output ``disturbance_estimate`` (m) [m/s^2]. With ``ports=JOINT_PORTS``
    the same observer on the joint double integrators q'' = q''_cmd + d (rad, rad/s^2).

    ``known_acceleration``: an extra input w (m) of acceleration that is known to act over the
    last period (force awareness: w = Lambda^-1 F_ext, the measured force held by the F/T
    sensor over [t_(k-1), t_k]); the observed residual becomes a[k] - w[k], so d_hat excludes
    it. It enters the output directly (no delay), which is loop-free because the sensor's
    output comes from its state.

    Discrete state [xi (r m), v_prev (m), u_prev (m)], updated every ``period`` by the linear
    map of DiscreteQFilter.observer_matrices. The output is computed from that state and the
    *current* task velocity, so it uses the acceleration up to the present tick; it does not
    depend on ``u_applied`` (no algebraic loop through u = ... - d_hat).
    """

    def __init__(self, m: int, time_constant: float, order: int = 2, period: float = 0.001,
                 ports: "tuple[str, str, str]" = PORTS, known_acceleration: bool = False):
        super().__init__()
        if order < 2:
            raise ValueError("the DOB needs a Q filter of relative degree >= 2")
        self.m, self.T = m, float(period)
        self.q_filter = DiscreteQFilter.design(time_constant, order, period)
        self._Ad, self._Bv, self._Bu, self._Cd, self._Dd = self.q_filter.observer_matrices(m)
        self._nx = order * m
        velocity, command, estimate = ports
        self._v = self.DeclareVectorInputPort(velocity, m)
        self._u = self.DeclareVectorInputPort(command, m)
        deps = {self._v.ticket(), self.xd_ticket()}
        self._w = None
        if known_acceleration:
            self._Bw, self._Dw = self.q_filter.known_acceleration_matrices(m)
            self._w = self.DeclareVectorInputPort("known_acceleration", m)
            deps.add(self._w.ticket())
        self.DeclareDiscreteState(self._nx + 2 * m)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort(estimate, m, self._calc, prerequisites_of_calc=deps)

    def _calc(self, context: Context, output: BasicVector) -> None:
        x = context.get_discrete_state(0).get_value()
        d = self._Cd @ x + self._Dd @ self._v.Eval(context)
        if self._w is not None:
            d = d + self._Dw @ self._w.Eval(context)
        output.SetFromVector(d)

    def _initialize(self, context: Context, discrete_state: DiscreteValues) -> None:
        x = np.zeros(self._nx + 2 * self.m)
        x[self._nx:self._nx + self.m] = self._v.Eval(context)   # no acceleration seen yet
        discrete_state.set_value(0, x)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        x = context.get_discrete_state(0).get_value()
        x_new = self._Ad @ x + self._Bv @ self._v.Eval(context) + self._Bu @ self._u.Eval(context)
        if self._w is not None:
            x_new = x_new + self._Bw @ self._w.Eval(context)
        discrete_state.set_value(0, x_new)


def observer_system(m: int, time_constant: float, order: int, period: float,
                    initial_velocity=None, known_acceleration: bool = False,
                    reads_state: bool = False):
    """The DOB as one discrete linear system: (Ad, B, C, x0) with
        x[k+1] = Ad x[k] + B [v; u; (w)],    d_hat[k] = C [x[k]; v; (w)],
    x = [xi; v_prev; u_prev] (x0: v_prev = ``initial_velocity``), v the velocity input, or
    with ``reads_state`` the whole state [x; x'] (2m) whose x' the matrices select."""
    q = DiscreteQFilter.design(time_constant, order, period)
    Ad, Bv, Bu, Cd, Dd = q.observer_matrices(m)
    if reads_state:
        select = np.hstack([np.zeros((m, m)), np.eye(m)])         # x' = [0 I] [x; x']
        Bv, Dd = Bv @ select, Dd @ select
    if known_acceleration:
        Bw, Dw = q.known_acceleration_matrices(m)
        B, C = np.hstack([Bv, Bu, Bw]), np.hstack([Cd, Dd, Dw])
    else:
        B, C = np.hstack([Bv, Bu]), np.hstack([Cd, Dd])
    x0 = np.zeros(Ad.shape[0])
    if initial_velocity is not None:
        x0[order * m:order * m + m] = initial_velocity
    return Ad, B, C, x0


def make_disturbance_observer(m: int, time_constant: float, order: int = 2,
                              period: float = 0.001, initial_velocity=None,
                              name: str = "dob", ports: "tuple[str, str, str]" = PORTS,
                              known_acceleration: bool = False,
                              state_port: "str | None" = None):
    """The same observer as DisturbanceObserver from Drake's C++ primitives (no Python per
    tick): a discrete LinearSystem holds [xi; v_prev; u_prev] and steps it with Ad, [Bv Bu];
    a MatrixGain on [state; x'] gives d_hat = Cd x + Dd x'. Same ports: inputs
    ``task_velocity``, ``u_applied``; output ``disturbance_estimate``; no feedthrough from
    u_applied. A LinearSystem has no initialization event, so v_prev(0) is configured here
    from ``initial_velocity`` (the task velocity at t = 0; default 0).

    ``state_port``: take the whole state [x; x'] (2m) on an input of that name instead of the
    velocity input, x' being read from its second half by zero columns of the matrices (no
    Demultiplexer system in front of the observer)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LinearSystem, MatrixGain, Multiplexer

    Ad, B, C, x0 = observer_system(m, time_constant, order, period, initial_velocity,
                                   known_acceleration, state_port is not None)
    nx = Ad.shape[0]
    k = 2 * m if state_port is not None else m    # width of the velocity (or state) input
    b = DiagramBuilder()
    widths = [k, m, m] if known_acceleration else [k, m]
    inputs = b.AddSystem(Multiplexer(widths))
    state = b.AddSystem(LinearSystem(Ad, B, np.eye(nx), np.zeros((nx, B.shape[1])), period))
    state.configure_default_state(x0)
    stack = b.AddSystem(Multiplexer([nx, k, m] if known_acceleration else [nx, k]))
    out = b.AddSystem(MatrixGain(C))
    b.Connect(inputs.get_output_port(), state.get_input_port())
    b.Connect(state.get_output_port(), stack.get_input_port(0))
    b.Connect(stack.get_output_port(), out.get_input_port())
    velocity, command, estimate = ports
    if state_port is not None:
        velocity = state_port
    b.ExportInput(inputs.get_input_port(0), velocity)
    b.ConnectInput(velocity, stack.get_input_port(1))
    b.ExportInput(inputs.get_input_port(1), command)
    if known_acceleration:
        b.ExportInput(inputs.get_input_port(2), "known_acceleration")
        b.ConnectInput("known_acceleration", stack.get_input_port(2))
    b.ExportOutput(out.get_output_port(), estimate)
    diagram = b.Build()
    diagram.set_name(name)
    return diagram
