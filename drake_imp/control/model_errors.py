"""The controller's model as a perturbation of a plant's default parameters, applied in a
context (the plant itself is not changed): mass scales, a believed payload, CoM offsets."""
from __future__ import annotations

from typing import Dict, List, Optional, Sequence

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex, RotationalInertia, SpatialInertia
from pydrake.systems.framework import Context


def apply_model_errors(plant: MultibodyPlant, context: Context,
                       mass_scale: List[float] | float = 1.0, payload_mass: float = 0.0,
                       end_effector_frame: str = "ee",
                       com_offset: Optional[Dict[str, Sequence[float]]] = None) -> None:
    """Perturb the model in ``context`` (body parameters live in the context; the plant's
    defaults are untouched): every body's mass and rotational inertia times ``mass_scale``
    (scalar or one per body, world excluded) and an optional point ``payload_mass`` [kg] at
    the end-effector frame."""
    bodies = [plant.get_body(BodyIndex(i)) for i in range(1, plant.num_bodies())]
    scale_arr = np.atleast_1d(np.asarray(mass_scale, dtype=float))
    if len(scale_arr) not in (1, len(bodies)):
        raise ValueError(f"model.mass_scale: needs 1 or {len(bodies)} values (one per body), "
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
    for name, offset in (com_offset or {}).items():
        body = plant.GetBodyByName(name)
        M = body.CalcSpatialInertiaInBodyFrame(context)
        I_cm = M.Shift(M.get_com()).CalcRotationalInertia()
        body.SetSpatialInertiaInBodyFrame(context, SpatialInertia.MakeFromCentralInertia(
            M.get_mass(), M.get_com() + np.asarray(offset, dtype=float), I_cm))
