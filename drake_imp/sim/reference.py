"""Task-space reference x_d(t), x_d'(t), x_d''(t): Lissajous curve or fixed setpoint."""
from __future__ import annotations

from typing import Tuple

import numpy as np
from pydrake.systems.framework import BasicVector, Context, LeafSystem, System

from drake_imp.control import stages as st


def lissajous(t: float, amplitude: np.ndarray, omega: np.ndarray, phase: np.ndarray,
              center: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x_d = c + A sin(w t + phi), with its first and second time derivatives [m, m/s, m/s^2]."""
    arg = omega * t + phase
    s, c = np.sin(arg), np.cos(arg)
    return center + amplitude * s, amplitude * omega * c, -amplitude * omega ** 2 * s


def start_from_rest(t: float, ramp: float) -> Tuple[float, float, float]:
    """A time warp tau(t) that starts the reference from rest: tau' = b(t / ramp), b(s) =
    3 s^2 - 2 s^3 (0 -> 1, flat at both ends), so tau = ramp (s^3 - s^4 / 2) before ``ramp``
    and t - ramp / 2 after [s]; returns (tau, tau', tau'')."""
    if t >= ramp:
        return t - 0.5 * ramp, 1.0, 0.0
    s = max(t, 0.0) / ramp
    return ramp * (s ** 3 - 0.5 * s ** 4), 3 * s ** 2 - 2 * s ** 3, (6 * s - 6 * s ** 2) / ramp


class ReferenceTrajectory(LeafSystem):
    """Output ``reference`` (3m) = [x_d; x_d'; x_d''] at the context time (a setpoint is the
    curve with zero amplitude centred at the setpoint). ``start_from_rest`` T [s]: the curve
    on the time warp of start_from_rest, x_d(t) = x(tau), x_d' = x'(tau) tau',
    x_d'' = x''(tau) tau'^2 + x'(tau) tau'': at rest at t = 0, on the curve (T / 2 behind)
    from T on."""

    def __init__(self, amplitude, angular_frequency, phase, center,
                 start_from_rest: float = 0.0):
        super().__init__()
        self._ramp = float(start_from_rest)
        self._A = np.asarray(amplitude, dtype=float)
        self._w = np.asarray(angular_frequency, dtype=float)
        self._phi = np.asarray(phase, dtype=float)
        self._c = np.asarray(center, dtype=float)
        self.m = len(self._c)
        #: (A, w, phi, c, T) of stages.lissajous_reference: what ``at`` computes.
        self.curve = (self._A, self._w, self._phi, self._c, self._ramp)
        self.DeclareVectorOutputPort("reference", 3 * self.m, self._calc,
                                     prerequisites_of_calc={self.time_ticket()})

    def at(self, t: float) -> np.ndarray:
        """[x_d; x_d'; x_d''] at time t [s] (stages.lissajous_reference: what the output
        port gives at that time)."""
        return st.lissajous_reference(float(t), *self.curve)

    def _calc(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.at(context.get_time()))


def make_reference_source(amplitude, angular_frequency, phase, center, name: str = "reference"):
    """The same output as ReferenceTrajectory, built from Drake's C++ primitives (no Python per
    tick): Sine gives A sin(w t + phi) and its two derivatives; an Adder adds the centre; a
    Multiplexer stacks [x_d; x_d'; x_d''] on the exported port ``reference``."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Adder, ConstantVectorSource, Multiplexer, Sine

    A = np.asarray(amplitude, dtype=float)
    c = np.asarray(center, dtype=float)
    m = len(c)
    b = DiagramBuilder()
    if not np.any(A):
        src = b.AddSystem(ConstantVectorSource(np.concatenate([c, np.zeros(2 * m)])))
        src.set_name("setpoint")
        b.ExportOutput(src.get_output_port(), "reference")
    else:
        sine = b.AddSystem(Sine(A, np.asarray(angular_frequency, dtype=float),
                                np.asarray(phase, dtype=float)))
        offset = b.AddSystem(ConstantVectorSource(c))
        add = b.AddSystem(Adder(2, m))
        mux = b.AddSystem(Multiplexer([m, m, m]))
        for system, label in ((sine, "sine"), (offset, "center"), (add, "add_center"),
                              (mux, "stack")):
            system.set_name(label)
        b.Connect(sine.get_output_port(0), add.get_input_port(0))
        b.Connect(offset.get_output_port(), add.get_input_port(1))
        b.Connect(add.get_output_port(), mux.get_input_port(0))
        b.Connect(sine.get_output_port(1), mux.get_input_port(1))
        b.Connect(sine.get_output_port(2), mux.get_input_port(2))
        b.ExportOutput(mux.get_output_port(), "reference")
    diagram = b.Build()
    diagram.set_name(name)
    return diagram


def lissajous_reference(amplitude, angular_frequency, phase=0.0, center=0.0,
                        fast: bool = True, start_from_rest: float = 0.0) -> System:
    """x_d = c + A sin(w t + phi) per task axis (each argument a scalar or one per axis), as
    a system whose output ``reference`` is [x_d; x_d'; x_d''] (3m) [m, m/s, m/s^2]. ``fast``:
    Drake C++ primitives; otherwise the Python ReferenceTrajectory (same values).
    ``start_from_rest`` T > 0 [s]: the curve on a time warp that starts it at rest
    (ReferenceTrajectory; Python)."""
    args = np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, dtype=float)) for a in
                                 (amplitude, angular_frequency, phase, center)))
    args = [a.copy() for a in args]
    if start_from_rest > 0.0:
        return ReferenceTrajectory(*args, start_from_rest=start_from_rest)
    return make_reference_source(*args) if fast else ReferenceTrajectory(*args)


def setpoint_reference(position, fast: bool = True) -> System:
    """A fixed goal x_d = position [m] (one per task axis) with x_d' = x_d'' = 0, on the
    output ``reference`` (3m)."""
    p = np.atleast_1d(np.asarray(position, dtype=float))
    z = np.zeros_like(p)
    return make_reference_source(z, z, z, p) if fast else ReferenceTrajectory(z, z, z, p)


def trajectory_reference(trajectory) -> System:
    """Any Drake ``Trajectory`` x_d(t) (m rows, 1 column, twice differentiable, e.g. a cubic
    PiecewisePolynomial) as a TrajectorySource whose output is [x_d; x_d'; x_d''] (3m) —
    the layout of the controller's ``reference`` input. Derivatives are 0 outside the
    trajectory's time span (the value holds at its end)."""
    from pydrake.systems.primitives import TrajectorySource
    return TrajectorySource(trajectory, output_derivative_order=2)


def minimum_jerk(t: float, start: np.ndarray, goal: np.ndarray, t0: float, t1: float
                 ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x_d = start + (goal - start)(10 s^3 - 15 s^4 + 6 s^5), s = (t - t0)/(t1 - t0) clipped to
    [0, 1], and its derivatives [m, m/s, m/s^2]: rest at start before t0, at goal after t1."""
    D = t1 - t0
    s = min(1.0, max(0.0, (t - t0) / D))
    if s <= 0.0 or s >= 1.0:
        z = np.zeros_like(start)
        return (start if s <= 0.0 else goal).copy(), z, z.copy()
    d = goal - start
    p = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5
    dp = (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / D
    ddp = (60 * s - 180 * s ** 2 + 120 * s ** 3) / D ** 2
    return start + d * p, d * dp, d * ddp


class MinimumJerkReference(LeafSystem):
    """Output ``reference`` (3m) = [x_d; x_d'; x_d''] of minimum_jerk (one value per axis;
    axes that do not move are held at their start)."""

    def __init__(self, start, goal, start_time: float, end_time: float):
        super().__init__()
        self._x0 = np.asarray(start, dtype=float)
        self._x1 = np.asarray(goal, dtype=float)
        self._t0, self._t1 = float(start_time), float(end_time)
        self.m = len(self._x0)
        self.DeclareVectorOutputPort("reference", 3 * self.m, self._calc,
                                     prerequisites_of_calc={self.time_ticket()})

    def _calc(self, context: Context, output: BasicVector) -> None:
        xd, vd, ad = minimum_jerk(context.get_time(), self._x0, self._x1, self._t0, self._t1)
        output.SetFromVector(np.concatenate([xd, vd, ad]))
