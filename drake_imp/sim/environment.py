"""Static objects to touch, the tool sphere that touches them, and the robot's own links.

Each object is welded to the world with illustration and proximity geometry. Materials are
built on Drake's own property functions: point contact (``AddContactMaterial``: point
stiffness [N/m], Hunt-Crossley dissipation [s/m], Coulomb friction; two geometries'
stiffnesses combine in series, k = k1 k2 / (k1 + k2), so give the tool a much stiffer
material), compliant hydroelastic (``AddCompliantHydroelasticProperties``: modulus [Pa] and
resolution hint [m], or ``AddCompliantHydroelasticPropertiesForHalfSpace``) and rigid
hydroelastic (``AddRigidHydroelasticProperties``). SAP reads its dissipation from
``relaxation_time`` [s] and ignores Hunt-Crossley's.

``collision: tool``: the tool is the robot's only contact geometry. ``collision: links``: the
URDF's collision geometry collides with the environment too (with ``link_contact``); the
robot's geometries never collide with each other (published arms overlap at rest).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional, Sequence

import numpy as np
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddCompliantHydroelasticPropertiesForHalfSpace,
    AddContactMaterial,
    AddRigidHydroelasticProperties,
    Box,
    CollisionFilterDeclaration,
    Cylinder,
    GeometrySet,
    HalfSpace,
    ProximityProperties,
    RoleAssign,
    Sphere,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import CoulombFriction

#: Hunt-Crossley dissipation [s/m] when a material gives none.
DEFAULT_DISSIPATION = 2.0


@dataclass
class ContactMaterial:
    """A material (the scenario's ``contact:`` mapping); see the module docstring."""
    stiffness: float = 1.0e5              # N/m (point contact)
    dissipation: Optional[float] = None   # s/m (None: DEFAULT_DISSIPATION)
    friction: float = 0.0                 # Coulomb coefficient (static = dynamic)
    model: str = "point"                  # point | hydroelastic | rigid_hydroelastic
    hydroelastic_modulus: Optional[float] = None   # Pa
    resolution_hint: Optional[float] = None        # m
    slab_thickness: Optional[float] = None         # m (compliant halfspace)
    relaxation_time: Optional[float] = None        # s (SAP)

    def properties(self, shape: str = "sphere") -> ProximityProperties:
        props = ProximityProperties()
        dissipation = DEFAULT_DISSIPATION if self.dissipation is None else self.dissipation
        AddContactMaterial(dissipation=dissipation, point_stiffness=self.stiffness,
                           friction=CoulombFriction(self.friction, self.friction),
                           properties=props)
        if self.relaxation_time is not None:
            props.AddProperty("material", "relaxation_time", float(self.relaxation_time))
        hint = self.resolution_hint
        if self.model == "hydroelastic":
            if shape == "halfspace":
                AddCompliantHydroelasticPropertiesForHalfSpace(
                    self.slab_thickness, self.hydroelastic_modulus, props)
            else:           # a box needs no hint: any value serves
                AddCompliantHydroelasticProperties(hint if hint is not None else 1.0,
                                                   self.hydroelastic_modulus, props)
        elif self.model == "rigid_hydroelastic":
            if hint is not None:
                AddRigidHydroelasticProperties(hint, props)
            else:
                AddRigidHydroelasticProperties(props)
        return props


@dataclass
class StaticObject:
    name: str
    shape: str                          # box | sphere | cylinder | halfspace
    size: Sequence[float]
    radius: float
    length: float
    position: Sequence[float]
    rpy: Sequence[float]
    material: ContactMaterial

    def geometry(self):
        if self.shape == "box":
            return Box(*self.size)
        if self.shape == "sphere":
            return Sphere(self.radius)
        if self.shape == "cylinder":
            return Cylinder(self.radius, self.length)
        if self.shape == "halfspace":
            return HalfSpace()
        raise ValueError(f"unknown shape {self.shape!r}")


@dataclass
class Tool:
    frame: str
    radius: float
    material: ContactMaterial


class ContactSetup:
    """Adds the environment and the tool to a plant (a parse_robot ``before_finalize`` hook)
    and then sets the robot's own geometry (``links``: the URDF's collision geometry with
    ``link_material``; else filtered out); ``tool_geometry`` / ``environment_geometry`` are
    the ids afterwards."""

    def __init__(self, objects: List[StaticObject], tool: Optional[Tool],
                 links: Optional[ContactMaterial] = None):
        self.objects, self.tool, self.links = objects, tool, links
        self.tool_geometry = None
        self.environment_geometry = []
        self.link_geometry = []

    def __call__(self, plant, instance):
        world = plant.world_body()
        for obj in self.objects:
            X = RigidTransform(RollPitchYaw(np.asarray(obj.rpy, dtype=float)),
                               np.asarray(obj.position, dtype=float))
            shape = obj.geometry()
            self.environment_geometry.append(plant.RegisterCollisionGeometry(
                world, X, shape, obj.name, obj.material.properties(obj.shape)))
            if obj.shape != "halfspace":       # Meshcat cannot draw an infinite plane
                plant.RegisterVisualGeometry(world, X, shape, obj.name + "_visual",
                                             np.array([0.75, 0.7, 0.6, 0.6]))
        if self.tool is not None:
            frame = plant.GetFrameByName(self.tool.frame)
            body = frame.body()
            X_BT = frame.GetFixedPoseInBodyFrame()
            self.tool_geometry = plant.RegisterCollisionGeometry(
                body, X_BT, Sphere(self.tool.radius), "tool",
                self.tool.material.properties("sphere"))
            plant.RegisterVisualGeometry(body, X_BT, Sphere(self.tool.radius), "tool_visual",
                                         np.array([0.9, 0.2, 0.2, 0.8]))
        return self._filter

    def _filter(self, plant, scene_graph, instance):
        """``links``: the robot's URDF geometry gets the link material; otherwise only the
        tool touches anything and every other robot geometry is filtered out."""
        if scene_graph is None:
            return
        others = []
        for b in plant.GetBodyIndices(instance):
            for g in plant.GetCollisionGeometriesForBody(plant.get_body(b)):
                if g != self.tool_geometry:
                    others.append(g)
        if self.links is not None:
            source = plant.get_source_id()
            for g in others:
                scene_graph.AssignRole(source, g, self.links.properties("mesh"),
                                       RoleAssign.kReplace)
            self.link_geometry = others
            return
        if others:
            everything = others + self.environment_geometry + (
                [self.tool_geometry] if self.tool_geometry is not None else [])
            scene_graph.collision_filter_manager().Apply(
                CollisionFilterDeclaration().ExcludeBetween(GeometrySet(others),
                                                            GeometrySet(everything)))
