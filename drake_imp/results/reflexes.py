"""A run's reflex (robot.driver.reflexes, sim/systems/reflexes.py) as the results report it:
libfranka's names and the report of the logged ``reflex`` signal."""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

#: Reflex codes (the ``reflex`` signal's third entry) and libfranka's names for them.
REFLEXES = ("tau_J_range_violation", "controller_torque_discontinuity",
            "joint_velocity_violation", "joint_position_limits_violation")
UNITS = {"tau_J_range_violation": "N m", "controller_torque_discontinuity": "N m/s",
         "joint_velocity_violation": "rad/s", "joint_position_limits_violation": "rad"}


def reflex_report(log: np.ndarray, joint_names: Sequence[str], period: float
                  ) -> Optional[dict]:
    """The reflex of a run from its logged ``reflex`` signal (rows of RobotReflexes'
    ``reflex`` output), as metrics.json has it: name, time [s], tick, joint (its name),
    value, limit, unit; None when none fired."""
    if log is None or not len(log) or log[-1, 0] < 0.5:
        return None
    _, t, code, joint, value, limit = log[-1]
    name = REFLEXES[int(code)]
    unit = UNITS[name]
    j = int(joint)
    return {"name": name, "t": float(t), "tick": int(round(t / period)),
            "joint": joint_names[j] if j < len(joint_names) else j, "value": float(value),
            "limit": float(limit), "unit": unit}


def reflex_line(rep: dict) -> str:
    """The one line a run or a station says about a reflex (``rep``: reflex_report's)."""
    return (f"the robot stopped the motion: {rep['name']} at t = {rep['t']:.3f} s (tick "
            f"{rep['tick']}), {rep['joint']} at {rep['value']:.4g} {rep['unit']} against "
            f"{rep['limit']:.4g}; then no torque, brakes")
