"""A fixed linear map of [task_state; reference] as Drake C++ primitives."""
from __future__ import annotations

import numpy as np


def make_state_reference_gain(D: np.ndarray, m: int, output: str, name: str):
    """y = D [x; x'; x_d; x_d'; x_d''] from a Multiplexer and a MatrixGain (no Python per
    tick). Inputs ``task_state`` (2m) and ``reference`` (3m); output ``output``."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import MatrixGain, Multiplexer

    b = DiagramBuilder()
    mux = b.AddSystem(Multiplexer([2 * m, 3 * m]))
    gain = b.AddSystem(MatrixGain(np.asarray(D, dtype=float)))
    b.Connect(mux.get_output_port(), gain.get_input_port())
    b.ExportInput(mux.get_input_port(0), "task_state")
    b.ExportInput(mux.get_input_port(1), "reference")
    b.ExportOutput(gain.get_output_port(), output)
    diagram = b.Build()
    diagram.set_name(name)
    return diagram
