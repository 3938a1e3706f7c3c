"""Shared helpers: scenarios written inline, as a user would write them."""
import sys
from pathlib import Path

import numpy as np
import pytest

from drake_imp.sim.scenario import load_experiment

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tools"))         # the headless-browser client (tools/browser.py)
OCTAGON = [-7 * np.pi / 8] + [np.pi / 4] * 7


def scenario(text: str = "", case: str | None = None, **kw):
    """The Scenario of ``case`` (the first when None) of an inline experiment."""
    exp = load_experiment(text=text or "{}", **kw)
    return exp.cases[case or next(iter(exp.cases))]


def gantry(impedance: str, name: str = "gantry", duration: float = 1.0) -> str:
    """An inline experiment on the Cartesian gantry (tests/data/gantry_xy.urdf: the plant is
    exactly x'' = F / m on x and y) with an exact model, no disturbance and a setpoint 3 cm,
    -2 cm away: the controller's ``impedance`` (YAML flow text), cases nominal (no DOB, no
    ISMC) and proposed (DOB 5 ms, ISMC d_max 5, boundary layer 0.05)."""
    return f"""
name: {name}
duration: {duration}
robot: {{urdf: {REPO}/tests/data/gantry_xy.urdf, end_effector_frame: hand,
        gravity: [0, 0, -9.81], initial_positions: [0.0, 0.0]}}
plant_config: {{time_step: 0.001, use_sampled_output_ports: false}}
controller:
  task_axes: [x, y]
  nullspace: null
  impedance: {impedance}
  dob: {{time_constant: 0.005}}
  ismc: {{d_max: 5.0, boundary_layer: 0.05}}
reference: {{type: setpoint, position: [0.03, -0.02]}}
disturbance: null
cases:
  nominal: {{controller: {{dob: null, ismc: null}}}}
  proposed: {{}}
"""


@pytest.fixture
def repo() -> Path:
    return REPO


def pytest_collection_modifyitems(config, items):
    """On several workers (pytest-xdist, make test), the long runs (marked slow) first, so
    that none of them starts last and holds the suite up alone."""
    if getattr(config.option, "numprocesses", None):
        items.sort(key=lambda item: 0 if item.get_closest_marker("slow") else 1)
