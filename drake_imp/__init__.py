"""drake_imp: robust task-space impedance control (ISMC + DOB) on Drake's systems framework.

Python API: ``RobustImpedanceController(model_plant, ControllerConfig(...))`` is a Drake
Diagram with inputs ``estimated_state`` and ``reference`` and outputs ``actuation`` (actuator
order, for a plant's actuation input) and ``generalized_force`` (the same torque, velocity order);
``lissajous_reference``, ``setpoint_reference`` and ``trajectory_reference`` make reference
sources for it. See the README's "Python API" section and ``examples/``.
"""
__version__ = "0.1.0"

from .config import (ControllerConfig, DobConfig, ImpedanceConfig, IsmcConfig,  # noqa: E402
                     ModelConfig, NullspaceConfig)
from .controller import (OUTPUT_PORTS, ControllerConfigError,  # noqa: E402
                         RobustImpedanceController)
from .systems.reference import (lissajous_reference, setpoint_reference,  # noqa: E402
                                trajectory_reference)

__all__ = ["ControllerConfig", "ControllerConfigError", "DobConfig", "ImpedanceConfig",
           "IsmcConfig", "ModelConfig", "NullspaceConfig", "OUTPUT_PORTS",
           "RobustImpedanceController", "lissajous_reference", "setpoint_reference",
           "trajectory_reference"]
