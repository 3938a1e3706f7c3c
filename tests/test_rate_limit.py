"""The ISMC behind the controller's own rate limit (driver_model.limit_command): where the
limit clips the command, the sliding surface is re-seated (anti-windup, as under torque
limits), so that its integral does not wind against the limit. Judged against the nominal
under the same limit, the proposed case is then no further from it than the DOB alone, and
closer on average (the disturbance the DOB cannot follow)."""
import numpy as np
import pytest
from conftest import REPO

from drake_imp.control.blocks.driver_model import DriverTorque, own_limited, own_step_limit
from drake_imp.sim.robot import example_robot_data_root
from drake_imp.sim.scenario import load_experiment
from drake_imp.sim.simulate import run_study_case

needs_erd = pytest.mark.skipif(example_robot_data_root() is None,
                               reason="needs example-robot-data")
LIMITED = {"controller": {"driver_model": {"mirror": True, "limit_command": True}}}


def test_own_limited_flags_where_the_own_step_limit_changed_the_command():
    step = np.full(3, 1.0)
    y_prev, u_prev = np.zeros(3), np.zeros(3)
    command = np.array([0.5, 1.5, -3.0])
    clipped = own_step_limit(command, y_prev, u_prev, step)
    np.testing.assert_array_equal(clipped, [0.5, 1.0, -1.0])
    np.testing.assert_array_equal(own_limited(command, clipped, step), [0.0, 1.0, 1.0])
    # franky's form in the controller: the replica's rate_limited is where the own limit
    # clipped (the robot's limiter idle), for the ISMC's anti-windup
    block = DriverTorque(3, 1e-3, 1, 100.0, [1000.0], franky=True, own_limit=True)
    ctx = block.CreateDefaultContext()
    block.get_input_port().FixValue(ctx, command)
    np.testing.assert_array_equal(block.GetOutputPort("rate_limited").Eval(ctx),
                                  [0.0, 1.0, 1.0])      # L T = 1 N m: 1.5 and -3 clipped


def _max_dev(r, base) -> float:
    return float(np.linalg.norm(r["x"][:, :3] - base["x"][:, :3], axis=1).max())


@pytest.mark.slow
@needs_erd
@pytest.mark.parametrize("name, dob, proposed, duration", [
    ("panda_circle_rate_limit", "dob", "proposed", 3.0),
    ("panda_circle_franka", "dob_aware", "proposed_aware", 3.0)])
def test_behind_its_own_rate_limit_the_proposed_case_is_no_worse_than_the_dob(
        name, dob, proposed, duration):
    """Max (RMS) deviation from the limited nominal over 3 s, measured: panda_circle_rate_limit
    proposed 0.306 (0.101) mm, DOB alone 0.377 (0.244); panda_circle_franka proposed_aware
    0.187 (0.036), dob_aware 0.543 (0.355). Before the re-seat where the own limit clips, the
    proposed cases were 1.004 (0.157) and 0.439 (0.068) mm: the first worse than the DOB
    alone. Every command stays within 1000 N m/s at every tick."""
    exp = load_experiment(REPO / "scenarios" / f"{name}.yaml", duration=duration)
    s_base = exp.cases[exp.baseline]
    if s_base.controller.driver_model is None:          # the nominal under the same limit
        import yaml

        from drake_imp.sim.scenario import _merge
        raw = _merge(exp.raw, {"cases": {exp.baseline: _merge(
            exp.raw["cases"][exp.baseline], LIMITED)}})
        raw.pop("baseline", None)
        exp = load_experiment(text=yaml.safe_dump(raw), base_dir=REPO / "scenarios",
                              duration=duration)
        s_base = exp.cases["nominal"]
    assert s_base.controller.driver_model.limit_command
    base = run_study_case(s_base, "nominal")
    runs = {c: run_study_case(exp.cases[c], c) for c in (dob, proposed)}
    dev = {c: _max_dev(r, base) for c, r in runs.items()}
    rms = {c: float(np.sqrt(np.mean(np.sum((r["x"][:, :3] - base["x"][:, :3]) ** 2, axis=1))))
           for c, r in runs.items()}
    assert dev[proposed] <= dev[dob], dev
    assert rms[proposed] < rms[dob], rms
    for r in (base, *runs.values()):
        rate = np.abs(np.diff(r["tau"], axis=0)).max() / 1e-3
        assert rate <= 1000.0 * (1 + 1e-9)
