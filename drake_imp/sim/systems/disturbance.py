"""Disturbance sources: joint torques (the plant's ``applied_generalized_force``) and a task-space
wrench on the end effector (the plant's ``applied_spatial_force``); the controller sees
neither."""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, LeafSystem


def sinusoid_torque(t: float, amplitude: np.ndarray, omega: float, phase: float) -> np.ndarray:
    """tau_d = A sin(w t + phi) [N m] at every joint."""
    return amplitude * np.sin(omega * t + phase)


def step_torque(t: float, value: np.ndarray, start: float) -> np.ndarray:
    """tau_d = value for t >= start, else 0 [N m]."""
    return value if t >= start else np.zeros_like(value)


def pulse_torque(t: float, value: np.ndarray, start: float, stop: float) -> np.ndarray:
    """tau_d = value for start <= t < stop, else 0 [N m]."""
    return value if start <= t < stop else np.zeros_like(value)


def noise_torque(t: float, std: np.ndarray, seed: int, period: float) -> np.ndarray:
    """Gaussian noise N(0, std^2) [N m] held over each period: sample k = floor(t / T) is a
    pure function of (seed, k), so runs are reproducible whatever order Drake evaluates in."""
    k = int(np.floor(t / period + 1e-9))
    return std * np.random.default_rng([int(seed), k]).standard_normal(len(std))


class DisturbanceSource(LeafSystem):
    """Output ``joint_torque`` (n): a sinusoid, step, pulse or held noise at every joint."""

    KINDS = ("sinusoid", "step", "pulse", "noise")

    def __init__(self, n: int, kind: str, *, amplitude=0.0, angular_frequency: float = 1.0,
                 phase: float = 0.0, value=0.0, start: float = 0.0, stop: float = np.inf,
                 std=0.0, seed: int = 0, period: float = 0.001):
        super().__init__()
        if kind not in self.KINDS:
            raise ValueError(f"unknown disturbance type {kind!r}")
        self._kind = kind
        self._amp = np.broadcast_to(np.asarray(amplitude, dtype=float), (n,)).copy()
        self._w, self._phi = float(angular_frequency), float(phase)
        self._value = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
        self._start, self._stop = float(start), float(stop)
        self._std = np.broadcast_to(np.asarray(std, dtype=float), (n,)).copy()
        self._seed, self._period = int(seed), float(period)
        self.DeclareVectorOutputPort("joint_torque", n, self._calc,
                                     prerequisites_of_calc={self.time_ticket()})

    def torque(self, t: float) -> np.ndarray:
        if self._kind == "sinusoid":
            return sinusoid_torque(t, self._amp, self._w, self._phi)
        if self._kind == "pulse":
            return pulse_torque(t, self._value, self._start, self._stop)
        if self._kind == "noise":
            return noise_torque(t, self._std, self._seed, self._period)
        return step_torque(t, self._value, self._start)

    def _calc(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.torque(context.get_time()))


def make_sine_disturbance(n: int, amplitude, angular_frequency: float, phase: float):
    """A sin(w t + phi) at every joint from Drake's C++ ``Sine`` (output port 0)."""
    from pydrake.systems.primitives import Sine
    amp = np.broadcast_to(np.asarray(amplitude, dtype=float), (n,)).copy()
    return Sine(amp, np.full(n, float(angular_frequency)), np.full(n, float(phase)))


class WrenchDisturbance(LeafSystem):
    """Output ``spatial_forces`` (abstract list of ExternallyAppliedSpatialForce, for the
    plant's ``applied_spatial_force``): force [N] and moment [N m], in world axes, applied at
    the origin of ``frame`` for start <= t < stop. Also ``wrench`` (6: [moment; force]) for
    logging."""

    def __init__(self, plant, frame_name: str, force, moment, start: float = 0.0,
                 stop: float = np.inf):
        super().__init__()
        from pydrake.common.value import AbstractValue
        from pydrake.multibody.math import SpatialForce
        from pydrake.multibody.plant import ExternallyAppliedSpatialForce
        frame = plant.GetFrameByName(frame_name)
        self._body = frame.body().index()
        self._p_BoBq_B = frame.GetFixedPoseInBodyFrame().translation()
        self._F = np.concatenate([np.asarray(moment, dtype=float), np.asarray(force, float)])
        self._start, self._stop = float(start), float(stop)
        self._SpatialForce, self._Applied = SpatialForce, ExternallyAppliedSpatialForce
        self.DeclareAbstractOutputPort(
            "spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc, prerequisites_of_calc={self.time_ticket()})
        self.DeclareVectorOutputPort("wrench", 6, self._calc_wrench,
                                     prerequisites_of_calc={self.time_ticket()})

    def active(self, t: float) -> bool:
        return self._start <= t < self._stop

    def _calc(self, context: Context, value) -> None:
        f = self._Applied()
        f.body_index = self._body
        f.p_BoBq_B = self._p_BoBq_B
        w = self._F if self.active(context.get_time()) else np.zeros(6)
        f.F_Bq_W = self._SpatialForce(w[:3], w[3:])
        value.set_value([f])

    def _calc_wrench(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._F if self.active(context.get_time()) else np.zeros(6))


class ScaledSine(LeafSystem):
    """Input ``amplitude`` (1) [N m]; output ``joint_torque`` (n) = a sin(w t + phi) at every
    joint (a live session's joint-disturbance slider)."""

    def __init__(self, n: int, angular_frequency: float = 1.0, phase: float = 0.0):
        super().__init__()
        self.n, self._w, self._phi = n, float(angular_frequency), float(phase)
        self._a = self.DeclareVectorInputPort("amplitude", 1)
        self.DeclareVectorOutputPort("joint_torque", n, self._calc)

    def _calc(self, context: Context, output: BasicVector) -> None:
        a = self._a.Eval(context)[0]
        output.SetFromVector(np.full(self.n, a * np.sin(self._w * context.get_time()
                                                        + self._phi)))


class PushWrench(LeafSystem):
    """A push on the hand set at run time: inputs ``push`` (3) [N, world] and ``measured``
    (1: 1 = behind the F/T sensor). Outputs ``spatial_forces`` (for the plant's
    applied_spatial_force, at the origin of ``frame``), ``measured_wrench`` (6, [0; F] when
    measured, else 0: the sensor's input) and ``wrench`` (6, [0; F], for logging).
    ``link``: also input ``link_push`` (3) [N, world], a push at that body's origin that no
    sensor measures (a person bumping into the arm)."""

    def __init__(self, plant, frame_name: str, link: "str | None" = None):
        super().__init__()
        from pydrake.common.value import AbstractValue
        from pydrake.multibody.math import SpatialForce
        from pydrake.multibody.plant import ExternallyAppliedSpatialForce
        frame = plant.GetFrameByName(frame_name)
        self._body = frame.body().index()
        self._p = frame.GetFixedPoseInBodyFrame().translation()
        self._SpatialForce, self._Applied = SpatialForce, ExternallyAppliedSpatialForce
        self._f = self.DeclareVectorInputPort("push", 3)
        self._measured = self.DeclareVectorInputPort("measured", 1)
        self._link = None
        if link is not None:
            self._link = plant.GetBodyByName(link).index()
            self._link_f = self.DeclareVectorInputPort("link_push", 3)
        self.DeclareAbstractOutputPort(
            "spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc)
        self.DeclareVectorOutputPort("measured_wrench", 6, self._calc_measured)
        self.DeclareVectorOutputPort("wrench", 6, self._calc_wrench)

    def _calc(self, context: Context, value) -> None:
        f = self._Applied()
        f.body_index = self._body
        f.p_BoBq_B = self._p
        f.F_Bq_W = self._SpatialForce(np.zeros(3), self._f.Eval(context))
        forces = [f]
        if self._link is not None:
            g = self._Applied()
            g.body_index = self._link
            g.p_BoBq_B = np.zeros(3)
            g.F_Bq_W = self._SpatialForce(np.zeros(3), self._link_f.Eval(context))
            forces.append(g)
        value.set_value(forces)

    def _calc_measured(self, context: Context, output: BasicVector) -> None:
        on = self._measured.Eval(context)[0] > 0.5
        output.SetFromVector(np.concatenate([np.zeros(3), self._f.Eval(context) * on]))

    def _calc_wrench(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(np.concatenate([np.zeros(3), self._f.Eval(context)]))
