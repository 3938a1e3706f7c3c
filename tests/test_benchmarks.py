"""The benchmark scripts run, and the floor's own controller is a working one."""
import sys

import numpy as np
import pytest
from conftest import REPO
from pydrake.systems.analysis import Simulator

from drake_imp.sim.robot import example_robot_data_root
from drake_imp.sim.scenario import load_experiment

sys.path.insert(0, str(REPO / "benchmarks"))


@pytest.mark.parametrize("path", ["scenarios/paper_fig2_3.yaml", "scenarios/panda_circle.yaml"])
def test_floor_controller_holds_the_arm_like_an_operational_space_controller(path):
    """Level d of benchmarks/floor.py (its own pydrake calls, not drake_imp's controller):
    gravity compensation + task PD + null-space posture PD, started at rest at q0, keeps the
    arm at q0; a nudged start returns toward q0. A wrong C v - g or Lambda would not."""
    if "panda" in path and example_robot_data_root() is None:
        pytest.skip("example-robot-data is not installed")
    import floor
    s = load_experiment(REPO / path).cases["proposed"]
    q0 = np.asarray(s.robot.initial_positions)
    for nudge in (0.0, 0.05):
        diagram, plant = floor.floor_diagram(s, 2)
        sim = Simulator(diagram)
        pc = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
        plant.SetPositions(pc, q0 + nudge)
        sim.AdvanceTo(1.0)
        err = np.abs(plant.GetPositions(pc) - q0).max()
        if nudge == 0.0:
            assert err < 1e-9
        else:
            assert err < 0.5 * nudge


def test_anatomy_and_bench_parse_their_options():
    import anatomy
    import bench_closed_loop
    with pytest.raises(SystemExit) as e:
        anatomy.main(["--help"])
    assert e.value.code == 0
    with pytest.raises(SystemExit) as e:
        bench_closed_loop.main(["--help"])
    assert e.value.code == 0
    import bench_end_to_end
    with pytest.raises(SystemExit) as e:
        bench_end_to_end.main(["--help"])
    assert e.value.code == 0
    with pytest.raises(SystemExit) as e:
        anatomy.main(["--implementation", "fused", "--help"])
    assert e.value.code == 0


def test_bench_collision_runs(capsys):
    """bench_collision's three variants build and run (a few ticks)."""
    import bench_collision
    assert bench_collision.main(["--duration", "0.01", "--repeats", "1"]) == 0
    out = capsys.readouterr().out
    assert "detect only" in out and "yield" in out


@pytest.mark.skipif(example_robot_data_root() is None,
                    reason="example-robot-data is not installed")
def test_robot_tick_replays_one_status_stream_for_every_form(capsys, tmp_path):
    """The robot loop's tick benchmark: the recorded statuses replayed into each form (a
    few ticks), each against the model quantities alone in the same run."""
    import robot_tick
    states = tmp_path / "statuses.npz"
    assert robot_tick.main(["--record", str(states), "--ticks", "30"]) == 0
    assert robot_tick.main(["--states", str(states), "--ticks", "30", "--rounds", "1"]) == 0
    out = capsys.readouterr().out
    assert "model quantities alone:" in out
    for form in ("direct", "simulator", "fast"):
        assert f"{form}: " in out and out.count("x the model's") == 3, out
    assert robot_tick.main(["--states", str(states), "--ticks", "30", "--rounds", "1",
                            "--forms", "direct", "--by-tick"]) == 0
    assert capsys.readouterr().out.count("x the model's") == 1
