"""implementation="fused": the controller as one LeafSystem (control/fused.py) against the
block diagram it must equal, case by case, and its cost in Python callbacks per tick."""
import sys

import numpy as np
import pytest
from conftest import REPO

from drake_imp.control.config import impedance_axes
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
    # A full-matrix impedance (a frame of its own): the law's MatrixGain sums each row of
    # the dense matrices in Eigen's GEMV order, numpy's dot in another.
    dense = impedance_axes(c.impedance, c.task_axes).frame is not None
    if not observers:
        if c.ismc is not None and c.ismc.boundary_layer == 0:
            return "physical"
        return "1e-12" if dense else "bitwise"
    return "physical" if c.ismc is not None and c.ismc.boundary_layer == 0 else "1e-12"


#: Cases whose links hit an obstacle at 1e6 N/m (elbow_bump's post): the impact amplifies
#: the DOB's round-off (as it does between the fast and the reference blocks: 3e-6 N m of
#: torque); measured 2e-12 to 7e-11 m over the second here. Summed in another order (the
#: DOB update as one product [A B] [x; u], as another CPU's BLAS kernel may sum numpy's
#: products), disturbed_joint_dob measured 4.7e-5 m. Their bound [m]: 1e-4, the physics of a
#: stiff impact rather than the code (it is the unit-vector cases' kind of bound).
AMPLIFIED = {f"elbow_bump/{c}": 1e-4 for c in (
    "dob", "proposed", "proposed_joint_dob", "disturbed_joint_dob", "monitor_yield",
    "monitor_compliant", "monitor_stop", "disturbed_monitor")}
#: link4_post's post, the same 1e6 N/m link contact: 1.1e-12 to 8.2e-12 m measured.
AMPLIFIED.update({f"link4_post/{c}": 1e-4 for c in (
    "proposed_joint_dob", "monitor_yield", "monitor_yield_early_release",
    "disturbed_joint_dob", "disturbed_monitor")})
#: Cases whose plant turns round-off into a different motion, as the unit-vector ISMC does:
#: Coulomb friction (panda_friction_payload: the forms agree to 1e-14 m for 0.4 s, then a
#: joint's friction switches at another tick, 3.6e-4 m), and the naive proposed controller
#: behind libfranka's driver, which diverges (panda_circle_franka: 9e-11 m at 1 s, growing).
#: Their bound [m]: the cross-kernel regression's physical one, and 1e-9.
AMPLIFIED.update({"panda_friction_payload/dob": 1e-3,
                      "panda_friction_payload/proposed": 1e-3,
                      "panda_circle_franka/proposed": 1e-9})


def cases():
    """Every case of every scenario; all but the paper's experiment marked slow (make
    test-fast keeps those, make test runs all of them)."""
    out = []
    for f in FILES:
        for case in load_experiment(f).cases:
            marks = () if f.stem == "paper_fig2_3" else (pytest.mark.slow,)
            out.append(pytest.param(f, case, id=f"{f.stem}/{case}", marks=marks))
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
        print(f"{path.stem}/{case}: {worst:.3g} m apart")
        assert worst <= (AMPLIFIED.get(f"{path.stem}/{case}", 1e-12)), worst
    else:           # the cross-kernel regression's physical bounds (test_regression.py)
        assert worst <= (1e-3 if s.controller.dob is not None else 0.03), worst
    # The same npz contents (the fused run logs its controller through one sink).
    assert sorted(blocks.signals) == sorted(fused.signals)
    for key in blocks.signals:
        assert blocks[key].shape == fused[key].shape, key
    assert np.array_equal(blocks["xd"], fused["xd"])       # the reference read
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


def test_the_fused_tick_is_one_python_callback():
    """One output computation per tick (the state is held by a C++ ZeroOrderHold), against
    the blocks' four: the test fails if a change adds a per-tick Python callback to the
    fused form."""
    fused = python_callbacks("fused")
    blocks = python_callbacks("fast")
    assert fused == pytest.approx(1.0, abs=0.02), fused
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
    live = RobustImpedanceController(load_robot(s), config, implementation="fused", live=True)
    for name, size in (("switches", 3), ("impedance_gains", 4), ("external_wrench", 2)):
        assert live.GetInputPort(name).size() == size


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


def test_one_logger_takes_the_fused_controller():
    """A fused run logs every controller signal from its tick: three sinks (tick, plant
    state, joint disturbance) where the blocks have eleven, for the same Result keys."""
    from pydrake.systems.primitives import VectorLogSink

    from drake_imp.sim.diagram import build_diagram
    s = load_experiment(REPO / "scenarios/paper_fig2_3.yaml").cases["proposed"]

    def sinks(implementation):
        loop = build_diagram(s, implementation=implementation)
        return sum(isinstance(x, VectorLogSink) for x in loop.diagram.GetSystems()), loop
    fused, loop = sinks("fused")
    blocks, _ = sinks("fast")
    assert fused == 3 and blocks >= 10, (fused, blocks)
    assert {"tau", "x", "u_ismc", "d_hat_q", "xd"} <= set(loop.signals)


def test_the_robot_loop_in_lockstep_equals_the_blocks():
    """control over LCM (memq://, station and control in one process, lockstep): the fused
    form's commands and the robot's motion against the blocks'. Bitwise without observers
    (impedance); with the task and joint DOBs (proposed) within round-off: the DOBs' sums
    in another order (measured 3e-13 N m of torque, 2e-16 rad)."""
    if example_robot_data_root() is None:
        pytest.skip("example-robot-data is not installed")
    from drake_imp.apps.robot_io import lockstep_in_process
    exp = load_experiment(REPO / "scenarios/panda_circle.yaml")
    for case, bitwise in (("impedance", True), ("proposed", False)):
        s = exp.cases[case]
        (cb, sb), (cf, sf) = (lockstep_in_process(s, duration=0.5, implementation=i)
                              for i in ("fast", "fused"))
        assert len(cf.t) == len(cb.t) == 500
        if bitwise:
            assert np.array_equal(cb["tau"], cf["tau"]) and np.array_equal(sb["q"], sf["q"])
        else:
            assert not np.array_equal(cb["d_hat"], 0.0 * cb["d_hat"])   # the DOB is at work
            assert np.abs(cb["tau"] - cf["tau"]).max() <= 1e-9
            assert np.abs(sb["q"] - sf["q"]).max() <= 1e-12


def test_where_each_form_is_the_default(tmp_path, monkeypatch):
    """run, graph and inspect build the blocks; control, sweep, dmax-study and tune the fused
    form where it covers the case (the blocks where not); the scenario's
    controller.implementation and a command line's --implementation choose otherwise; a
    fused form asked for where it does not cover the case is refused in one line."""
    import copy
    import subprocess

    from drake_imp.control.fused import choose_implementation
    s = load_experiment(REPO / "scenarios/paper_fig2_3.yaml").cases["proposed"]
    c = s.controller
    assert choose_implementation(c) == "fast"
    assert choose_implementation(c, default="fused") == "fused"
    assert choose_implementation(c, "reference", default="fused") == "reference"
    keyed = copy.deepcopy(c)
    keyed.implementation = "fast"
    assert choose_implementation(keyed, default="fused") == "fast"
    assert choose_implementation(keyed, "fused") == "fused"       # the flag overrides
    # The fused form covers every option today; were one uncovered, a fused default falls
    # back to the blocks, and a fused form asked for is refused, in one line, also when
    # the scenario's key asks for it (checked at load).
    import drake_imp.control.fused as fused_module
    from drake_imp.control.config import check_controller_config
    monkeypatch.setattr(fused_module, "unsupported", lambda config, live=False: ["an option"])
    assert choose_implementation(c, default="fused") == "fast"
    with pytest.raises(ValueError, match="uses an option, which the fused form does not"):
        choose_implementation(c, "fused")
    said = []

    def bad(key, msg):
        said.append(f"{key}: {msg}")
        raise ValueError(msg)
    with pytest.raises(ValueError):
        check_controller_config(keyed.__class__(**{**vars(keyed), "implementation": "fused"}),
                                8, bad)
    assert said == ["implementation: the fused form does not cover an option; use fast (the "
                    "block diagram)"]
    monkeypatch.undo()
    # The studies' runs (sweep, tune, dmax-study) and the robot loop.
    import drake_imp.sim.simulate as simulate
    seen = []
    real = simulate.run_case
    monkeypatch.setattr(simulate, "run_case", lambda *a, implementation=None, **k: (
        seen.append(implementation), real(*a, implementation=implementation, **k))[1])
    short = copy.deepcopy(s)
    short.duration = 0.05
    simulate.run_study_case(short, "proposed")
    assert seen == ["fused"]
    from pydrake.lcm import DrakeLcm

    from drake_imp.apps.robot_io import RobotControl
    if example_robot_data_root() is not None:
        panda = load_experiment(REPO / "scenarios/panda_circle.yaml").cases["proposed"]
        assert RobotControl(panda, "panda", DrakeLcm("memq://")).implementation == "fused"
        assert RobotControl(panda, "panda", DrakeLcm("memq://"),
                            implementation="fast").implementation == "fast"
    # The scenario key through the command line: a run of a fused-keyed file is fused.
    keyed_file = tmp_path / "keyed.yaml"
    keyed_file.write_text((REPO / "scenarios/paper_fig2_3.yaml").read_text().replace(
        "  period: 0.001", "  implementation: fused\n  period: 0.001", 1))
    p = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "graph", str(keyed_file),
                        "--case", "proposed", "-o", str(tmp_path / "k.dot")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "fused_controller" in (tmp_path / "k.dot").read_text()


@pytest.mark.slow
def test_a_force_aware_ismc_under_anti_windup_equals_the_blocks():
    """contact_wall's force-aware proposed case with torque limits at 90 % of its peak
    torques (clipped at 1,446 of 2,001 ticks): IntegralSlidingMode's z with the known
    acceleration's integral W, re-seated or frozen on a clipped tick, in both forms. Within
    round-off (a DOB: measured 2e-14 and 4e-15 m)."""
    import copy

    from drake_imp.control.config import AntiWindupConfig
    base = load_experiment(REPO / "scenarios/contact_wall.yaml",
                           duration=2.0).cases["proposed_aware_dist"]
    peak = np.abs(run_case(base, "peak")["tau"]).max(axis=0)
    for how in ("reset", "freeze"):
        s = copy.deepcopy(base)
        s.controller.torque_limits = [float(v) for v in 0.9 * peak]
        s.controller.anti_windup = AntiWindupConfig(ismc=how)
        blocks = run_case(s, how, implementation="fast")
        fused = run_case(s, how, implementation="fused")
        clipped = int((blocks["saturated"].max(axis=1) > 0).sum())
        assert 100 < clipped < len(blocks.t) - 100, clipped
        assert np.abs(blocks["x"] - fused["x"]).max() <= 1e-12, how
        assert np.abs(blocks["s"] - fused["s"]).max() <= 1e-9, how


def test_a_live_session_is_the_same_in_both_forms():
    """push_compliance's live case driven headless through its panel (a push, the DOB and
    the ISMC off and on, a new stiffness, force awareness off and on): the fused form's run
    against the blocks'. Within round-off (measured 2e-15 m, 5e-12 N m)."""
    from drake_imp.apps.live import LiveSession
    s = load_experiment(REPO / "scenarios/push_compliance.yaml").cases["natural"]
    runs = {}
    for form in ("fast", "fused"):
        session = LiveSession.build(s, "natural", realtime_rate=0.0, implementation=form)
        p = session.panel
        for t, changes in ((0.3, {p.amplitude: 30.0}), (0.5, {p.push["x"]: 10.0}),
                           (0.7, {p.switches["dob"]: 0.0}), (0.9, {p.switches["ismc"]: 0.0}),
                           (1.1, {p.switches["ismc"]: 1.0, p.switches["dob"]: 1.0}),
                           (1.3, {p.stiffness: 100.0}),
                           (1.5, {p.switches["force_aware"]: 0.0}),
                           (1.7, {p.switches["force_aware"]: 1.0})):
            for name, value in changes.items():
                session.set(name, value)
            session.advance(t)
        runs[form] = session.result()
        session.meshcat.Delete()
    blocks, fused = runs["fast"], runs["fused"]
    assert sorted(blocks.signals) == sorted(fused.signals)
    switched = blocks["switches"][:, :3]
    assert (switched == 0).any(axis=0).all()        # every switch was off at some tick
    assert np.abs(blocks["x"] - fused["x"]).max() <= 1e-12
    assert np.abs(blocks["tau"] - fused["tau"]).max() <= 1e-9
    assert np.abs(blocks["u_ismc"] - fused["u_ismc"]).max() <= 1e-9


def test_the_robots_torque_space_sends_the_same_command_without_the_models_gravity():
    """With robot_compensates_gravity and nothing that needs g(q) apart, the controller
    computes the command in the torque the robot is commanded (no gravity call, no
    minus_gravity block): the model's bias is C v + D v, which is the whole bias (C v - g +
    D v) plus pydrake's gravity forces; the command is the one computed with gravity and
    less it, at any state. Torque limits (they clip tau with gravity) keep the subtraction."""
    from pydrake.systems.framework import DiagramBuilder  # noqa: F401 (pydrake loaded)

    from drake_imp.control.blocks.task_state import model_quantities
    s = load_experiment(REPO / "scenarios/fr3_circle.yaml").cases["proposed"]
    assert s.controller.robot_compensates_gravity and s.controller.torque_limits is None
    blocks = make_controller(s, implementation="fast")
    assert blocks.robot_torque_space and "minus_gravity" not in blocks.blocks
    ctl = make_controller(s, implementation="fused")
    fused = ctl.blocks["fused_controller"]
    assert fused.robot_torque_space
    tk = fused._task
    rng = np.random.default_rng(3)
    n, m = fused.n, fused.m
    q0 = np.asarray(s.robot.initial_positions, dtype=float)
    for _ in range(5):
        state = np.concatenate((q0 + rng.uniform(-0.3, 0.3, n), rng.uniform(-1, 1, n)))
        _, robot_bias, zeros, *_ = model_quantities(
            tk._plant, tk._ctx, tk._frame, state, True, tk._scratch, tk._damping, True, True)
        _, bias, tau_g, *_ = model_quantities(
            tk._plant, tk._ctx, tk._frame, state, True, tk._scratch, tk._damping, True)
        tk._plant.SetPositionsAndVelocities(tk._ctx, state)
        g = tk._plant.CalcGravityGeneralizedForces(tk._ctx)        # pydrake's, independent
        assert not zeros.any() and np.abs(tau_g - g).max() <= 1e-12 * np.abs(g).max()
        assert np.abs(robot_bias - (bias + g)).max() <= 1e-12 * np.abs(g).max()
        ref = np.concatenate((rng.uniform(-0.05, 0.05, m) + 0.4, np.zeros(2 * m)))
        x = fused.x0.copy()
        sl = np.cumsum([0] + list(fused.layout.values()))
        at = dict(zip(fused.layout, zip(sl[:-1], sl[1:])))
        a, b = at["command"]
        command = fused.compute(x, state, ref, 0.0)[a:b]
        fused.robot_torque_space, tk._gravity = False, True     # tau - g, as before
        with_gravity = fused.compute(x, state, ref, 0.0)[a:b]
        fused.robot_torque_space, tk._gravity = True, False
        assert np.abs(command - with_gravity).max() <= 1e-9 * max(1.0, np.abs(g).max())
    s.controller.torque_limits = [80.0] * n
    limited = make_controller(s, implementation="fast")
    assert not limited.robot_torque_space and "minus_gravity" in limited.blocks
