"""Compile the controller's stages into numba's cache before a first run needs them:
``python -m drake_imp.apps.warm`` (``make`` runs it after installing).

A few ticks of the paper's arm in both forms (the fused tick and the blocks) and one of the
robot loop's call (FusedLoop.direct), with every part
that has a stage of its own switched on: the observers, the ISMC behind a driver model and
its rate limit, the limit guard and its hold, torque limits, the collision monitor. The
compiled code does not depend on the arm or on which parts a case has (those are values),
so any later run loads it from the cache. Prints one line with the time it took.
"""
from __future__ import annotations

import sys
import time

SCENARIO = """
name: warm_up
duration: 0.01
robot:
  urdf: models/planar_8link.urdf
  end_effector_frame: ee
  gravity: [0.0, -9.81, 0.0]
  initial_positions: [-2.748893571891069, 0.7853981633974483, 0.7853981633974483,
                      0.7853981633974483, 0.7853981633974483, 0.7853981633974483,
                      0.7853981633974483, 0.7853981633974483]
controller:
  task_axes: [x, y]
  nullspace: {stiffness: 100.0, damping: 20.0, dob_time_constant: 0.005}
  dob: {time_constant: 0.005}
  ismc: {d_max: 20.0, boundary_layer: 0.05}
  torque_limits: 400.0
  driver_model: {mirror: false, command_delay: 1, torque_filter_hz: 100.0,
                 torque_rate_limit: 1000.0, rate_limiter: franky, limit_command: true}
  limits: {hold: true}
  collision: {thresholds: 30.0, reaction: yield_nullspace}
reference: {type: lissajous, amplitude: [0.1, 0.1], angular_frequency: [1.0, 1.0],
            start_from_rest: 0.005}
"""


def main() -> int:
    from drake_imp.control import jit
    from drake_imp.control.fused import FusedLoop
    from drake_imp.sim.parts import make_controller
    from drake_imp.sim.scenario import load_experiment
    from drake_imp.sim.simulate import run_case
    t0 = time.perf_counter()
    exp = load_experiment(text=SCENARIO)
    case = exp.cases[next(iter(exp.cases))]
    with jit.one_line():
        for form in ("fused", "fast"):
            run_case(case, "warm_up", implementation=form)
        FusedLoop(make_controller(case, "fused")).direct()  # the robot loop's one call
    state = "compiled" if jit.ENABLED else "not compiled (Python form)"
    print(f"drake-imp: the controller's stages {state}, ready in "
          f"{time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
