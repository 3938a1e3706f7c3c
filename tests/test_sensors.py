"""s(0) = 0 behind the driver's sensors (robot.driver: encoders, noise, a differentiated
velocity, a measurement delay).

Drake runs every initialization event on the context as it was before any of them, so the
ISMC seating z(0) = -e_z(0) and the DOBs seating their velocity memory read the sensors'
output while the sensors' own state is still its default. The sensors must then already
say what they will say at t = 0: the robot at rest where it is (a differentiated velocity
used to read |q0| / T there, a measurement delay q = 0)."""
import numpy as np
import pytest
import yaml
from conftest import REPO
from pydrake.systems.analysis import Simulator
from sensor_table import SENSORS, with_sensors

from drake_imp.sim.robot import example_robot_data_root
from drake_imp.sim.scenario import load_experiment
from drake_imp.sim.simulate import run_case, run_study_case
from drake_imp.sim.systems.driver import DriverSensors, quantize

T = 0.001
needs_erd = pytest.mark.skipif(example_robot_data_root() is None,
                               reason="needs example-robot-data")


# --------------------------------------------------------------------------- one system
@pytest.mark.parametrize("kw", [
    dict(delay=2, encoder_resolution=1e-3, differentiate_hz=100.0),
    dict(delay=1, position_noise=[1e-4], velocity_noise=[1e-2], seed=3),
    dict(delay=0, differentiate_hz=100.0),
], ids=["delay2_encoders_differentiate", "delay1_noise", "differentiate"])
def test_the_sensors_say_before_initialization_what_they_say_at_t0(kw):
    """The output read before the initialization event equals the one after it, bitwise,
    and is the robot at rest where it is: q quantized, v_m = 0 when differentiated."""
    n = 3
    q0 = np.array([-2.7488, 0.7854, 1.5])
    v0 = np.array([0.3, -0.2, 0.1])
    sensors = DriverSensors(n, T, **kw)
    sim = Simulator(sensors)
    ctx = sim.get_mutable_context()
    sensors.get_input_port().FixValue(ctx, np.concatenate([q0, v0]))
    before = sensors.get_output_port().Eval(ctx).copy()
    sim.Initialize()
    after = sensors.get_output_port().Eval(ctx).copy()
    assert np.array_equal(before, after)
    if "differentiate_hz" in kw:
        assert np.array_equal(before[:n], quantize(q0, kw.get("encoder_resolution")))
        assert np.all(before[n:] == 0.0)
    else:
        assert np.abs(before[:n] - q0).max() < 1e-3 and np.abs(before[n:] - v0).max() < 0.1


# --------------------------------------------------------------------------- the closed loop
ARMS = ["paper_driver", pytest.param("panda_circle_franka", marks=needs_erd)]


@pytest.mark.parametrize("arm", ARMS)
@pytest.mark.parametrize("sensor", list(SENSORS))
def test_s0_is_zero_behind_every_sensor_option(arm, sensor):
    """s(0) = 0 to 1e-9 for the driver-aware proposed case, both forms of the controller
    (the blocks and the fused form); without noise the DOB's estimate starts at zero too
    (with it, at the noise's level: the DOB seats its memory on J(q0) v0 of the model)."""
    exp = with_sensors(arm, SENSORS[sensor], 0.01, cases=["nominal", "proposed_aware"])
    s = exp.cases["proposed_aware"]
    for implementation in ("fast", "fused"):
        r = run_case(s, "proposed_aware", implementation=implementation)
        assert np.abs(r["s"][0]).max() <= 1e-9, (implementation, r["s"][0])
        if "noise" not in sensor and sensor != "all":
            assert np.abs(r["d_hat"][0]).max() <= 1e-9, (implementation, r["d_hat"][0])


def test_a_sensor_lag_the_posture_loop_cannot_take_is_refused_at_load():
    """The paper's arm behind one period and 100 Hz: a velocity differentiated through
    100 Hz, or one more period of measurement delay, makes its posture loop unstable (its
    lightest mode); the loader says so, naming the sensor and a setting that passes. The
    setting it proposes simulates stable (test_the_proposed_posture_gains_hold)."""
    for sensors, words in (({"velocity": {"differentiate": 100.0}},
                            "velocity differentiated through 100 Hz"),
                           ({"measurement_delay": 1}, "1-period measurement delay")):
        raw = yaml.safe_load((REPO / "scenarios" / "paper_driver.yaml").read_text())
        raw["robot"]["driver"].update(sensors)
        with pytest.raises(ValueError) as e:
            load_experiment(text=yaml.safe_dump(raw), base_dir=REPO / "scenarios")
        msg = str(e.value)
        assert "controller.nullspace" in msg and words in msg and "stable with" in msg, msg
        assert "\n" not in msg


@pytest.mark.slow
def test_the_proposed_posture_gains_hold_and_the_refused_ones_do_not():
    """The check against simulation: the nominal case (no DOB, no ISMC, no disturbance)
    behind one period, 100 Hz and a velocity differentiated through 100 Hz, 5 s. With the
    scenario's posture gains it is refused and simulates unstable (mean torque step per
    second, measured: 0.047, 0.0085, 0.0070, 0.029, then 337 N m in the fifth second, as the
    Lissajous carries the arm through its lightest posture); with the gains the loader
    proposes it settles (0.036 in the first second, 0.0048 in the fifth)."""
    def chatter(gains):
        raw = yaml.safe_load((REPO / "scenarios" / "paper_driver.yaml").read_text())
        raw["robot"]["driver"]["velocity"] = {"differentiate": 100.0}
        raw["controller"]["nullspace"].update(gains)
        raw["cases"] = {"nominal": raw["cases"]["nominal"]}
        exp = load_experiment(text=yaml.safe_dump(raw), base_dir=REPO / "scenarios",
                              duration=5.0, check_loop=False)
        r = run_study_case(exp.cases["nominal"], "nominal")
        steps = np.abs(np.diff(r["tau"], axis=0)).mean(axis=1)
        return steps[:1000].mean(), steps[-1000:].mean()
    first, last = chatter({})
    assert last > 20 * first
    first, last = chatter({"stiffness": 16.78, "damping": 8.192})
    assert last < first


@pytest.mark.slow
@pytest.mark.parametrize("arm", ARMS)
def test_the_proposed_case_holds_behind_every_sensor_option(arm):
    """Max deviation from the same-driver nominal (position axes), 2 s: the driver-aware
    proposed case within 2x of the driver-aware DOB alone, for every sensor option alone
    and together (measured over 3 s, Panda: DOB 0.40-0.44 mm, proposed 0.31-0.47 mm; paper
    arm: DOB 56 mm, proposed 0.69-1.85 mm; before the fix the proposed case sat at +-d_max:
    17.2 mm on the Panda with a differentiated velocity)."""
    for sensor, sensors in SENSORS.items():
        exp = with_sensors(arm, sensors, 2.0, cases=["nominal", "dob_aware", "proposed_aware"])
        r = {c: run_study_case(s, c) for c, s in exp.cases.items()}
        p = 3 if arm != "paper_driver" else 2
        dev = {c: np.abs(r[c]["x"][:, :p] - r["nominal"]["x"][:, :p]).max()
               for c in ("dob_aware", "proposed_aware")}
        assert np.abs(r["proposed_aware"]["s"][0]).max() <= 1e-9
        assert dev["proposed_aware"] <= 2 * dev["dob_aware"], (sensor, dev)
        if arm == "paper_driver":
            assert dev["proposed_aware"] <= 5e-3, (sensor, dev)


def _dob_behind(drv: dict, gravity=None, driver_model=None):
    from drake_imp.control.config import DriverModelConfig
    raw = yaml.safe_load((REPO / "scenarios" / "paper_driver.yaml").read_text())
    raw["robot"]["driver"].update(drv)
    if gravity is not None:
        raw["robot"]["gravity"] = gravity
    raw["controller"]["nullspace"] = None
    raw["baseline"] = "dob"
    raw["cases"] = {"dob": {"controller": {"ismc": None, "driver_model": {"mirror": True}},
                            "disturbance": None}}
    s = load_experiment(text=yaml.safe_dump(raw), base_dir=REPO / "scenarios",
                        duration=0.5).cases["dob"]
    if driver_model is not None:
        s.controller.driver_model = DriverModelConfig(**driver_model)
    return s, np.linalg.norm(run_case(s)["d_hat"], axis=1)


def test_a_driver_aware_dob_replays_the_measurement_delay_too():
    """No disturbance, an exact model, one period of command and one of measurement delay
    behind 100 Hz: a DOB told the driver with the measurement delay (mirror takes it) sees
    no phantom disturbance; one told only the command delay reads the lag as one. Without
    gravity a measurement delay is a command delay: the estimate is the same to round-off.
    With gravity the first d_m ticks show the robot at rest before t = 0 while the replica
    says no torque held it: a start transient (0.72 m/s^2 at 6 ms, measured), gone by 50 ms.
    After it (measured): aware 0.032, told the command delay only 0.53 m/s^2."""
    s, aware = _dob_behind(dict(command_delay=1, measurement_delay=1))
    assert s.controller.driver_model.replica_delay == 2
    _, partly = _dob_behind(dict(command_delay=1, measurement_delay=1),
                            driver_model=dict(command_delay=1, torque_filter_hz=100.0))
    after = slice(50, None)
    assert aware[after].max() < 0.05 and partly[after].max() > 10 * aware[after].max(), (
        aware[after].max(), partly[after].max())
    g0 = [0.0, 0.0, 0.0]
    _, split = _dob_behind(dict(command_delay=1, measurement_delay=1), gravity=g0)
    _, command = _dob_behind(dict(command_delay=2, measurement_delay=0), gravity=g0)
    assert split.max() < 0.05
    assert np.abs(split - command).max() <= 1e-9
