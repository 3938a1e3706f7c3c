"""Result: one simulated case as plain arrays (no Drake), what the analysis layer reads."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict

import numpy as np


@dataclass
class Result:
    """Arrays keyed by signal name, each (N, k), sampled at the controller period at ``t``."""
    case: str
    t: np.ndarray
    signals: Dict[str, np.ndarray]
    wall_s: float = 0.0
    meta: Dict[str, object] = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.t if key == "t" else self.signals[key]

    def __contains__(self, key: str) -> bool:
        return key == "t" or key in self.signals
