"""URDF -> MultibodyPlant: the simulated plant, and the controller's own (perturbed) model."""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import List, Sequence, Tuple

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import BodyIndex, FrameIndex, RotationalInertia, SpatialInertia
from pydrake.systems.framework import Context, DiagramBuilder


@dataclass(frozen=True)
class ModelInfo:
    num_positions: int
    num_velocities: int
    num_actuators: int
    num_bodies: int               # bodies other than the world
    frames: Tuple[str, ...]


def _add_urdf(plant: MultibodyPlant, urdf: str | Path) -> None:
    parser = Parser(plant)
    parser.AddModels(str(urdf))


@lru_cache(maxsize=32)
def _model_info_cached(urdf: str, mtime: float) -> ModelInfo:
    plant = MultibodyPlant(0.0)
    _add_urdf(plant, urdf)
    plant.Finalize()
    frames = tuple(plant.get_frame(FrameIndex(i)).name() for i in range(plant.num_frames()))
    return ModelInfo(plant.num_positions(), plant.num_velocities(), plant.num_actuators(),
                     plant.num_bodies() - 1, frames)


def load_model_info(urdf: str | Path) -> ModelInfo:
    """Parse a URDF once (cached) and report its sizes and frame names."""
    p = Path(urdf)
    info = _model_info_cached(str(p.resolve()), p.stat().st_mtime)
    if info.num_positions != info.num_velocities:
        raise ValueError("only models with q' = v (revolute/prismatic joints) are supported")
    if info.num_actuators != info.num_velocities:
        raise ValueError(f"every joint must be actuated: {info.num_actuators} actuators for "
                         f"{info.num_velocities} joints")
    return info


def add_simulated_plant(builder: DiagramBuilder, urdf: str | Path, gravity: Sequence[float],
                        plant_config: MultibodyPlantConfig):
    """The simulated robot: the URDF in a MultibodyPlant (with SceneGraph) built from Drake's
    ``MultibodyPlantConfig``. Joint effort limits are removed so that a discrete plant never
    clips the actuation silently (ideal actuators, as in the paper)."""
    plant, scene_graph = AddMultibodyPlant(plant_config, builder)
    _add_urdf(plant, urdf)
    plant.mutable_gravity_field().set_gravity_vector(np.asarray(gravity, dtype=float))
    plant.RemoveAllJointActuatorEffortLimits()
    plant.Finalize()
    plant.set_name("plant")
    return plant, scene_graph


def make_model_plant(urdf: str | Path, gravity: Sequence[float]) -> MultibodyPlant:
    """A separate continuous MultibodyPlant parsed from the URDF, for the controller's model
    (never the simulated plant, whose parameters may carry plant-only payloads)."""
    plant = MultibodyPlant(0.0)
    _add_urdf(plant, urdf)
    plant.mutable_gravity_field().set_gravity_vector(np.asarray(gravity, dtype=float))
    plant.Finalize()
    return plant


def apply_model_errors(plant: MultibodyPlant, context: Context,
                       mass_scale: List[float] | float = 1.0, payload_mass: float = 0.0,
                       end_effector_frame: str = "ee") -> None:
    """Perturb the model in ``context`` (body parameters live in the context; the plant's
    defaults are untouched): every body's mass and rotational inertia times ``mass_scale``
    (scalar or one per body, world excluded) and an optional point ``payload_mass`` [kg] at
    the end-effector frame."""
    bodies = [plant.get_body(BodyIndex(i)) for i in range(1, plant.num_bodies())]
    scale_arr = np.atleast_1d(np.asarray(mass_scale, dtype=float))
    if len(scale_arr) not in (1, len(bodies)):
        raise ValueError(f"model.mass_scale needs 1 or {len(bodies)} values (one per body), "
                         f"got {len(scale_arr)}")
    scales = np.broadcast_to(scale_arr, (len(bodies),))
    ee = plant.GetFrameByName(end_effector_frame)
    for body, scale in zip(bodies, scales):
        M = body.CalcSpatialInertiaInBodyFrame(context)
        mass = M.get_mass() * scale
        if body.index() == ee.body().index() and payload_mass > 0:
            M_scaled = SpatialInertia(mass, M.get_com(), M.get_unit_inertia())
            p_BoE = ee.GetFixedPoseInBodyFrame().translation()
            M_scaled += SpatialInertia.MakeFromCentralInertia(
                payload_mass, p_BoE, RotationalInertia(0.0, 0.0, 0.0))
            body.SetSpatialInertiaInBodyFrame(context, M_scaled)
        else:
            body.SetMass(context, mass)


def make_controller_model(urdf: str | Path, gravity: Sequence[float],
                          mass_scale: List[float] | float = 1.0, payload_mass: float = 0.0,
                          end_effector_frame: str = "ee") -> Tuple[MultibodyPlant, Context]:
    """The controller's own model: make_model_plant + a context with apply_model_errors.
    Returns the plant and a context that the controller owns."""
    plant = make_model_plant(urdf, gravity)
    context = plant.CreateDefaultContext()
    apply_model_errors(plant, context, mass_scale, payload_mass, end_effector_frame)
    return plant, context


def min_inertia_eigenvalue(urdf, gravity, mass_scale, payload_mass, end_effector_frame,
                           q) -> float:
    """Smallest eigenvalue of the controller model's A(q) [kg m^2] (discrete-time stability of
    joint-space damping: Kd T / A_min < 2)."""
    plant, ctx = make_controller_model(urdf, gravity, mass_scale, payload_mass,
                                       end_effector_frame)
    plant.SetPositions(ctx, np.asarray(q, dtype=float))
    return float(np.linalg.eigvalsh(plant.CalcMassMatrix(ctx))[0])
