"""The robot's driver in the loop (robot.driver): the torque path (libfranka's low-pass, its
rate limit, the transport delay) and the sensors (encoders, noise, the velocity estimate,
the measurement delay). `run` is checked against an independent loop stepped by hand that
applies the formulas in numpy, around the product's own controller and plant."""
import copy
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from drake_imp.sim.diagram import build_plant_side
from drake_imp.sim.parts import make_controller, make_reference
from drake_imp.sim.scenario import ScenarioError, load_experiment
from drake_imp.sim.schema import DriverConfig
from drake_imp.sim.simulate import run_case

PAPER = REPO / "scenarios" / "paper_fig2_3.yaml"
T = 0.001


def paper_case(case: str, driver: dict, duration: float = 0.3):
    """A case of the paper's experiment with ``robot.driver`` set (through the loader)."""
    exp = load_experiment(PAPER, duration=duration)
    s = copy.deepcopy(exp.cases[case])
    s.robot.driver = DriverConfig(**driver)
    return s


def by_hand(s, steps: int):
    """The loop stepped tick by tick: numpy sensors -> the product's controller -> numpy
    torque path -> the product's plant side (built without a driver)."""
    dr = s.robot.driver
    plain = copy.deepcopy(s)
    plain.robot.driver = DriverConfig()
    side = build_plant_side(plain)
    station = Simulator(side.diagram)
    sctx = station.get_mutable_context()
    plant_ctx = side.plant.GetMyMutableContextFromRoot(sctx)
    side.plant.SetPositions(plant_ctx, np.asarray(s.robot.initial_positions))
    tau_in = side.diagram.get_input_port(0)
    tau_in.FixValue(sctx, np.zeros(side.n))
    station.Initialize()
    b = DiagramBuilder()
    ctrl = b.AddSystem(make_controller(s))
    ref = b.AddSystem(make_reference(s))
    b.Connect(ref.get_output_port(), ctrl.GetInputPort("reference"))
    b.ExportInput(ctrl.GetInputPort("estimated_state"), "estimated_state")
    b.ExportOutput(ctrl.GetOutputPort("generalized_force"), "tau")
    diagram = b.Build()
    control = Simulator(diagram)
    cctx = control.get_mutable_context()
    n = side.n
    a_f = T / (T + 1 / (2 * np.pi * dr.torque_filter_hz)) if dr.torque_filter_hz else 1.0
    a_v = T / (T + 1 / (2 * np.pi * dr.velocity.differentiate)) \
        if dr.velocity.differentiate else None
    L = None if dr.torque_rate_limit is None else np.broadcast_to(
        np.asarray(dr.torque_rate_limit, float), (n,))
    res = dr.encoder_resolution
    qs, taus, applied_log, measured_log = [], [], [], []
    measured_hist, applied_hist = [], []
    y = r = None
    qm_prev = vm_prev = None
    for k in range(steps):
        x = side.plant.GetPositionsAndVelocities(plant_ctx).copy()
        q, v = x[:n], x[n:]
        qm = q if res is None else np.round(q / res) * res
        if a_v is None:
            vm = v
        elif qm_prev is None:
            vm = np.zeros(n)
        else:
            vm = a_v * (qm - qm_prev) / T + (1 - a_v) * vm_prev
        qm_prev, vm_prev = qm, vm
        measured_hist.append(np.concatenate([qm, vm]))
        seen = measured_hist[max(0, k - dr.measurement_delay)]
        if k == 0:
            diagram.get_input_port(0).FixValue(cctx, seen)
            control.Initialize()
        else:
            diagram.get_input_port(0).FixValue(cctx, seen)
        c = diagram.get_output_port(0).Eval(cctx).copy()
        control.AdvanceTo((k + 1) * T)
        if y is None:                   # before the first command: zero torque
            y = r = np.zeros(n)
        if dr.rate_limiter == "franky" and L is not None:   # the step before the filter
            y = a_f * np.clip(c, y - L * T, y + L * T) + (1 - a_f) * y
            r = y
        else:
            y = a_f * c + (1 - a_f) * y
            r = r + np.clip(y - r, -L * T, L * T) if L is not None else y
        applied_hist.append(r)
        acting = applied_hist[k - dr.command_delay] if k >= dr.command_delay else np.zeros(n)
        tau_in.FixValue(sctx, acting)
        qs.append(q)
        taus.append(c)
        applied_log.append(acting)
        measured_log.append(seen)
        station.AdvanceTo((k + 1) * T)
    return np.array(qs), np.array(taus), np.array(applied_log), np.array(measured_log)


DETERMINISTIC = [
    ("nominal", dict(command_delay=2, torque_filter_hz=100.0, torque_rate_limit=[3000.0],
                     measurement_delay=1, encoder_resolution=1.2e-5,
                     velocity={"differentiate": 100.0})),
    ("proposed_bl", dict(command_delay=1, torque_filter_hz=100.0, torque_rate_limit=[20000.0],
                         encoder_resolution=1.2e-5)),
    ("dob", dict(command_delay=1, torque_filter_hz=100.0, torque_rate_limit=[5000.0],
                 rate_limiter="franky")),
]


@pytest.mark.parametrize("case, driver", DETERMINISTIC, ids=[c for c, _ in DETERMINISTIC])
def test_run_equals_a_loop_stepped_by_hand_with_the_drivers_formulas(case, driver):
    s = paper_case(case, driver)
    r = run_case(s, case)
    steps = len(r.t) - 1
    q, tau, applied, measured = by_hand(s, steps)
    n = q.shape[1]
    assert np.abs(r["q"][:steps] - q).max() <= 1e-9
    assert np.abs(r["tau"][:steps] - tau).max() <= 1e-6 * max(1.0, np.abs(tau).max())
    assert np.abs(r["tau_applied"][:steps] - applied).max() <= 1e-6 * max(1.0, np.abs(tau).max())
    if "q_measured" in r.signals:
        assert np.abs(r["q_measured"][:steps] - measured[:, :n]).max() <= 1e-12
        assert np.abs(r["v_measured"][:steps] - measured[:, n:]).max() <= 1e-9
    # The effects act: the delay (zero torque before the first command acts), the rate limit
    # (what acts never changes faster than it, from the zero torque before the first command).
    d = s.robot.driver.command_delay
    assert np.all(r["tau_applied"][:d] == 0.0) and np.abs(r["tau_applied"][d]).max() > 0
    assert r["rate_limited"].sum() > 0
    limit = np.asarray(s.robot.driver.torque_rate_limit, float)
    steps_applied = np.abs(np.diff(np.vstack([np.zeros(n), r["tau_applied"]]), axis=0))
    # franky's step limit before the low-pass: what acts moves a L T a cycle at most.
    gain = a_filter(s) if s.robot.driver.rate_limiter == "franky" else 1.0
    assert steps_applied.max() <= gain * limit.max() * T * (1 + 1e-12)


def a_filter(s) -> float:
    g = 2 * np.pi * T * s.robot.driver.torque_filter_hz
    return g / (g + 1)


@pytest.mark.parametrize("limiter", ["libfranka", "franky"])
def test_franky_limit_command_leaves_its_step_limit_idle(limiter):
    """limit_command on franky's path: the command within L T of the filtered torque the
    robot was last sent (so franky's step limit never acts: rate_limited is zero on the
    plant) and of the previous command (its rate within L). On libfranka's form the same
    limit on the command would leave franky's step limit acting: a low-pass lags its input,
    so a command ramping at L is up to (1 - a) / a L T ahead of the filtered torque."""
    from drake_imp.control.config import DriverModelConfig
    drv = dict(command_delay=1, torque_filter_hz=100.0, torque_rate_limit=[2000.0])
    s = paper_case("nominal", dict(drv, rate_limiter="franky"), 0.3)
    s.controller.driver_model = DriverModelConfig(**drv, limit_command=True,
                                                  rate_limiter=limiter)
    r = run_case(s)
    n = r["tau"].shape[1]
    steps = np.abs(np.diff(np.vstack([np.zeros(n), r["tau"]]), axis=0))
    assert steps.max() <= 2000.0 * T * (1 + 1e-12)
    if limiter == "franky":
        assert r["rate_limited"].sum() == 0
    else:
        assert r["rate_limited"].sum() > 0


def test_noise_from_the_same_seed_is_bitwise_equal_and_another_seed_differs():
    noisy = dict(position_noise=[2e-5], velocity={"noise": [1e-3]}, seed=7)
    a = run_case(paper_case("nominal", noisy, 0.1))
    b = run_case(paper_case("nominal", noisy, 0.1))
    c = run_case(paper_case("nominal", {**noisy, "seed": 8}, 0.1))
    assert np.array_equal(a["q_measured"], b["q_measured"]) and np.array_equal(a["q"], b["q"])
    assert not np.array_equal(a["q_measured"], c["q_measured"])
    # The noise is what it says: q_measured - q has the given sigma (2e-5 rad, 8 x 101
    # samples: within 15 %), and the true x is logged apart from the controller's view.
    e = a["q_measured"] - a["q"]
    assert 0.85 * 2e-5 < e.std() < 1.15 * 2e-5
    assert "x_measured" in a.signals and not np.array_equal(a["x"], a["x_measured"])


def test_without_a_driver_nothing_is_added():
    s = paper_case("nominal", {}, 0.05)
    r = run_case(s)
    for key in ("tau_applied", "q_measured", "x_measured", "rate_limited"):
        assert key not in r.signals


@pytest.mark.parametrize("driver, message", [
    ("{command_delay: -1}", "robot.driver.command_delay: "),
    ("{command_delay: 1.5}", "robot.driver.command_delay: "),
    ("{measurement_delay: -2}", "robot.driver.measurement_delay: "),
    ("{torque_filter_hz: 0}", "robot.driver.torque_filter_hz: "),
    ("{torque_rate_limit: -5}", "robot.driver.torque_rate_limit"),
    ("{torque_rate_limit: 0}", "robot.driver.torque_rate_limit"),
    ("{position_noise: .nan}", "robot.driver.position_noise"),
    ("{velocity: {noise: .inf}}", "robot.driver.velocity.noise"),
    ("{velocity: {noise: 0.1, differentiate: 100}}", "robot.driver.velocity: noise"),
    ("{torque_rate_limit: [1, 2, 3]}", "robot.driver.torque_rate_limit: needs 1 or 8"),
    ("{encoder_resolution: 0}", "robot.driver.encoder_resolution: "),
    ("{typo: 1}", "robot.driver.typo"),
])
def test_bad_driver_values_are_one_line_and_exit_2(tmp_path, driver, message):
    f = tmp_path / "bad.yaml"
    f.write_text(f"duration: 0.05\nrobot: {{driver: {driver}}}\n")
    out = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "run", str(f), "--out",
                          str(tmp_path / "o")], capture_output=True, text=True, cwd=REPO,
                         timeout=300)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and "Traceback" not in out.stderr, lines
    assert message in lines[0], lines[0]
    with pytest.raises(ScenarioError):
        load_experiment(f)


def test_torque_rate_metrics_against_an_analytic_command():
    """tau_0 = 2000 t (a ramp: rate 2000 N m/s), tau_1 = 3 sin(50 t) (peak rate 150 N m/s),
    sampled at 1 kHz; the driver's limit 1000 N m/s is exceeded on joint 1 at every tick."""
    from drake_imp.results.metrics import rate_limit_excess, torque_rate_metrics
    from drake_imp.results.result import Result
    t = np.arange(0, 0.5 + 1e-12, T)
    tau = np.stack([2000 * t, 3 * np.sin(50 * t)], axis=1)
    r = Result("c", t, {"tau": tau, "rate_limited": np.zeros_like(tau)},
               meta={"period": T, "driver_rate_limit": [1000.0, 1000.0]})
    m = torque_rate_metrics(r)
    np.testing.assert_allclose(m["max_torque_rate"][0], 2000.0, rtol=1e-9)
    np.testing.assert_allclose(m["max_torque_rate"][1], 150.0, rtol=1e-3)   # max |cos| ~ 1
    assert 140.0 < m["p99_torque_rate"][1] <= m["max_torque_rate"][1]
    assert m["peak_torque_rate_Nm_per_s"] == m["max_torque_rate"][0]
    assert m["rate_limited_ticks"] == [0, 0] and m["rate_limited_fraction"] == 0.0
    line = rate_limit_excess(r)
    assert line.startswith("case 'c': the command's rate exceeds the driver's rate limit on "
                           "500 tick(s)") and "joint 1: 2000 N m/s against 1000" in line
    r.meta["driver_rate_limit"] = [5000.0, 5000.0]
    assert rate_limit_excess(r) is None


def test_run_reports_the_rate_and_says_when_the_driver_clips(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text(PAPER.read_text().replace("duration: 40.0", "duration: 0.2") + "\n")
    exp_text = f.read_text()
    assert "duration: 0.2" in exp_text
    f.write_text(exp_text.replace("robot:\n", "robot:\n  driver: {torque_rate_limit: 2000.0, "
                                  "command_delay: 1}\n", 1))
    out = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "run", str(f), "--case",
                          "nominal", "--out", str(tmp_path / "o")], capture_output=True,
                         text=True, cwd=REPO, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "max dtau/dt [Nm/s]" in out.stdout
    notes = [line for line in out.stderr.splitlines()
             if "exceeds the driver's rate limit" in line]
    assert len(notes) == 1 and notes[0].startswith("note: case 'nominal'")
    import json
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())["nominal"]
    assert len(m["max_torque_rate"]) == 8 and m["peak_torque_rate_Nm_per_s"] > 2000.0
    assert sum(m["rate_limited_ticks"]) > 0
    assert m["applied_torque_rate_Nm_per_s"] <= 2000.0 * (1 + 1e-9)   # what acted obeys it
    assert (tmp_path / "o" / "torque_rate.png").is_file()


@pytest.mark.parametrize("case, driver", DETERMINISTIC, ids=[c for c, _ in DETERMINISTIC])
def test_station_and_control_in_lockstep_with_the_driver_equal_run(case, driver):
    """The station applies the same driver on the robot side (its status carries what the
    driver measures); in lockstep over memq:// the loop is run's to 1e-9, in the same form
    of the controller (the robot loop's default is the fused one, run's the blocks)."""
    from drake_imp.apps.robot_io import lockstep_in_process
    s = paper_case(case, driver)
    s.controller.robot_compensates_gravity = True       # as the drivers' robots do
    control, station = lockstep_in_process(s, "panda")
    r = run_case(s, case, implementation=control.meta["implementation"])
    k = len(control.t)
    assert k == len(r.t) - 1
    assert np.abs(station["q"] - r["q"][:k]).max() <= 1e-9
    seen = r["x_measured"] if "x_measured" in r.signals else r["x"]
    assert np.abs(control["x"] - seen[:k]).max() <= 1e-9
    assert np.abs(control["tau"] - r["tau"][:k]).max() <= 1e-6 * max(1.0, np.abs(r["tau"]).max())


def test_a_driver_aware_dob_sees_no_phantom_disturbance():
    """No disturbance, an exact model: the true disturbance is zero. Behind a 2-period delay
    and the 100 Hz filter, the naive DOB reads the driver's lag as a disturbance; told the
    torque that acts (controller.driver_model = the driver), its estimate stays at the
    discretisation level (measured: naive 14.4, aware 0.023 m/s^2 peak)."""
    from drake_imp.control.config import DriverModelConfig
    drv = dict(command_delay=2, torque_filter_hz=100.0)
    peaks = {}
    for aware in (False, True):
        s = paper_case("nominal", drv, 0.5)
        s.controller.dob = load_experiment(PAPER).cases["dob"].controller.dob
        s.controller.driver_model = DriverModelConfig(**drv) if aware else None
        r = run_case(s)
        peaks[aware] = np.linalg.norm(r["d_hat"], axis=1).max()
    assert peaks[True] < 0.05 and peaks[False] > 100 * peaks[True]


def test_limit_command_keeps_the_robots_limiter_idle():
    """controller.driver_model.limit_command: the command itself never changes faster than
    the rate limit (from the zero torque before it), so the robot's limiter never acts."""
    from drake_imp.control.config import DriverModelConfig
    drv = dict(command_delay=1, torque_filter_hz=100.0, torque_rate_limit=[2000.0])
    s = paper_case("nominal", drv, 0.3)
    s.controller.driver_model = DriverModelConfig(**drv, limit_command=True)
    r = run_case(s)
    steps = np.abs(np.diff(np.vstack([np.zeros(r["tau"].shape[1]), r["tau"]]), axis=0))
    assert steps.max() <= 2000.0 * T * (1 + 1e-12)
    assert r["rate_limited"].sum() == 0


@pytest.mark.slow
@pytest.mark.skipif(__import__("drake_imp.sim.robot", fromlist=["x"])
                    .example_robot_data_root() is None, reason="needs example-robot-data")
def test_panda_circle_franka_naive_exceeds_the_limit_and_the_aware_controller_holds(tmp_path):
    """10 s behind libfranka's filter, rate limit and a 1-period delay: the product's
    proposed settings exceed 1000 N m/s (and lose the circle); the driver-aware proposed
    controller stays at or below 1000 N m/s at every tick, within 0.5 mm of the same-driver
    nominal (measured over 10 s: naive 1,080 mm and 2.3e8 N m/s; aware 0.313 mm, 1000 N m/s,
    the robot's limiter idle)."""
    import json
    out = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "run",
                          str(REPO / "scenarios" / "panda_circle_franka.yaml"), "--case",
                          "proposed", "--case", "proposed_aware",
                          "--out", str(tmp_path / "o"), "--quiet"],
                         capture_output=True, text=True, cwd=REPO, timeout=900)
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    naive = metrics["proposed"]
    assert naive.get("diverged") or max(naive["max_torque_rate"]) > 1000.0, out.stderr
    aware = metrics["proposed_aware"]
    assert max(aware["max_torque_rate"]) <= 1000.0 * (1 + 1e-9)
    assert sum(aware["rate_limited_ticks"]) == 0
    assert aware["max_dev_m"] <= 0.5e-3
    print({c: (m.get("max_dev_m"), m.get("peak_torque_rate_Nm_per_s")) for c, m in
           metrics.items()})


@pytest.mark.slow
def test_a_scenario_with_a_driver_runs_live_and_in_a_sweep(tmp_path):
    from drake_imp.apps.live import LiveSession
    s = paper_case("proposed_bl", dict(command_delay=1, torque_filter_hz=100.0,
                                       encoder_resolution=1.2e-5), 0.2)
    session = LiveSession.build(s, "proposed_bl", realtime_rate=0.0)
    session.advance(0.05)
    r = session.result()
    assert {"tau_applied", "q_measured", "x_measured"} <= set(r.signals)
    study = tmp_path / "study.yaml"
    study.write_text(f"name: drv\nscenario: {PAPER}\ncases: [proposed_bl]\nduration: 0.05\n"
                     f"grid:\n  robot.driver.command_delay: [0, 2]\n"
                     f"  controller.driver_model.command_delay: [2]\n")
    out = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "sweep", str(study),
                          "--workers", "1", "--out", str(tmp_path / "o"), "--quiet"],
                         capture_output=True, text=True, cwd=REPO, timeout=300)
    assert out.returncode == 0, out.stderr
    rows = (tmp_path / "o" / "points.csv").read_text().splitlines()
    assert len(rows) == 1 + 4 and "robot.driver.command_delay" in rows[0]


TWO_LINK = """
name: two_link
duration: 1.0
robot: {urdf: models/planar_2link.urdf, end_effector_frame: ee, gravity: [0, -9.81, 0],
        initial_positions: [-1.2, 1.4], driver: {command_delay: DELAY, torque_filter_hz: 100.0}}
controller: {task_axes: [x, y], nullspace: null, dob: {time_constant: 0.002}}
reference: {type: setpoint, position: [GOAL_X, GOAL_Y]}
"""


def test_the_predicted_stability_boundary_matches_simulation():
    """A 2-link arm (no null space): impedance 400/40 + a naive DOB (tau 2 ms) behind the
    100 Hz low-pass and a command delay of d periods, a 1 cm step. The decoupled linear
    model predicts the first unstable delay; the simulated loop's first unstable delay (its
    error grows instead of settling) is the same within one step."""
    from drake_imp.control.stability import loop_matrix, spectral_radius
    from drake_imp.sim.robot import RobotDescription, make_model_plant
    from drake_imp.sim.schema import resolve_urdf
    urdf = resolve_urdf("models/planar_2link.urdf", REPO)
    model = make_model_plant(RobotDescription(str(urdf), gravity=(0, -9.81, 0)))
    ctx = model.CreateDefaultContext()
    model.SetPositions(ctx, [-1.2, 1.4])
    x0 = model.CalcRelativeTransform(ctx, model.world_frame(),
                                     model.GetFrameByName("ee")).translation()
    delays = list(range(1, 7))
    predicted = next(d for d in delays if spectral_radius(
        loop_matrix(400.0, 40.0, T, d, 100.0, 0.002)) > 1.0)
    simulated = None
    for d in delays:
        text = TWO_LINK.replace("DELAY", str(d)).replace("GOAL_X", str(x0[0] + 0.01)) \
            .replace("GOAL_Y", str(x0[1]))
        s = next(iter(load_experiment(text=text, base_dir=REPO, check_loop=False)
                      .cases.values()))
        try:
            r = run_case(s)
            e = np.linalg.norm(r["x"] - r["xd"], axis=1)
            grows = e[-100:].max() > e[:100].max()
        except Exception:  # noqa: BLE001 - diverged
            grows = True
        if grows:
            simulated = d
            break
    assert simulated is not None and abs(simulated - predicted) <= 1, (predicted, simulated)
    # And the loader refuses the unstable setting, naming the key and a setting that passes.
    text = TWO_LINK.replace("DELAY", str(predicted)).replace("GOAL_X", str(x0[0] + 0.01)) \
        .replace("GOAL_Y", str(x0[1]))
    with pytest.raises(ScenarioError) as e:
        load_experiment(text=text, base_dir=REPO)
    msg = str(e.value)
    assert "controller.driver_model: the linear loop (impedance + DOB, one decoupled task " \
           "axis) is unstable behind the driver's" in msg and \
        "stable with driver_model: {mirror: true}" in msg
    fixed = text.replace("dob: {time_constant: 0.002}",
                         "dob: {time_constant: 0.002}, driver_model: {mirror: true}")
    load_experiment(text=fixed, base_dir=REPO)


def test_the_null_space_boundary_on_the_paper_arm_matches_simulation():
    """The paper's arm, undisturbed impedance (posture PD 100 / 20 on every joint) behind the
    100 Hz low-pass: the posture loop's fastest mode (A(q0)'s smallest eigenvalue, 0.036 kg
    m^2) predicts the first unstable delay; the simulated arm's first unstable delay is the
    same within one step (measured: both 2 periods; with 300 / 1000 Hz the simulation loses
    it one step earlier than predicted). The loader refuses it and its suggestion passes."""
    from drake_imp.sim.scenario import driver_loop_verdict
    base = (REPO / "scenarios" / "paper_driver.yaml").read_text()
    predicted = simulated = None
    for d in range(1, 5):
        exp = load_experiment(text=base.replace("command_delay: 1,", f"command_delay: {d},"),
                              base_dir=REPO / "scenarios", duration=2.0, check_loop=False)
        s = exp.cases["nominal"]
        if predicted is None and not driver_loop_verdict(s).stable:
            predicted = d
        if simulated is None:
            try:
                r = run_case(s)
                e = np.linalg.norm(r["x"] - r["xd"], axis=1)
                chatter = np.abs(np.diff(r["tau"], axis=0)).mean()
                if chatter > 10 * 0.0136:           # the 1-period run's 0.014 N m/step
                    simulated = d
            except Exception:  # noqa: BLE001 - diverged
                simulated = d
    assert predicted is not None and simulated is not None
    assert abs(predicted - simulated) <= 1, (predicted, simulated)
    import yaml
    raw = yaml.safe_load(base.replace("command_delay: 1,", f"command_delay: {predicted},"))
    raw["cases"] = {"nominal": raw["cases"]["nominal"]}
    text = yaml.safe_dump(raw, sort_keys=False)
    with pytest.raises(ScenarioError) as e:
        load_experiment(text=text, base_dir=REPO / "scenarios")
    msg = str(e.value)
    assert "controller.nullspace: the null-space posture loop (its fastest mode of A(q0)) " \
           "is unstable behind the driver's" in msg and "stable with nullspace: {" in msg
    suggestion = msg[msg.index("nullspace: {") + len("nullspace: "):msg.rindex("}") + 1]
    gains = yaml.safe_load(suggestion)
    raw["controller"]["nullspace"].update(gains)
    load_experiment(text=yaml.safe_dump(raw), base_dir=REPO / "scenarios")


def test_force_torque_noise_comes_from_the_drivers_seed():
    """robot.driver.force_torque_noise: the F/T reading of a measured push carries the given
    sigma; the same seed gives a bitwise equal run, another seed a different one."""
    push = REPO / "scenarios" / "push_compliance.yaml"

    def case(seed):
        s = load_experiment(push, duration=0.8).cases["natural"]
        s.disturbance = s.disturbance[:1]                  # the push only
        s.controller.dob = s.controller.ismc = None
        s.controller.external_force.dob = s.controller.external_force.ismc = False
        s.robot.driver = DriverConfig(force_torque_noise=[0.5], seed=seed)
        return s
    a, b, c = run_case(case(4)), run_case(case(4)), run_case(case(5))
    assert np.array_equal(a["f_ext"], b["f_ext"]) and not np.array_equal(a["f_ext"], c["f_ext"])
    on = a.t > 0.6
    residual = a["f_ext"][on] - a["ft_wrench"][on][:, 3:5]
    assert residual.std() == pytest.approx(0.5, rel=0.1)


@pytest.mark.slow
def test_paper_arm_behind_a_delay_and_the_filter_driver_aware_has_no_limit_cycle(tmp_path):
    """The paper's 40 s experiment behind one period of delay and the 100 Hz low-pass
    (scenarios/paper_driver.yaml): the perfect-robot setting proposed_bl cycles (measured
    chatter 114 N m/step); the driver-aware proposed case has chatter at most 2x the
    perfect robot's proposed_bl (measured 0.318 against 0.32) and stays within 1 mm of the
    same-driver nominal (measured 0.834 mm)."""
    import json
    def run(case, duration=None):
        extra = ["--duration", duration] if duration else []
        out = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "run",
                              str(REPO / "scenarios" / "paper_driver.yaml"), "--case", case,
                              "--out", str(tmp_path / case), "--quiet", *map(str, extra)],
                             capture_output=True, text=True, cwd=REPO, timeout=900)
        assert out.returncode == 0, out.stderr
        return json.loads((tmp_path / case / "metrics.json").read_text())[case]
    # Chatter is a mean per step: 10 s of the perfect robot and 5 s of the cycle say it.
    perfect = run_case(load_experiment(PAPER, duration=10.0).cases["proposed_bl"])
    perfect_chatter = float(np.abs(np.diff(perfect["tau"], axis=0)).mean())
    assert run("proposed_bl", 5.0)["chatter_Nm_per_step"] > 10 * perfect_chatter
    aware = run("proposed_aware")                       # the whole 40 s experiment
    assert aware["chatter_Nm_per_step"] <= 2 * perfect_chatter
    assert aware["max_dev_m"] <= 1e-3
