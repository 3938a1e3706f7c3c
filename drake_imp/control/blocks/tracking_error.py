"""Tracking error e_z = [x - x_d; x' - x_d'] (the ISMC's error state), from Drake primitives."""
from __future__ import annotations

import numpy as np

from drake_imp.control.blocks.linear_map import make_state_reference_gain


def tracking_error_matrix(m: int) -> np.ndarray:
    """E with e_z = E [x; x'; x_d; x_d'; x_d'']."""
    I, Z = np.eye(m), np.zeros((m, m))
    return np.block([[I, Z, -I, Z, Z], [Z, I, Z, -I, Z]])


def make_tracking_error(m: int, name: str = "tracking_error"):
    """Inputs ``task_state`` (2m), ``reference`` (3m); output ``error_state`` (2m) (C++, no
    Python per tick)."""
    return make_state_reference_gain(tracking_error_matrix(m), m, "error_state", name)
