"""drake_imp: robust task-space impedance control (ISMC + DOB) on Drake's systems framework.

Layers (docs/architecture.md): ``control`` (the controller component, its config, math and
blocks), ``sim`` (scenarios, robots, the plant side, diagram assembly, simulate), ``results``
(Result, files, metrics, figures; no Drake), ``studies`` (sweeps, the d_max search) and
``apps`` (the command line, live session, replay, inspection).

Python API: ``RobustImpedanceController(model_plant, ControllerConfig(...))`` is a Drake
Diagram with inputs ``estimated_state`` and ``reference`` and outputs ``actuation`` (actuator
order, for a plant's actuation input) and ``generalized_force`` (the same torque, velocity
order); ``lissajous_reference``, ``setpoint_reference`` and ``trajectory_reference`` make
reference sources for it; ``load_robot``, ``make_reference`` and ``make_controller`` build a
scenario's parts. The names below are imported on first use, so that importing a light
module (``drake_imp.results.metrics``) does not load Drake.
"""
from importlib import import_module

__version__ = "0.1.0"

_EXPORTS = {
    "CollisionConfig": "drake_imp.control.config",
    "ControllerConfig": "drake_imp.control.config",
    "DobConfig": "drake_imp.control.config",
    "ImpedanceConfig": "drake_imp.control.config",
    "IsmcConfig": "drake_imp.control.config",
    "ModelConfig": "drake_imp.control.config",
    "NullspaceConfig": "drake_imp.control.config",
    "OUTPUT_PORTS": "drake_imp.control.controller",
    "ControllerConfigError": "drake_imp.control.controller",
    "RobustImpedanceController": "drake_imp.control.controller",
    "lissajous_reference": "drake_imp.sim.reference",
    "setpoint_reference": "drake_imp.sim.reference",
    "trajectory_reference": "drake_imp.sim.reference",
    "load_experiment": "drake_imp.sim.scenario",
    "load_robot": "drake_imp.sim.parts",
    "make_reference": "drake_imp.sim.parts",
    "make_controller": "drake_imp.sim.parts",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'drake_imp' has no attribute {name!r}")
