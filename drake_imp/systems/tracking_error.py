"""Tracking error e_z = [x - x_d; x' - x_d'] (the ISMC's error state), from Drake primitives."""
from __future__ import annotations

import numpy as np


def tracking_error_matrix(m: int) -> np.ndarray:
    """E with e_z = E [x; x'; x_d; x_d'; x_d'']."""
    I, Z = np.eye(m), np.zeros((m, m))
    return np.block([[I, Z, -I, Z, Z], [Z, I, Z, -I, Z]])


def make_tracking_error(m: int, name: str = "tracking_error"):
    """Inputs ``task_state`` (2m), ``reference`` (3m); output ``error_state`` (2m). A
    Multiplexer and a MatrixGain (C++, no Python per tick)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import MatrixGain, Multiplexer

    b = DiagramBuilder()
    mux = b.AddSystem(Multiplexer([2 * m, 3 * m]))
    gain = b.AddSystem(MatrixGain(tracking_error_matrix(m)))
    b.Connect(mux.get_output_port(), gain.get_input_port())
    b.ExportInput(mux.get_input_port(0), "task_state")
    b.ExportInput(mux.get_input_port(1), "reference")
    b.ExportOutput(gain.get_output_port(), "error_state")
    diagram = b.Build()
    diagram.set_name(name)
    return diagram
