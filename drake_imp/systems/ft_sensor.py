"""Force/torque sensor at the tool: the external wrench the robot feels, held per period.

At each controller tick t_(k-1) the sensor reads the plant's contact results (the discrete
step from t_(k-1) to t_k, given the torque applied over it) and any *measured* wrench (a push
on the handle, behind the sensor) and holds them as its output over [t_(k-1), t_k]'s end: the
value seen at t_k is the force applied over the last period. Being state, the output has no
feedthrough, which breaks the loop actuation -> contact -> controller.

Convention: F_ext is the wrench the environment applies *to the robot*, in world axes, about
the end-effector point, [moment; force] (N m, N); ``external_wrench`` picks the task axes
(rx, ry, rz -> moment rows, x, y, z -> force rows). Optional Gaussian noise (reproducible:
sample k is a function of (seed, k)) and a first-order low-pass (time constant tau).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import (Context, DiscreteStateIndex, DiscreteValues,
                                       LeafSystem)

#: Rows of the task axes in a [moment; force] 6-vector.
WRENCH_ROW = {"rx": 0, "ry": 1, "rz": 2, "x": 3, "y": 4, "z": 5}


def contact_wrench_on_robot(contact_results: ContactResults, tool_body, p_WE: np.ndarray):
    """(wrench [moment; force] on the tool body about p_WE in world axes, max penetration)."""
    w = [0.0] * 6
    depth = 0.0
    px, py, pz = np.asarray(p_WE, dtype=float).tolist()
    for i in range(contact_results.num_point_pair_contacts()):
        info = contact_results.point_pair_contact_info(i)
        fx, fy, fz = info.contact_force().tolist()        # force on body B
        if info.bodyA_index() == tool_body:
            fx, fy, fz = -fx, -fy, -fz
        elif info.bodyB_index() != tool_body:
            continue
        cx, cy, cz = info.contact_point().tolist()
        rx, ry, rz = cx - px, cy - py, cz - pz
        # r x f in scalar floats (np.cross costs ~50 us per call on 3-vectors)
        w[0] += ry * fz - rz * fy
        w[1] += rz * fx - rx * fz
        w[2] += rx * fy - ry * fx
        w[3] += fx
        w[4] += fy
        w[5] += fz
        depth = max(depth, info.point_pair().depth)
    return np.array(w), depth


class ForceTorqueSensor(LeafSystem):
    """Inputs ``contact_results`` (abstract, the plant's), ``plant_state`` (the plant's [q; v];
    the end-effector point comes from the plant's kinematics in a context of the sensor's own)
    and, optionally, ``measured_wrench`` (6). Outputs ``external_wrench`` (m, task
    axes), ``wrench`` (6, [moment; force] world, about the end-effector point, before noise
    and filter) and ``penetration`` (1, m)."""

    def __init__(self, plant, end_effector_frame: str, task_axes: Sequence[str],
                 period: float = 0.001, measured_wrench: bool = False, noise_std=0.0,
                 seed: int = 0, time_constant: float = 0.0):
        super().__init__()
        frame = plant.GetFrameByName(end_effector_frame)
        self._body = frame.body().index()
        self._plant, self._frame = plant, frame
        self._kinematics = plant.CreateDefaultContext()   # positions only, set per update
        self._nq = plant.num_positions()
        self._rows = [WRENCH_ROW[a] for a in task_axes]
        m = self.m = len(task_axes)
        self.T = float(period)
        self._std = np.broadcast_to(np.asarray(noise_std, dtype=float), (m,)).copy()
        self._seed = int(seed)
        self._alpha = 1.0 if time_constant <= 0 else 1.0 - math.exp(-period / time_constant)
        self._contacts = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults()))
        self._state = self.DeclareVectorInputPort(
            "plant_state", plant.num_positions() + plant.num_velocities())
        self._measured = (self.DeclareVectorInputPort("measured_wrench", 6) if measured_wrench
                          else None)
        # State groups: filtered task wrench (m), raw wrench (6), penetration (1), tick count
        # (1). The outputs are the first three, as state output ports (copied in C++, no
        # Python callback per tick).
        groups = [int(self.DeclareDiscreteState(k)) for k in (m, 6, 1, 1)]
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        for name, group in zip(("external_wrench", "wrench", "penetration"), groups):
            self.DeclareStateOutputPort(name, DiscreteStateIndex(group))

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        m = self.m
        contacts = self._contacts.Eval(context)
        if contacts.num_point_pair_contacts() > 0:      # the moment needs the hand's point
            p, kin = self._plant, self._kinematics
            p.SetPositions(kin, self._state.Eval(context)[:self._nq])
            p_WE = p.CalcRelativeTransform(kin, p.world_frame(), self._frame).translation()
            w, depth = contact_wrench_on_robot(contacts, self._body, p_WE)
        else:
            w, depth = np.zeros(6), 0.0
        if self._measured is not None:
            w = w + self._measured.Eval(context)
        k = int(context.get_discrete_state(3).get_value()[0])
        reading = w[self._rows]
        if np.any(self._std):
            reading = reading + self._std * np.random.default_rng(
                [self._seed, k]).standard_normal(m)
        if self._alpha != 1.0:
            last = context.get_discrete_state(0).get_value()
            reading = last + self._alpha * (reading - last)
        discrete_state.set_value(0, reading)
        discrete_state.set_value(1, w)
        discrete_state.set_value(2, [depth])
        discrete_state.set_value(3, [k + 1])
