"""Static objects to touch, and the tool sphere that touches them (Drake point contact).

Each object is welded to the world with illustration and proximity geometry; its contact
material is Drake's point stiffness [N/m], Hunt-Crossley dissipation [s/m] and Coulomb friction.
The tool is a sphere at the end-effector point and the robot's only contact geometry: every
other robot geometry is filtered against everything. (Drake's point contact puts the two
stiffnesses in series, k = k1 k2 / (k1 + k2): give the tool a much stiffer material.)
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional, Sequence

import numpy as np
from pydrake.geometry import (Box, CollisionFilterDeclaration, Cylinder, GeometrySet,
                              HalfSpace, ProximityProperties, Sphere, AddContactMaterial)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import CoulombFriction


@dataclass
class ContactMaterial:
    stiffness: float          # N/m
    dissipation: float        # s/m
    friction: float           # Coulomb coefficient (static = dynamic)

    def properties(self) -> ProximityProperties:
        props = ProximityProperties()
        AddContactMaterial(dissipation=self.dissipation, point_stiffness=self.stiffness,
                           friction=CoulombFriction(self.friction, self.friction),
                           properties=props)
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
    and then filters the robot's other geometry; ``tool_geometry`` / ``environment_geometry``
    are the ids afterwards."""

    def __init__(self, objects: List[StaticObject], tool: Optional[Tool]):
        self.objects, self.tool = objects, tool
        self.tool_geometry = None
        self.environment_geometry = []
        self.tool_body = None

    def __call__(self, plant, instance):
        world = plant.world_body()
        for obj in self.objects:
            X = RigidTransform(RollPitchYaw(np.asarray(obj.rpy, dtype=float)),
                               np.asarray(obj.position, dtype=float))
            shape = obj.geometry()
            self.environment_geometry.append(plant.RegisterCollisionGeometry(
                world, X, shape, obj.name, obj.material.properties()))
            if obj.shape != "halfspace":       # Meshcat cannot draw an infinite plane
                plant.RegisterVisualGeometry(world, X, shape, obj.name + "_visual",
                                             np.array([0.75, 0.7, 0.6, 0.6]))
        if self.tool is not None:
            frame = plant.GetFrameByName(self.tool.frame)
            body = frame.body()
            self.tool_body = body.index()
            X_BT = frame.GetFixedPoseInBodyFrame()
            self.tool_geometry = plant.RegisterCollisionGeometry(
                body, X_BT, Sphere(self.tool.radius), "tool", self.tool.material.properties())
            plant.RegisterVisualGeometry(body, X_BT, Sphere(self.tool.radius), "tool_visual",
                                         np.array([0.9, 0.2, 0.2, 0.8]))
        return self._filter

    def _filter(self, plant, scene_graph, instance):
        """Only the tool touches anything: every other robot geometry is filtered out."""
        if scene_graph is None:
            return
        others = []
        for b in plant.GetBodyIndices(instance):
            for g in plant.GetCollisionGeometriesForBody(plant.get_body(b)):
                if g != self.tool_geometry:
                    others.append(g)
        if others:
            everything = others + self.environment_geometry + (
                [self.tool_geometry] if self.tool_geometry is not None else [])
            scene_graph.collision_filter_manager().Apply(
                CollisionFilterDeclaration().ExcludeBetween(GeometrySet(others),
                                                            GeometrySet(everything)))
