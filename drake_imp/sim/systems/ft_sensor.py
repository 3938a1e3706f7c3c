"""Force/torque sensor at the tool: the external wrench the robot feels, held per period.

At each controller tick t_(k-1) the sensor reads the plant's contact results (point pairs and
hydroelastic surfaces on the bodies beyond the sensor) (the discrete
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
from pydrake.geometry import HydroelasticContactRepresentation
from pydrake.multibody.plant import ContactResults
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import Context, DiscreteStateIndex, DiscreteValues, LeafSystem

#: Rows of the task axes in a [moment; force] 6-vector.
WRENCH_ROW = {"rx": 0, "ry": 1, "rz": 2, "x": 3, "y": 4, "z": 5}


def _add_wrench(w, moment, force, point, p_WE) -> None:
    """w += [moment + (point - p_WE) x force; force], in scalar floats (np.cross costs ~50 us
    per call on 3-vectors)."""
    fx, fy, fz = force
    rx, ry, rz = point[0] - p_WE[0], point[1] - p_WE[1], point[2] - p_WE[2]
    w[0] += moment[0] + ry * fz - rz * fy
    w[1] += moment[1] + rz * fx - rx * fz
    w[2] += moment[2] + rx * fy - ry * fx
    w[3] += fx
    w[4] += fy
    w[5] += fz


def contact_wrench_on_robot(contact_results: ContactResults, bodies, p_WE: np.ndarray,
                            geometries=frozenset()):
    """The wrench the environment applies to ``bodies`` (a body index or a set of them:
    those beyond the sensor), about p_WE in world axes, [moment; force], summed over
    Drake's point pairs and (``geometries``: the collision geometries of those bodies)
    hydroelastic contact surfaces (the spatial force at the centroid, shifted to p_WE).
    Returns (wrench, max penetration [m], hydroelastic contact area [m^2], peak pressure
    [Pa])."""
    if not isinstance(bodies, (set, frozenset)):
        bodies = {bodies}
    w = [0.0] * 6
    depth = area = peak = 0.0
    p = np.asarray(p_WE, dtype=float).tolist()
    zero = (0.0, 0.0, 0.0)
    for i in range(contact_results.num_point_pair_contacts()):
        info = contact_results.point_pair_contact_info(i)
        a, b = info.bodyA_index() in bodies, info.bodyB_index() in bodies
        if a == b:                      # not touching the sensed bodies (or among them)
            continue
        fx, fy, fz = info.contact_force().tolist()        # force on body B
        force = (-fx, -fy, -fz) if a else (fx, fy, fz)
        _add_wrench(w, zero, force, info.contact_point().tolist(), p)
        depth = max(depth, info.point_pair().depth)
    for i in range(contact_results.num_hydroelastic_contacts()):
        info = contact_results.hydroelastic_contact_info(i)
        surface = info.contact_surface()
        m, n = surface.id_M() in geometries, surface.id_N() in geometries
        if m == n:
            continue
        F = info.F_Ac_W()           # on body A (geometry M), at the centroid C
        sign = 1.0 if m else -1.0
        moment = (sign * F.rotational()).tolist()
        force = (sign * F.translational()).tolist()
        _add_wrench(w, moment, force, surface.centroid().tolist(), p)
        area += surface.total_area()
        field = surface.poly_e_MN() if surface.representation() == \
            HydroelasticContactRepresentation.kPolygon else surface.tri_e_MN()
        peak = max(peak, max(field.EvaluateAtVertex(v) for v in range(surface.num_vertices())))
    return np.array(w), depth, area, peak


def bodies_beyond(plant, body_index) -> set:
    """The body of the sensor and every body attached beyond it (welded or jointed)."""
    parent = {}
    for j in plant.GetJointIndices():
        joint = plant.get_joint(j)
        parent[joint.child_body().index()] = joint.parent_body().index()
    out = set()
    for body in map(BodyIndex, range(plant.num_bodies())):
        chain = body
        while chain != body_index and chain in parent:
            chain = parent[chain]
        if chain == body_index:
            out.add(body)
    return out


class ForceTorqueSensor(LeafSystem):
    """Inputs ``contact_results`` (abstract, the plant's), ``plant_state`` (the plant's [q; v];
    the end-effector point comes from the plant's kinematics in a context of the sensor's own)
    and, optionally, ``measured_wrench`` (6). Outputs ``external_wrench`` (m, task
    axes), ``wrench`` (6, [moment; force] world, about the end-effector point, before noise
    and filter), ``penetration`` (1, m: the deepest point pair) and
    ``hydroelastic_contact`` (2: contact area [m^2], peak pressure [Pa]). It senses every
    contact on the bodies beyond it (its body and all attached beyond), point pairs and
    hydroelastic surfaces alike; contact on links before it is not measured."""

    def __init__(self, plant, end_effector_frame: str, task_axes: Sequence[str],
                 period: float = 0.001, measured_wrench: bool = False, noise_std=0.0,
                 seed: int = 0, time_constant: float = 0.0):
        super().__init__()
        frame = plant.GetFrameByName(end_effector_frame)
        self._body = frame.body().index()
        self._bodies = bodies_beyond(plant, self._body)
        self._geometries = frozenset(g for b in self._bodies for g in
                                     plant.GetCollisionGeometriesForBody(plant.get_body(b)))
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
        # (1), hydroelastic contact area and peak pressure (2). The outputs are state output
        # ports (copied in C++, no Python callback per tick).
        groups = [int(self.DeclareDiscreteState(k)) for k in (m, 6, 1, 1, 2)]
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        for name, group in zip(("external_wrench", "wrench", "penetration"), groups):
            self.DeclareStateOutputPort(name, DiscreteStateIndex(group))
        self.DeclareStateOutputPort("hydroelastic_contact", DiscreteStateIndex(groups[4]))

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        m = self.m
        contacts = self._contacts.Eval(context)
        if contacts.num_point_pair_contacts() or contacts.num_hydroelastic_contacts():
            p, kin = self._plant, self._kinematics      # the moment needs the hand's point
            p.SetPositions(kin, self._state.Eval(context)[:self._nq])
            p_WE = p.CalcRelativeTransform(kin, p.world_frame(), self._frame).translation()
            w, depth, area, peak = contact_wrench_on_robot(contacts, self._bodies, p_WE,
                                                           self._geometries)
        else:
            w, depth, area, peak = np.zeros(6), 0.0, 0.0, 0.0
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
        discrete_state.set_value(4, [area, peak])


class EnvironmentForces(LeafSystem):
    """The force the robot applies to each environment object [N, world], from the plant's
    contact results (point pairs and hydroelastic surfaces): input ``contact_results``,
    output ``object_forces`` (3 k, k objects: [F_1; F_2; ...]). Ground truth for what
    an object feels, measured by no sensor of the robot's."""

    def __init__(self, geometries: Sequence):
        super().__init__()
        self._index = {g: i for i, g in enumerate(geometries)}
        self._k = len(geometries)
        self._contacts = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults()))
        self.DeclareVectorOutputPort("object_forces", 3 * self._k, self._calc)

    def _calc(self, context: Context, output) -> None:
        out = np.zeros(3 * self._k)
        contacts = self._contacts.Eval(context)
        for i in range(contacts.num_point_pair_contacts()):
            info = contacts.point_pair_contact_info(i)
            pair = info.point_pair()
            f = info.contact_force()              # on body B (geometry id_B)
            for g, sign in ((pair.id_A, -1.0), (pair.id_B, 1.0)):
                k = self._index.get(g)
                if k is not None:
                    out[3 * k:3 * k + 3] += sign * f
        for i in range(contacts.num_hydroelastic_contacts()):
            info = contacts.hydroelastic_contact_info(i)
            surface = info.contact_surface()
            f = info.F_Ac_W().translational()     # on geometry M's body
            for g, sign in ((surface.id_M(), 1.0), (surface.id_N(), -1.0)):
                k = self._index.get(g)
                if k is not None:
                    out[3 * k:3 * k + 3] += sign * f
        output.SetFromVector(out)
