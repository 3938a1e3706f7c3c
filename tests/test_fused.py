"""implementation="fused": the controller as one LeafSystem (control/fused.py) against the
block diagram it must equal, case by case, and its cost in Python callbacks per tick."""
import sys

import numpy as np
import pytest
from conftest import REPO

from drake_imp.control.controller import ControllerConfigError
from drake_imp.control.fused import scenario_unsupported
from drake_imp.sim.parts import make_controller
from drake_imp.sim.robot import example_robot_data_root
from drake_imp.sim.scenario import load_experiment
from drake_imp.sim.simulate import run_case

#: The scenario files the fused form covers some cases of (the others it refuses, tested).
FILES = sorted((REPO / "scenarios").glob("*.yaml"))


def expectation(s) -> str:
    """How the two forms must agree on a case:
    - "bitwise": no observer. The impedance law's and the tracking error's MatrixGains sum
      each row's terms in column order, as numpy's elementwise code does here, and the
      ISMC's integral rows have at most two terms (order-free).
    - "1e-12": a task or joint DOB, with a boundary layer or no ISMC. The DOB's matrices
      (r + 2 terms per row) are summed by Eigen's GEMV in column order, by numpy's dot in
      another: 1e-16 relative per tick, 4e-15 m over a second (measured).
    - "physical": the unit-vector ISMC (phi = 0) with a DOB. It turns 1e-16 differences
      into different switching (-d_max s2/|s2| is discontinuous at s2 = 0); the bound is
      the one the cross-kernel regression uses for such cases (1 mm).
    """
    c = s.controller
    observers = c.dob is not None or (c.nullspace is not None and
                                      c.nullspace.dob_time_constant is not None)
    if not observers:
        return "bitwise" if c.ismc is None or c.ismc.boundary_layer > 0 else "physical"
    return "physical" if c.ismc is not None and c.ismc.boundary_layer == 0 else "1e-12"


#: Cases whose links hit an obstacle at 1e6 N/m (elbow_bump's post): the impact amplifies
#: the DOB's round-off (as it does between the fast and the reference blocks: 3e-6 N m of
#: torque); measured 2e-12 to 7e-11 m over the second. Their bound [m]:
AMPLIFIED = {f"elbow_bump/{c}": 1e-9 for c in (
    "dob", "proposed", "proposed_joint_dob", "disturbed_joint_dob", "monitor_yield",
    "monitor_compliant", "monitor_stop", "disturbed_monitor")}
#: Cases whose plant turns round-off into a different motion, as the unit-vector ISMC does:
#: Coulomb friction (panda_friction_payload: the forms agree to 1e-14 m for 0.4 s, then a
#: joint's friction switches at another tick, 3.6e-4 m), and the naive proposed controller
#: behind libfranka's driver, which diverges (panda_circle_franka: 9e-11 m at 1 s, growing).
#: Their bound [m]: the cross-kernel regression's physical one, and 1e-9.
AMPLIFIED.update({"panda_friction_payload/dob": 1e-3,
                      "panda_friction_payload/proposed": 1e-3,
                      "panda_circle_franka/proposed": 1e-9})


def cases():
    out = []
    for f in FILES:
        for case in load_experiment(f).cases:
            out.append(pytest.param(f, case, id=f"{f.stem}/{case}"))
    return out


@pytest.mark.parametrize("path, case", cases())
def test_fused_equals_the_blocks_or_refuses_clearly(path, case):
    exp = load_experiment(path, duration=1.0)
    s = exp.cases[case]
    if "example-robot-data" in s.robot.urdf and example_robot_data_root() is None:
        pytest.skip("example-robot-data is not installed")
    missing = scenario_unsupported(s)
    if missing:
        with pytest.raises(ControllerConfigError, match="does not cover"):
            make_controller(s, implementation="fused")
        return
    blocks = run_case(s, case, implementation="fast")
    fused = run_case(s, case, implementation="fused")
    how = expectation(s)
    worst = float(np.abs(blocks["x"] - fused["x"]).max())
    if how == "bitwise":
        for key in ("x", "q", "v", "tau"):
            assert np.array_equal(blocks[key], fused[key]), key
    elif how == "1e-12":
        assert worst <= (AMPLIFIED.get(f"{path.stem}/{case}", 1e-12)), worst
    else:           # the cross-kernel regression's physical bounds (test_regression.py)
        assert worst <= (1e-3 if s.controller.dob is not None else 0.03), worst
    for key in ("u_nom", "u") + (("d_hat",) if "d_hat" in blocks else ()):
        assert blocks[key].shape == fused[key].shape
    if "collision" in blocks:           # the monitor: the same detections, tick by tick
        assert np.array_equal(blocks["collision"], fused["collision"])


def python_callbacks(implementation: str, ticks: int = 100) -> float:
    """Python functions Drake calls per tick of the paper's proposed case: a profiler hook
    counts every Python call made while its caller frame is inside a pydrake function (a
    ``c_call`` not yet returned: AdvanceTo, Eval), i.e. the callbacks from Drake, nested ones
    included (numpy's own dispatch is not Drake's)."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    from bench_closed_loop import started_loop
    s = load_experiment(REPO / "scenarios/paper_fig2_3.yaml").cases["proposed"]
    sim = started_loop(s, implementation)
    sim.AdvanceTo(0.01)
    inside = {}            # frame -> open C calls
    count = [0]

    def drake(fn) -> bool:
        return str(getattr(fn, "__module__", None) or "").startswith("pydrake") or \
            "pydrake" in repr(getattr(fn, "__self__", None))

    def hook(frame, event, arg):
        if event == "c_call" and drake(arg):
            inside[frame] = inside.get(frame, 0) + 1
        elif event in ("c_return", "c_exception") and drake(arg):
            inside[frame] = inside.get(frame, 1) - 1
        elif event == "call" and inside.get(frame.f_back, 0) > 0:
            count[0] += 1
    sys.setprofile(hook)
    try:
        sim.AdvanceTo(0.01 + ticks * s.controller.period)
    finally:
        sys.setprofile(None)
    return count[0] / ticks


def test_the_fused_tick_is_two_python_callbacks():
    """One output computation and one update per tick, against the blocks' many: the test
    fails if a change adds a per-tick Python callback to the fused form."""
    fused = python_callbacks("fused")
    blocks = python_callbacks("fast")
    assert fused == pytest.approx(2.0, abs=0.02), fused
    assert blocks >= 4.0, blocks          # the counter sees the blocks' (4 in this case)


def test_run_implementation_fused_through_the_cli(tmp_path):
    import subprocess
    p = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "run",
                        str(REPO / "scenarios/paper_fig2_3.yaml"), "--case", "proposed_bl",
                        "--implementation", "fused", "--duration", "0.3", "--quiet",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "proposed_bl.npz").exists()
    from drake_imp.control.config import ControllerConfig, DobConfig, IsmcConfig
    from drake_imp.control.controller import RobustImpedanceController
    from drake_imp.sim.parts import load_robot
    s = load_experiment(REPO / "scenarios/paper_fig2_3.yaml").cases["proposed"]
    config = ControllerConfig(dob=DobConfig(), ismc=IsmcConfig())
    with pytest.raises(ControllerConfigError, match="live session"):
        RobustImpedanceController(load_robot(s), config, implementation="fused", live=True)


def test_graph_of_a_fused_case_draws_the_one_system(tmp_path):
    import subprocess
    out = tmp_path / "fused.dot"
    p = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "graph",
                        str(REPO / "scenarios/paper_fig2_3.yaml"), "--case", "proposed",
                        "--implementation", "fused", "-o", str(out)], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "default --implementation draws the paper's blocks" in p.stdout
    text = out.read_text()
    assert "fused_controller" in text and "task_space_actuator" not in text
    blocks = tmp_path / "blocks.dot"
    subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "graph",
                    str(REPO / "scenarios/paper_fig2_3.yaml"), "--case", "proposed", "-o",
                    str(blocks)], check=True, capture_output=True, timeout=120)
    assert "task_space_actuator" in blocks.read_text()
