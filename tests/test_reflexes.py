"""The robot's reflexes in a run (robot.driver.reflexes: franka): libfranka's velocity
envelope by hand, three planted violations on the FR3 (a wrist spun past its speed limit, a
torque step, a wrist driven into its position limit) named, timed and braked, the shipped FR3
cases untouched, the run's line and metrics, the station's, and a tune that refuses a point
the robot would stop."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest
import yaml
from conftest import REPO

from drake_imp.results.metrics import case_metrics
from drake_imp.sim.scenario import load_experiment
from drake_imp.sim.simulate import run_case
from drake_imp.sim.systems.reflexes import first_reflex, franka_table, velocity_envelope
from drake_imp.studies.tune import judge

FR3 = REPO / "scenarios" / "fr3_circle.yaml"
LOWER = [-2.9007, -1.8361, -2.9007, -3.077, -2.8763, 0.4398, -3.0508]   # models/fr3/fr3.urdf
UPPER = [2.9007, 1.8361, 2.9007, -0.1169, 2.8763, 4.6216, 3.0508]
VELOCITY = [2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26]
EFFORT = [87.0] * 4 + [12.0] * 3


def test_the_fr3_envelope_is_libfrankas_formula():
    """upper_i(q) = max(0, min(v_max, max(0, -o + sqrt(2 a (q_max - q)))) - 1e-3), with
    libfranka's FR3 offsets and decelerations, written out here for joints 4 and 7; a Panda
    (other velocity limits) keeps its URDF's constant limits."""
    table = franka_table(LOWER, UPPER, VELOCITY, EFFORT)
    q = np.array([0.0, 0.0, 0.0, -0.15, 0.0, 1.5, 3.0])
    lo, hi = velocity_envelope(table, q)
    assert hi[3] == pytest.approx(max(0.0, -0.3 + math.sqrt(2 * 4.0 * (-0.1169 + 0.15))) - 1e-3)
    assert hi[6] == pytest.approx(max(0.0, -0.35 + math.sqrt(2 * 17.0 * 0.0508)) - 1e-3)
    assert lo[6] == pytest.approx(-5.26 + 1e-3)             # far from the lower limit
    assert hi[0] == pytest.approx(2.62 - 1e-3)
    at_limit = q.copy()
    at_limit[6] = 3.0508
    assert velocity_envelope(table, at_limit)[1][6] == 0.0
    panda = franka_table(LOWER, UPPER, [2.175] * 4 + [2.61] * 3, EFFORT)
    assert np.allclose(velocity_envelope(panda, q)[1], [2.175] * 4 + [2.61] * 3)


def test_the_checks_run_in_libfrankas_order_and_name_the_joint():
    table = franka_table(LOWER, UPPER, VELOCITY, EFFORT)
    q = np.array([0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0])
    v, tau = np.zeros(7), np.zeros(7)
    assert first_reflex(table, q, v, tau, tau, 1e-3) is None
    big = tau.copy()
    big[5] = 12.5                                   # range first (also a 12,500 N m/s step)
    r = first_reflex(table, q, v, big, tau, 1e-3)
    assert (r.name, r.joint, r.limit) == ("tau_J_range_violation", 5, 12.0)
    step = tau.copy()
    step[1] = 1.01                                  # 1010 N m/s
    r = first_reflex(table, q, v, step, tau, 1e-3)
    assert (r.name, r.joint, r.limit) == ("controller_torque_discontinuity", 1, 1000.0)
    assert first_reflex(table, q, v, step * (1000 / 1010), tau, 1e-3) is None   # the limiter's
    fast = v.copy()
    fast[4] = -5.26 + 1e-3 - 0.1 - 1e-6             # beyond the envelope by the 0.1 margin
    r = first_reflex(table, q, fast, tau, tau, 1e-3)
    assert (r.name, r.joint) == ("joint_velocity_violation", 4)
    assert r.limit == pytest.approx(-5.26 + 1e-3)
    out = q.copy()
    out[3] = -0.1                                   # past joint 4's upper limit, at rest
    r = first_reflex(table, out, v, tau, tau, 1e-3)
    assert (r.name, r.joint) == ("joint_position_limits_violation", 3)


def planted(change, case="impedance", duration=1.0, reflexes="franka"):
    """fr3_circle's ``case`` alone, changed by ``change(data)``, with the robot's reflexes."""
    d = planted_data(change, case, duration, reflexes)
    return load_experiment(text=yaml.safe_dump(d)).cases[case]


def planted_data(change, case, duration, reflexes):
    d = yaml.safe_load(FR3.read_text())
    d["duration"] = duration
    d["robot"]["driver"]["reflexes"] = reflexes
    d["controller"]["limits"] = None            # unguarded (the guard: tests/test_limits.py)
    change(d)
    d["cases"] = {case: d["cases"][case]}
    d["baseline"] = case
    if d["controller"].get("nullspace", {}) is None:
        d["cases"][case].get("controller", {}).pop("nullspace", None)
    d["robot"]["urdf"] = str(REPO / d["robot"]["urdf"])
    return d


def spin(d):
    """A 3-D task without a posture and 2 N m on joint 7: the wrist spins up."""
    d["controller"]["task_axes"] = ["x", "y", "z"]
    d["controller"]["nullspace"] = None
    d["disturbance"] = {"type": "step", "value": [0, 0, 0, 0, 0, 0, 2.0], "start": 0.2}


def torque_step(d):
    """A 30 N m step on joint 2 that the joint DOB answers within ms, no driver limiter."""
    d["robot"]["driver"] = {"reflexes": d["robot"]["driver"]["reflexes"]}
    d["controller"]["driver_model"] = None
    d["disturbance"] = {"type": "step", "value": [0, 30.0, 0, 0, 0, 0, 0], "start": 0.3}


def wrist_into_limit(d):
    """A posture that pulls joint 7 to 3.6 rad, past its 3.0508 limit (3-D task)."""
    d["controller"]["task_axes"] = ["x", "y", "z"]
    d["controller"]["nullspace"] = {"natural_frequency": 4.0, "damping_ratio": 1.0,
                                    "posture": [0.0, 0.0, 0.0, -1.5708, 0.0, 1.5708, 3.6]}


@pytest.mark.parametrize("change, case, duration, name, joint, window", [
    (spin, "impedance", 1.2, "joint_velocity_violation", "joint7", (0.4, 0.8)),
    (torque_step, "proposed", 0.8, "controller_torque_discontinuity", "joint2", (0.3, 0.31)),
    (wrist_into_limit, "impedance", 1.8, "joint_velocity_violation", "joint7", (1.0, 1.5)),
], ids=["wrist_spin", "torque_step", "wrist_into_limit"])
def test_a_planted_violation_is_stopped_named_and_braked(change, case, duration, name, joint,
                                                          window):
    """The reflex the robot would raise, on the joint that raised it, in the expected window;
    the value beyond the limit; after it the torque is the brakes' (the arm comes to rest
    within 0.4 s) while without reflexes the same run carries on past it."""
    s = planted(change, case, duration)
    r = run_case(s, case)
    rep = case_metrics(r)["reflex"]
    assert rep is not None and (rep["name"], rep["joint"]) == (name, joint), rep
    assert window[0] <= rep["t"] <= window[1], rep
    assert abs(rep["value"]) > abs(rep["limit"])
    k = rep["tick"]
    after = r.t > rep["t"] + 0.4
    if after.any():
        assert np.abs(r["v"][after]).max() < 0.05
    free = run_case(planted(change, case, duration, reflexes=None), case)
    assert "reflex" not in free
    if name == "joint_velocity_violation" and change is spin:
        assert np.abs(free["v"][:, 6]).max() > 5.26            # it would have spun on
    assert np.array_equal(free["q"][:k], r["q"][:k])           # the same run until then


@pytest.mark.slow
def test_the_shipped_fr3_cases_raise_no_reflex():
    exp = load_experiment(FR3, duration=2.0)
    for case, s in exp.cases.items():
        s.robot.driver.reflexes = "franka"
        rep = case_metrics(run_case(s, case))["reflex"]
        assert rep is None, (case, rep)


def test_run_says_it_in_one_line_and_metrics_json_has_it(tmp_path):
    s = planted_data(spin, "impedance", 0.8, ["joint_velocity_violation"])
    f = tmp_path / "spin.yaml"
    f.write_text(yaml.safe_dump(s))
    p = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "run", str(f), "--out",
                        str(tmp_path / "out")], capture_output=True, text=True,
                       cwd=REPO, timeout=300)
    assert p.returncode == 0, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if "the robot stopped the motion" in ln]
    assert len(lines) == 1 and "joint_velocity_violation" in lines[0] and "joint7" in lines[0]
    rep = json.loads((tmp_path / "out" / "metrics.json").read_text())["impedance"]["reflex"]
    assert rep["name"] == "joint_velocity_violation" and rep["joint"] == "joint7"


def test_a_tune_point_the_robot_stops_is_infeasible():
    row = {"point": 3, "status": "ok", "max_dev_m": 1e-4, "peak_torque_rate_Nm_per_s": 10.0,
           "reflex": json.dumps({"name": "joint_velocity_violation", "t": 0.27,
                                 "joint": "joint5"})}
    c = judge(row, None, None)
    assert not c.feasible and "joint_velocity_violation" in c.why and "joint5" in c.why
    row["reflex"] = ""
    assert judge(row, None, None).feasible


def test_the_station_stops_the_motion_and_says_so():
    """The station (the plant side of `drake-imp station`) with the torque step, answered by
    the controller in lockstep: the reflex is said once and recorded as run records it."""
    from drake_imp.apps.robot_io import lockstep_in_process
    s = planted(torque_step, "proposed", 0.4)
    said = []
    control, station = lockstep_in_process(s, "panda", station_say=said.append)
    rep = station.meta["reflex"]
    assert (rep["name"], rep["joint"]) == ("controller_torque_discontinuity", "joint2"), said
    assert rep["tick"] == case_metrics(run_case(s, "proposed"))["reflex"]["tick"]
    assert sum("the robot stopped the motion" in m for m in said) == 1


@pytest.mark.slow
def test_tune_of_the_fr3_refuses_what_a_franka_refuses(tmp_path):
    """fr3_circle (the robot's reflexes on, so a Franka): a candidate whose DOB / ISMC do not
    model the command path is infeasible, as `control --driver franka` refuses it (without
    that rule the tuner chose one, DOB 1 ms and no driver model, that the robot loop then
    refused to run); so is one whose command the controller does not limit itself (the
    tuner's next choice, which franka-sim stopped in 2 of 3 runs). The grid offers neither
    driver model form that a Franka refuses."""
    import csv

    from drake_imp.studies.tune import default_search
    out = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "tune", str(FR3),
                          "--case", "proposed", "--duration", "0.5", "--workers", "1",
                          "--out", str(tmp_path / "t"), "--quiet", "--param",
                          "controller.driver_model=[null, {mirror: true, limit_command: false},"
                          " {mirror: true, limit_command: true}]"],
                         capture_output=True, text=True, cwd=REPO, timeout=600)
    assert out.returncode == 0, out.stderr
    rows = list(csv.DictReader((tmp_path / "t" / "candidates.csv").open()))
    assert len(rows) == 3
    null = next(r for r in rows if r["controller.driver_model"] == "null")
    assert null["feasible"] == "0" and "a Franka refuses it" in null["why"]
    free = next(r for r in rows if "false" in r["controller.driver_model"])
    assert free["feasible"] == "0" and "limit_command" in free["why"], free
    chosen = next(r for r in rows if r["chosen"] == "1")
    assert "true" in chosen["controller.driver_model"], chosen
    options = default_search(load_experiment(FR3).cases["proposed"])["controller.driver_model"]
    assert options == [None, {"mirror": True, "limit_command": True}]


PLANTED = REPO / "scenarios" / "fr3_reflexes.yaml"


@pytest.mark.slow
def test_a_command_fault_is_the_torque_the_robot_receives():
    """fr3_reflexes' torque step: 10 N m more on joint 1 from t = 0.5 s, the step limit off.
    libfranka's first-order low-pass (gain a = 2 pi f T / (2 pi f T + 1) at f = 100 Hz)
    passes a x 10 N m in the cycle after the command delay, so the robot stops at tick
    500 + 1 with a rate of 10 a / T (3,859 N m/s; the controller's own change adds < 1 %).
    The station, answered in lockstep by the control (which adds the same fault to what it
    sends), stops at the same tick."""
    from drake_imp.apps.robot_io import lockstep_in_process
    s = load_experiment(PLANTED, duration=0.6).cases["torque_step"]
    r = run_case(s, "torque_step")
    rep = case_metrics(r)["reflex"]
    a = 2 * math.pi * 100.0 * 1e-3 / (2 * math.pi * 100.0 * 1e-3 + 1)
    assert (rep["name"], rep["joint"], rep["tick"]) == (
        "controller_torque_discontinuity", "joint1", 501), rep
    assert rep["value"] == pytest.approx(10.0 * a / 1e-3, rel=0.01)
    # Without the fault the same case holds (the rate never above 120 N m/s).
    s.command_fault = None
    assert case_metrics(run_case(s, "torque_step"))["reflex"] is None
    s = load_experiment(PLANTED, duration=0.6).cases["torque_step"]
    s.controller.robot_compensates_gravity = True
    control, station = lockstep_in_process(s, "panda")
    assert station.meta["reflex"]["tick"] == 501
    k = int(np.searchsorted(control.t, 0.5 - 1e-9))
    jump = control["tau"][k, 0] - control["tau"][k - 1, 0]
    assert jump == pytest.approx(10.0, abs=0.1)        # the fault is in what was sent


@pytest.mark.parametrize("value, key", [
    ("{type: wrench, force: [1.0, 0.0, 0.0]}", "command_fault.type"),
    ("{type: step, value: [1.0, 2.0]}", "command_fault.value"),
    ("[{type: step, value: 1.0}, {type: step, value: {joint9: 1.0}}]",
     "command_fault[1].value.joint9"),
])
def test_a_bad_command_fault_is_refused_naming_its_key(value, key):
    from drake_imp.sim.scenario import ScenarioError
    text = PLANTED.read_text().replace("models/fr3", str(REPO / "models/fr3"))
    text = text.split("baseline:")[0] + f"command_fault: {value}\n"
    with pytest.raises(ScenarioError, match=key.replace("[", r"\[").replace("]", r"\]")):
        load_experiment(text=text)


@pytest.mark.slow
def test_each_planted_case_raises_the_reflex_it_plants():
    """fr3_reflexes: the hold raises none; each planted case its own reflex, on its joint,
    after the fault starts (what test_franka compares with franka-sim's)."""
    exp = load_experiment(PLANTED, duration=1.5)
    expected = {"hold": None, "spin": ("joint_velocity_violation", "joint7"),
                "torque_step": ("controller_torque_discontinuity", "joint1"),
                "into_limit": ("joint_velocity_violation", "joint7")}
    assert set(exp.cases) == set(expected)
    for case, s in exp.cases.items():
        rep = case_metrics(run_case(s, case))["reflex"]
        got = None if rep is None else (rep["name"], rep["joint"])
        assert got == expected[case], (case, rep)
        if rep is not None:
            assert rep["t"] > 0.5


def _into_limit(text: str, duration: float = 1.3):
    s = load_experiment(text=text, duration=duration).cases["into_limit"]
    return case_metrics(run_case(s, "into_limit"))["reflex"]


@pytest.mark.slow
def test_robot_joint_limits_are_the_limits_of_a_urdf_that_has_them(tmp_path):
    """robot.joint_limits: joint 7 at +-3.0196 rad (franka-sim serves the FR3's newer
    limits) gives the reflex a URDF with those limits written in gives: the same tick and
    value; the URDF's own 3.0508 a later one. The model's limits, which the load check reads,
    are the override's."""
    from drake_imp.sim.robot import shared_model_plant
    from drake_imp.sim.schema import robot_description
    urdf = (REPO / "models/fr3/fr3.urdf").read_text()
    old = 'lower="-3.0508" upper="3.0508"'
    assert urdf.count(old) == 1
    edited = tmp_path / "fr3.urdf"
    edited.write_text(urdf.replace(old, 'lower="-3.0196" upper="3.0196"'))
    base = PLANTED.read_text().replace("models/fr3/fr3.urdf", str(REPO / "models/fr3/fr3.urdf"))
    by_urdf = _into_limit(base.replace(str(REPO / "models/fr3/fr3.urdf"), str(edited)))
    override = base.replace("  rotor_inertia:", "  joint_limits: {joint7: {lower: -3.0196, "
                            "upper: 3.0196}}\n  rotor_inertia:")
    by_key = _into_limit(override)
    assert by_key["tick"] == by_urdf["tick"] and by_key["value"] == pytest.approx(
        by_urdf["value"], abs=1e-12), (by_key, by_urdf)
    assert _into_limit(base)["tick"] > by_key["tick"] + 20          # 3.0508: later
    s = load_experiment(text=override).cases["hold"]
    model = shared_model_plant(robot_description(s.robot))
    assert model.GetPositionUpperLimits()[6] == 3.0196


@pytest.mark.parametrize("limits, key, message", [
    ("{joint9: {upper: 1.0}}", "robot.joint_limits.joint9", "no moving joint named"),
    ("{joint7: {lower: 1.0, upper: 0.5}}", "robot.joint_limits.joint7", "must be below"),
    ("{joint7: {upper: 0.5}}", "robot.initial_positions", "outside its position limits"),
    ("{joint7: {velocity: -1.0}}", "robot.joint_limits.joint7.velocity", ""),
])
def test_bad_joint_limits_are_one_line_naming_the_key(limits, key, message):
    from drake_imp.sim.scenario import ScenarioError
    text = PLANTED.read_text().replace("models/fr3", str(REPO / "models/fr3")).replace(
        "  rotor_inertia:", f"  joint_limits: {limits}\n  rotor_inertia:")
    with pytest.raises(ScenarioError, match=key) as e:
        load_experiment(text=text)
    assert message in str(e.value) and "\n" not in str(e.value)
