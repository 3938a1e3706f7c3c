"""A Franka through libfranka (franky-control), against franky-sim's MuJoCo FR3 serving the
real FCI protocol on a 127.x.y.z address, started and stopped by each test that needs it."""
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import REPO

sys.path.insert(0, str(REPO / "tools"))
from franka_emulators import FSIM_PYTHON, Emulator  # noqa: E402

from drake_imp.apps.franka_io import (  # noqa: E402
    FRANKY_MISSING,
    CommandPath,
    compare_models,
    identify_command_path,
)

FR3 = REPO / "scenarios/fr3_circle.yaml"
PLANTED = REPO / "scenarios/fr3_reflexes.yaml"
needs_franka_sim = pytest.mark.skipif(not FSIM_PYTHON.exists(),
                                      reason="franka-sim's venv is missing (make franka-sim)")
needs_emulator = pytest.mark.skipif(
    any(__import__("importlib").util.find_spec(m) is None for m in ("franky", "franky_sim")),
    reason="franky-control and franky-sim are not installed")


def test_identify_recovers_a_known_command_path():
    """A path simulated here (independently of the code under test): franky's step limit on
    the filtered torque, libfranka's 100 Hz low-pass, two cycles of delay."""
    rng = np.random.default_rng(0)
    T, n, d, f, step = 1e-3, 3, 2, 100.0, 1.0
    u = np.cumsum(rng.normal(scale=0.4, size=(3000, n)), axis=0)   # a wandering command
    g = 2 * np.pi * T * f
    a = g / (g + 1)
    y = np.zeros_like(u)
    for k in range(1, len(u)):
        c = u[k - d] if k >= d else np.zeros(n)
        c = np.clip(c, y[k - 1] - step, y[k - 1] + step)
        y[k] = a * c + (1 - a) * y[k - 1]
    found = identify_command_path(u, y, T, max_delta_tau=step)
    assert found["delay"] == d
    assert found["cutoff_hz"] == pytest.approx(f, rel=1e-6)
    # Without the step limit in the model, the fit is worse but the delay is still found.
    loose = identify_command_path(u, y, T)
    assert loose["rms_residual"] > 10 * found["rms_residual"]


def test_identify_refuses_what_is_not_a_session_log(tmp_path):
    bad = tmp_path / "x.npz"
    bad.write_bytes(b"not a zip")
    other = tmp_path / "other.npz"
    np.savez(other, t=np.zeros(3), tau=np.zeros((3, 7)))
    for path, says in ((bad, "not a session log"), (other, "no tau_J_d in it")):
        p = subprocess.run(cli("identify", path), capture_output=True, text=True, timeout=120)
        assert p.returncode == 2 and says in p.stderr and "Traceback" not in p.stderr


def test_the_served_model_is_checked_against_the_scenarios():
    text = (REPO / "models/fr3/fr3.urdf").read_text()
    assert compare_models(text, text) == []
    changed = text.replace('upper="2.9007" velocity="2.62"', 'upper="2.8" velocity="2.62"', 1)
    differ = compare_models(text, changed)
    assert len(differ) == 1 and "joint1 upper 2.8" in differ[0]


def test_the_command_path_comes_from_the_scenarios_driver():
    from drake_imp.sim.scenario import load_experiment
    s = load_experiment(FR3).cases["proposed"]
    path = CommandPath.from_driver(s.robot.driver, s.controller.period)
    assert path == CommandPath(cutoff_frequency=100.0, limit_rate=False, max_delta_tau=1.0)


def cli(*args):
    return [sys.executable, "-m", "drake_imp.apps.cli", *map(str, args)]


def test_without_franky_the_driver_says_how_to_install_it(tmp_path):
    code = ("import sys; sys.modules['franky'] = None; from drake_imp.apps.cli import main; "
            f"sys.exit(main(['control', {str(FR3)!r}, '--driver', 'franka', '--host', "
            "'127.0.0.1']))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       cwd=tmp_path, timeout=120)
    assert p.returncode == 2, p.stderr
    assert FRANKY_MISSING in p.stderr and "Traceback" not in p.stderr


@needs_emulator
def test_a_host_without_a_robot_is_one_line(tmp_path):
    p = subprocess.run(cli("control", FR3, "--driver", "franka", "--host", "127.3.2.1",
                           "--out", tmp_path), capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert "cannot reach a Franka at 127.3.2.1" in p.stderr and "Traceback" not in p.stderr


def _control(host, case, out, duration, scenario=FR3, *extra):
    return subprocess.Popen(cli("control", scenario, "--driver", "franka", "--host", host,
                                "--case", case, "--duration", duration, "--out", out, *extra),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _met_its_cycle(m) -> bool:
    """The loop answered every tick, p99 below the 1 ms cycle (docs/franka.md: on this 2-core
    VM it often does not, and a late answer is what loses a case)."""
    return m["ticks"] == 3001 and m["latency_p99_s"] < 1e-3


@needs_emulator
@pytest.mark.serial
def test_every_case_on_franky_sim_through_libfranka(tmp_path):
    """Each case of the shipped FR3 scenario on a fresh emulator, 3 s of robot time (the
    emulator on CPU 0, the loop on CPU 1). A run whose loop met its cycle ends normally,
    the command within 1000 N m/s, every command arriving; among those: the proposed case
    within 0.3 mm, plain impedance at least 10 times that, the DOB in between and at least 5
    times closer than impedance (20 s measured: 1.93 / 0.209 / 0.029 mm). A run whose loop
    did not meet it (answers past 1 ms: in 3 of 7 clean-clone CI runs here, one case lost
    each time) must still end in one line, never a traceback; docs/franka.md says what
    happens then."""
    import json
    errors = {}
    for case in ("impedance", "dob", "proposed"):
        with Emulator(cpu=0) as emu:
            p = _control(emu.host, case, tmp_path / case, 3.0, FR3, "--cpu", "1")
            out, err = p.communicate(timeout=300)
        assert "Traceback" not in err
        m = json.loads((tmp_path / case / "metrics.json").read_text())
        if not _met_its_cycle(m):
            assert p.returncode in (0, 1), err             # ran, or the watchdog's stop
            continue
        assert p.returncode == 0, err
        assert m["stopped"] is None and m["min_success_rate"] >= 0.99
        assert m["max_command_rate"] <= 1000.0 + 1e-6
        errors[case] = m["max_error_after_1s_m"]
    if {"dob", "impedance"} <= set(errors):
        assert errors["dob"] < errors["impedance"] / 5, errors
    if "proposed" in errors:
        assert errors["proposed"] <= 0.3e-3, errors
        for other, factor in (("impedance", 10.0), ("dob", 1.0)):
            if other in errors:
                assert errors[other] > factor * errors["proposed"], errors


@needs_emulator
@pytest.mark.serial
def test_identify_finds_the_path_tau_J_d_shows(tmp_path):
    """--identify on franky-sim: tau_J_d is libfranka's 100 Hz low-pass (within 20 %) of the
    command two cycles behind, which the scenario writes as command_delay: 1."""
    import json
    with Emulator() as emu:
        p = subprocess.run(cli("control", FR3, "--driver", "franka", "--host", emu.host,
                               "--identify", "--out", tmp_path), capture_output=True,
                           text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    found = m["identified_path"]
    assert "robot.driver: {command_delay:" in p.stderr
    if m["ticks"] == 1001 and m["latency_p99_s"] < 1e-3:      # the loop met its cycle
        assert found["delay"] == 2 and found["command_delay"] == 1
        assert found["cutoff_hz"] == pytest.approx(100.0, rel=0.2)
    else:       # late answers add to the lag tau_J_d shows (4 of 9 runs on this VM)
        print(f"the loop missed its cycle (p99 {m['latency_p99_s'] * 1e3:.2f} ms): lag "
              f"{found['delay']}")
        assert found["delay"] >= 2
    # The same from the log alone (drake-imp identify), with the session's step limit.
    q = subprocess.run(cli("identify", tmp_path / "control.npz"), capture_output=True,
                       text=True, timeout=120)
    assert q.returncode == 0, q.stderr
    again = json.loads(q.stdout)
    assert again["delay"] == found["delay"]
    assert again["command_delay"] == found["command_delay"]
    assert again["cutoff_hz"] == pytest.approx(found["cutoff_hz"], rel=1e-9)


@needs_emulator
@pytest.mark.serial
def test_an_emulator_that_dies_mid_run_is_one_line_and_the_log_is_kept(tmp_path):
    with Emulator() as emu:
        p = _control(emu.host, "dob", tmp_path, 20.0)
        time.sleep(6.0)
        emu.kill()
        out, err = p.communicate(timeout=120)
    assert p.returncode == 1, err
    assert "drake-imp: stopped:" in err and "Traceback" not in err
    assert (tmp_path / "control.npz").exists() and (tmp_path / "metrics.json").exists()


def test_the_fr3_nominal_circle_obeys_the_impedance():
    """The FR3's nominal 6-D case (exact model, the scenario's driver mirrored): e'' + B e'
    + K e = 0 from e(0) = 0, e'(0) = -x_d'(0) decays as t exp(-20 t): below 1e-9 m after
    1 s, so the hand is on the circle to the driver's small lag. Before Lambda's floor was
    judged on the scaled J A^-1 J^T, the light wrist (cond 1e5) floored it and the posture
    leaked into the task: 29 mm. (The served URDF as it is: without rotor inertia.)"""
    from drake_imp.sim.scenario import load_experiment
    from drake_imp.sim.simulate import run_case
    s = load_experiment(FR3, duration=2.0).cases["nominal"]
    s.robot.rotor_inertia = None
    r = run_case(s)
    e = np.linalg.norm(r["x"][:, :3] - r["xd"][:, :3], axis=1)
    assert e[r.t >= 1.0].max() < 5e-5


def _fr3_without(tmp_path, *lines: str, name: str = "fr3.yaml"):
    """fr3_circle.yaml without the given lines (its URDF made absolute)."""
    text = FR3.read_text()
    for line in lines:
        assert line in text
        text = text.replace(line, "")
    path = tmp_path / name
    path.write_text(text.replace("urdf: models/fr3/fr3.urdf", f"urdf: {REPO}/models/fr3/fr3.urdf"))
    return path


DRIVER_LINE = ("  driver: {command_delay: 1, torque_filter_hz: 100.0, torque_rate_limit: 1000.0, "
               "rate_limiter: franky, reflexes: franka}\n")
MODEL_LINE = "  driver_model: {mirror: true, limit_command: true}\n"


def test_a_case_without_the_command_path_gets_the_frankas_said_in_one_line(tmp_path):
    """What a user writes first (no robot.driver, no controller.driver_model) gets a Franka's
    command path and the mirror of it, said in one line naming every key, before any
    connection (no robot at the host: it then stops there, in one line)."""
    path = _fr3_without(tmp_path, DRIVER_LINE, MODEL_LINE)
    p = subprocess.run(cli("control", path, "--driver", "franka", "--host", "127.3.2.1",
                           "--case", "proposed"), capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    said = [line for line in p.stderr.splitlines() if "a Franka's defaults" in line]
    assert said == ["control: a Franka's defaults, where the case gives none: robot.driver: "
                    "{command_delay: 1, torque_filter_hz: 100.0, torque_rate_limit: 1000.0, "
                    "rate_limiter: franky}; controller.driver_model: {mirror: true, "
                    "limit_command: true, measured: true}"], p.stderr
    assert "cannot reach" in p.stderr


def test_the_frankas_defaults_are_the_shipped_fr3_circles_path():
    """franka_defaults on fr3_circle without its driver and driver model loads the command
    path the shipped scenario gives (the one measured on franky-sim, docs/franka.md), and a
    case's own keys stay."""
    import copy

    import yaml

    from drake_imp.apps import franka_io as fio
    from drake_imp.apps.cli import _with_override
    from drake_imp.sim.scenario import load_experiment
    shipped = load_experiment(FR3)
    raw = copy.deepcopy(shipped.raw)
    del raw["robot"]["driver"], raw["controller"]["driver_model"]
    raw["robot"]["urdf"] = str(REPO / "models/fr3/fr3.urdf")
    bare = load_experiment(text=yaml.safe_dump(raw), base_dir=REPO / "scenarios")
    override, said = fio.franka_defaults(bare.cases["proposed"])
    assert len(said) == 2
    bare.path = FR3
    _, s = _with_override(bare, "proposed", override)
    want = shipped.cases["proposed"]
    for key in ("command_delay", "torque_filter_hz", "torque_rate_limit", "rate_limiter"):
        assert getattr(s.robot.driver, key) == getattr(want.robot.driver, key), key
    assert s.controller.driver_model.mirror and s.controller.driver_model.limit_command
    assert s.controller.driver_model.measured and not want.controller.driver_model.measured
    assert fio.refuse_for_franka(s) is None
    # the scenario's own keys take precedence: a driver model it gives is kept, told to use
    # tau_J_d unless it says measured itself
    assert fio.franka_defaults(want) == ({"controller": {"driver_model": {"measured": True}}},
                                         ["controller.driver_model.measured: true (the "
                                          "robot's tau_J_d)"])
    assert fio.franka_defaults(want, measured_given=True)[0] == {}


def test_a_driver_that_contradicts_the_frankas_is_refused_naming_the_whole_fix(tmp_path):
    """A rate limit in libfranka's form (through franky it is the step limit before the
    low-pass): refused before any connection, the message naming every key of the path."""
    path = _fr3_without(tmp_path, "rate_limiter: franky, ")
    p = subprocess.run(cli("control", path, "--driver", "franka", "--host", "127.3.2.1",
                           "--case", "proposed"), capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert "robot.driver: {command_delay: 1, torque_filter_hz: 100.0, torque_rate_limit: " \
        "1000.0, rate_limiter: franky}" in p.stderr and "cannot reach" not in p.stderr


def test_a_franka_gets_the_joint_limit_guard_unless_told_otherwise(tmp_path):
    """A scenario without controller.limits driven on a Franka: the guard is on, said in one
    line (before any connection: no robot at the host is needed); --no-limit-guard leaves it
    off; over LCM the flag is refused, naming it."""
    path = tmp_path / "planted.yaml"
    path.write_text(PLANTED.read_text().replace("urdf: models/fr3/fr3.urdf",
                                                f"urdf: {REPO}/models/fr3/fr3.urdf"))
    base = ["control", path, "--driver", "franka", "--host", "127.3.2.1", "--case", "hold"]
    on = subprocess.run(cli(*base), capture_output=True, text=True, timeout=120)
    off = subprocess.run(cli(*base, "--no-limit-guard"), capture_output=True, text=True,
                         timeout=120)
    assert "joint-limit guard is on" in on.stderr and "cannot reach" in on.stderr
    assert "joint-limit guard" not in off.stderr and "cannot reach" in off.stderr
    lcm = subprocess.run(cli("control", path, "--case", "hold", "--lcm", "memq://",
                             "--no-limit-guard"), capture_output=True, text=True, timeout=120)
    assert lcm.returncode == 2 and "--no-limit-guard: only with --driver franka" in lcm.stderr


def test_rotor_inertia_is_added_to_the_mass_matrix_of_plant_and_model():
    """robot.rotor_inertia adds its values to A(q)'s diagonal, in the simulated plant and the
    controller's model alike (against a plain Drake plant of the same URDF)."""
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    import drake_imp
    from drake_imp.sim.scenario import load_experiment
    s = load_experiment(FR3).cases["proposed"]
    q0 = np.asarray(s.robot.initial_positions)
    plain = MultibodyPlant(0.0)
    Parser(plain).AddModels(str(REPO / "models/fr3/fr3.urdf"))
    plain.WeldFrames(plain.world_frame(), plain.GetFrameByName("base"))
    plain.Finalize()
    ctx = plain.CreateDefaultContext()
    plain.SetPositions(ctx, q0)
    expected = plain.CalcMassMatrix(ctx) + np.diag(s.robot.rotor_inertia)
    plant = drake_imp.load_robot(s)
    pc = plant.CreateDefaultContext()
    plant.SetPositions(pc, q0)
    np.testing.assert_allclose(plant.CalcMassMatrix(pc), expected, rtol=1e-12, atol=1e-12)
    controller = drake_imp.make_controller(s)
    np.testing.assert_allclose(controller._A0, expected, rtol=1e-12, atol=1e-12)
    # The load-time checks' shared model (the null-space stability check reads A(q0) there):
    # it had no rotor inertia, its cache key left it out.
    from drake_imp.sim.robot import shared_model_plant
    from drake_imp.sim.schema import robot_description
    model = shared_model_plant(robot_description(s.robot))
    mc = model.CreateDefaultContext()
    model.SetPositions(mc, q0)
    np.testing.assert_allclose(model.CalcMassMatrix(mc), expected, rtol=1e-12, atol=1e-12)


@needs_emulator
@needs_franka_sim
@pytest.mark.serial
def test_franka_sim_with_the_robots_reflexes(tmp_path):
    """franka-sim with the motion limits and communication constraints enforced (on CPU 0,
    the loop on CPU 1: Emulator's docstring). The DOB case runs 3 s without a reflex and
    without losing the hand. (How close it holds depends on whether the emulator keeps its
    1 kHz on this machine: 0.21-2.1 mm measured here, docs/franka.md; the accuracy is
    asserted on franky-sim.) A reference that leaves the workspace (x out to +0.5 m) must
    trip a reflex: it does, and the stop names it (exit 1, the log kept)."""
    import json
    with Emulator("franka-sim", cpu=0) as emu:
        p = _control(emu.host, "dob", tmp_path / "dob", 3.0, FR3, "--cpu", "1")
        out, err = p.communicate(timeout=300)
    assert "Traceback" not in err
    m = json.loads((tmp_path / "dob" / "metrics.json").read_text())
    if m["latency_p99_s"] < 1e-3:            # the loop met its cycle (_met_its_cycle)
        assert p.returncode == 0, err
        assert m["stopped"] is None and m["ticks"] >= 2900     # its clock may skip a cycle
        assert m["max_error_after_1s_m"] < 5e-3 and m["max_command_rate"] <= 1000.0 + 1e-6
    else:
        assert p.returncode in (0, 1), err
    reach = tmp_path / "fr3_reach.yaml"
    reach.write_text(FR3.read_text()
                     .replace("urdf: models/fr3/fr3.urdf", f"urdf: {REPO}/models/fr3/fr3.urdf")
                     .replace("amplitude: [0.0, 0.05, 0.05]", "amplitude: [0.5, 0.0, 0.0]")
                     .replace("angular_frequency: [0.0, 1.5, 1.5]",
                              "angular_frequency: [0.5, 0.0, 0.0]"))
    with Emulator("franka-sim", cpu=0) as emu:
        p = _control(emu.host, "impedance", tmp_path / "reach", 6.0, reach, "--cpu", "1")
        out, err = p.communicate(timeout=300)
    assert p.returncode == 1 and "Traceback" not in err
    assert "the robot stopped the motion: joint_velocity_violation" in err
    m = json.loads((tmp_path / "reach" / "metrics.json").read_text())
    assert m["stopped"]["errors"] == ["joint_velocity_violation"]
    assert (tmp_path / "reach" / "control.npz").exists()


@needs_emulator
@needs_franka_sim
@pytest.mark.serial
def test_franka_sim_names_the_reflex_run_predicts(tmp_path):
    """fr3_reflexes' planted cases (a wrist spun into its envelope, a torque step, a posture
    past a joint's limit) through libfranka on franka-sim with its reflexes, on the model it
    serves (--served-model; the emulator on CPU 0, the loop on CPU 1): the robot stops the
    motion with the reflex `drake-imp run` names for the case on that model, on every run
    whose loop met its cycle (the guard a Franka gets by default left off: it keeps the
    wrists from their limits). When it stops depends on the machine's timing as well (a
    clean-clone run with every cycle answered stopped into_limit 65 ms before run's time):
    printed here, measured by benchmarks/franka_emulators.py. (franka-sim serves the FR3's
    newer joint limits, joint 7 at +-3.0196 rad instead of models/fr3's 3.0508: on
    models/fr3 run's wrist reaches its envelope 71 ms later, docs/reflexes.md.)"""
    import json

    import yaml

    from drake_imp.results.metrics import case_metrics
    from drake_imp.sim.scenario import load_experiment
    from drake_imp.sim.simulate import run_case
    stops, on_time = {}, {}
    for case in ("spin", "torque_step", "into_limit"):
        with Emulator("franka-sim", cpu=0) as emu:
            p = _control(emu.host, case, tmp_path / case, 2.0, PLANTED, "--cpu", "1",
                         "--served-model", "--no-limit-guard")
            out, err = p.communicate(timeout=300)
        assert p.returncode == 1 and "Traceback" not in err, err
        m = json.loads((tmp_path / case / "metrics.json").read_text())
        stops[case] = m["stopped"]
        assert stops[case]["errors"], stops[case]        # a reflex, named, in one line
        # The loop met its cycle: p99 below 1 ms, every cycle answered, and the robot got
        # its commands (a late loop changes the motion: into_limit stopped 128 ms early
        # with p99 1.4 ms, 5 cycles skipped, in a CI run here; and 107 ms early with every
        # cycle answered but the robot's success rate down to 0.95, in another).
        on_time[case] = m["latency_p99_s"] < 1e-3 and \
            m["ticks"] >= round(stops[case]["t"] / 1e-3) + 1 and m["min_success_rate"] >= 0.99
    d = yaml.safe_load(PLANTED.read_text())
    d["robot"]["urdf"] = str(tmp_path / "spin" / "served.urdf")
    exp = load_experiment(text=yaml.safe_dump(d))
    for case, stop in stops.items():
        if not on_time[case]:
            continue
        rep = case_metrics(run_case(exp.cases[case], case))["reflex"]
        assert rep is not None and stop["errors"] == [rep["name"]], (case, stop, rep)
        print(f"{case}: {rep['name']} at {stop['t']:.3f} s on franka-sim, {rep['t']:.3f} s "
              f"in run")


@needs_emulator
@pytest.mark.serial
def test_the_served_model_can_be_the_controllers(tmp_path):
    """--served-model: the controller runs on the URDF the robot serves, written beside the
    log; the run is the scenario's otherwise."""
    with Emulator() as emu:
        p = _control(emu.host, "dob", tmp_path, 0.5, FR3, "--served-model")
        out, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    assert "disagrees" not in err
    assert (tmp_path / "served.urdf").read_text().startswith("<?xml")
    assert (tmp_path / "control.npz").exists()


@needs_emulator
def test_error_names_keep_libfrankas_spelling():
    """franky lowercases its Errors fields (tau_j_range_violation); the stop names the
    reflex as libfranka and `run` spell it."""
    from drake_imp.apps.franka_io import error_names
    text = ('libfranka: Move command aborted: motion aborted by reflex! '
            '["tau_J_range_violation", "joint_velocity_violation"] control_command_success')
    assert error_names(text) == ["tau_J_range_violation", "joint_velocity_violation"]
    assert error_names("no reflex_named_so here") == []


def test_late_answers_on_purpose_follow_their_pattern():
    """--late: stretches (MS:STRETCH/EVERY, from EVERY on) or a seeded fraction (MS@FRACTION);
    a bad spec is one line naming the form; only with --driver franka."""
    from drake_imp.apps.franka_io import LateAnswers
    rng = np.random.default_rng(0)
    s = LateAnswers.parse("1.2:0.2/2")
    assert (s.delay, s.stretch, s.every) == (1.2e-3, 0.2, 2.0)
    t = np.arange(0.0, 10.0, 1e-3)
    late = np.array([s.late_at(x, rng) for x in t])
    assert late.sum() == 4 * 200                       # 2.0-2.2, 4.0-4.2, 6.0-6.2, 8.0-8.2 s
    assert late[(t >= 2.0) & (t < 2.2 - 1e-9)].all() and not late[t < 2.0].any()
    f = LateAnswers.parse("1.5@0.05")
    drawn = np.array([f.late_at(x, rng) for x in t])
    assert abs(drawn.mean() - 0.05) < 0.01 and f.delay == 1.5e-3
    for bad in ("1.2", "x@0.1", "1.2@1.5", "200@0.1", "1:3/2"):
        with pytest.raises(ValueError, match="--late"):
            LateAnswers.parse(bad)
    p = subprocess.run(cli("control", FR3, "--driver", "franka", "--host", "127.3.2.1",
                           "--case", "proposed", "--late", "soon"), capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 2 and "expected MS:STRETCH/EVERY" in p.stderr
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
    p = subprocess.run(cli("control", FR3, "--lcm", "memq://", "--case", "proposed", "--late",
                           "1@0.1"), capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "--late: only with --driver franka" in p.stderr
