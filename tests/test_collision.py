"""The collision monitor (controller.collision): a momentum observer's external-torque
estimate, the fast part that tells a collision from a disturbance, and the reactions.

Physics first: on a known injected disturbance the observer's estimate is that disturbance
through its own first-order lag (computed here in numpy); the stop reaction's torque is
gravity compensation and damping from a separately parsed plant; the release follows the
logged residual exactly. The scenario criteria compare with cases run in the same test
(plain impedance's force), not with stored numbers."""
import copy
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO

from drake_imp.results.metrics import case_metrics, collision_metrics
from drake_imp.sim.scenario import load_experiment
from drake_imp.sim.schema import CollisionConfig
from drake_imp.sim.simulate import run_case

ELBOW = REPO / "scenarios" / "elbow_bump.yaml"
PAPER = REPO / "scenarios" / "paper_fig2_3.yaml"
PANDA_ELBOW = REPO / "scenarios" / "panda_elbow_box.yaml"
T = 0.001


@pytest.fixture(scope="module")
def elbow():
    """The elbow_bump cases the criteria need, run once: {case: (Result, metrics)}."""
    exp = load_experiment(ELBOW)
    out = {}
    for case in ("impedance", "proposed_joint_dob", "monitor_yield", "monitor_compliant",
                 "monitor_stop", "disturbed_monitor", "disturbed_free"):
        r = run_case(exp.cases[case], case)
        out[case] = (r, case_metrics(r))
    return out


def test_observer_estimate_is_the_injected_disturbance_through_its_lag():
    """The paper's arm under 500 sin t (no contact): r_k follows y_k = y_(k-1) + a (d - y),
    a = 1 - exp(-K_o T), of the injected torque d, on every joint."""
    exp = load_experiment(PAPER, duration=1.0)
    s = copy.deepcopy(exp.cases["proposed_bl"])
    s.controller.collision = CollisionConfig(thresholds=[1e9], reaction="none")
    r = run_case(s, "proposed_bl")
    d = r["tau_dist"]
    a = 1.0 - math.exp(-s.controller.collision.observer_gain * T)
    # Logged at t_k (before that tick's update, as Drake publishes): the estimate of the
    # update at t_(k-1), whose step saw the torque held over [t_(k-2), t_(k-1)].
    # The first estimate is seated on the first step's torque (no lag from 0).
    y = np.zeros_like(d)
    y[2] = d[0]
    for k in range(3, len(d)):
        y[k] = y[k - 1] + a * (d[k - 2] - y[k - 1])
    err = np.abs(r["tau_ext_hat"] - y)
    assert np.abs(d).max() > 400.0
    assert err.max() < 1e-6 * 500.0, err.max()
    # The fast part is the high-passed sine: ~ w tau_b of 500 N m (10 N m), never 30.
    assert 5.0 < np.abs(r["collision_residual"]).max() < 15.0


def test_a_passive_monitor_changes_nothing(elbow):
    """reaction none on a case with a detection: the trajectory is bitwise the same as
    without the monitor (same machine, same session), and the joint-DOB case still presses
    with over a kN (the issue's 1,965 / 930 N)."""
    exp = load_experiment(ELBOW)
    s = copy.deepcopy(exp.cases["proposed_joint_dob"])
    s.controller.collision = CollisionConfig(thresholds=[30.0], reaction="none")
    watched = run_case(s, "watched")
    plain, m = elbow["proposed_joint_dob"]
    assert collision_metrics(watched)["detections"] >= 1
    for key in ("q", "v", "tau"):
        assert np.array_equal(watched[key], plain[key]), key
    assert m["max_force_post_N"] == pytest.approx(1965, rel=0.02)
    assert m["mean_force_post_N"] == pytest.approx(930, rel=0.02)


def test_yield_nullspace_meets_the_elbow_criteria(elbow):
    imp = elbow["impedance"][1]
    r, m = elbow["monitor_yield"]
    c = collision_metrics(r)
    assert c["first_contact_s"] is not None and c["collision_time_s"] is not None
    assert 0.0 <= c["detection_delay_s"] <= 0.010
    assert m["mean_force_after_detection_post_N"] <= 1.2 * imp["mean_force_post_N"]
    assert m["max_force_post_N"] <= 1.2 * imp["max_force_post_N"]
    assert m["max_error_m"] <= 0.005
    # Isolation: the post is on link 6, so joints 7 and 8 carry none of its torque.
    assert c["collision_joints"] and not {"joint7", "joint8"} & set(c["collision_joints"])
    # The joint DOB faded out, and the posture stiffness halved, on the joints that carry the
    # contact (joints 1-6: the post is on link 6); joints 7 and 8 keep theirs.
    k = int(np.argmax(r["collision"][:, 0] > 0.5))
    n = 8
    joints = r["collision_joints"][k + 50]
    assert joints[:6].sum() >= 4 and not joints[6:].any()
    gates, scales = r["reaction"][k + 50, 4:4 + n], r["reaction"][k + 50, 4 + n:]
    assert np.all(gates[joints > 0.5] < 0.01) and np.all(gates[joints < 0.5] == 1.0)
    assert np.allclose(scales[joints > 0.5], 0.5, atol=0.01)


def test_disturbed_and_heavier_model_same_monitor(elbow):
    """200 sin t at every joint and a 10 % heavier model: detected within 10 ms, nothing
    before the contact; without the post, no detection at all."""
    r, m = elbow["disturbed_monitor"]
    c = collision_metrics(r)
    first = c["first_contact_s"]
    assert 0.0 <= c["detection_delay_s"] <= 0.010
    assert not np.any(r["collision"][r.t < first, 0] > 0.5)
    assert collision_metrics(elbow["disturbed_free"][0])["detections"] == 0
    # It still presses far less than the same case without the monitor (the yield works).
    assert m["mean_force_after_detection_post_N"] < 0.25 * 1100


def test_release_follows_the_rule(elbow):
    """The first release comes exactly when max |e_i| / threshold_i has stayed below the
    fraction (0.02: the residual back at its pre-contact baseline) for the hold (0.2 s)."""
    r = elbow["monitor_yield"][0]
    flag = r["collision"][:, 0] > 0.5
    ratio = r["residual_ratio"][:, 0]
    down = np.flatnonzero(flag[:-1] & ~flag[1:]) + 1
    assert len(down) >= 1
    k = int(down[0])
    hold = int(round(0.2 / T))
    assert np.all(ratio[k - hold + 1:k + 1] < 0.02)
    assert ratio[k - hold] >= 0.02


@pytest.mark.slow
def test_the_yield_leaves_the_post_the_plain_impedances_force_until_the_contact_ends(elbow):
    """After a detection in the quiet cases the post feels at most the plain impedance's mean
    force + 20 %: on elbow_bump (link 6, the contact ends and the posture brings it back) and
    on link4_post (link 4, the task keeps it on the post: the release waits), where the
    earlier release (0.5 of the thresholds) let the joint DOB squeeze it again (> 20x). The
    same thresholds raise nothing on link4_post's disturbance without the post."""
    imp = elbow["impedance"][1]["mean_force_post_N"]
    assert elbow["monitor_yield"][1]["mean_force_after_detection_post_N"] <= 1.2 * imp
    exp = load_experiment(REPO / "scenarios" / "link4_post.yaml")
    m = {c: case_metrics(run_case(exp.cases[c], c)) for c in (
        "impedance", "monitor_yield", "monitor_yield_early_release", "disturbed_free")}
    imp = m["impedance"]["mean_force_post_N"]
    assert m["monitor_yield"]["detections"] == 1
    assert m["monitor_yield"]["mean_force_after_detection_post_N"] <= 1.2 * imp
    assert m["monitor_yield_early_release"]["mean_force_after_detection_post_N"] > 20 * imp
    assert m["disturbed_free"]["detections"] == 0


def test_compliant_freezes_the_robust_parts(elbow):
    """compliant: the DOB and ISMC fade out, the ISMC re-seated (s = 0) while reacting, the
    stiffness scaled to 0.3; the post feels at most 1.2x plain impedance's mean force."""
    r, m = elbow["monitor_compliant"]
    imp = elbow["impedance"][1]
    flag = r["collision"][:, 0] > 0.5
    k = int(np.argmax(flag))
    during = np.flatnonzero(flag)[np.flatnonzero(flag) > k + 60][:100]
    assert len(during) > 50
    # Re-seated at every tick: s2 restarts from 0, so what is logged at the next tick is one
    # step of the surface, s2[k+1] = e'[k+1] - e'[k] + T (K e[k] + B e'[k]), never an integral.
    e, de = r["x"] - r["xd"], r["xdot"] - r["xd_dot"]
    one_step = de[during] - de[during - 1] + T * (400.0 * e[during - 1] + 40.0 * de[during - 1])
    assert np.allclose(r["s"][during], one_step, atol=1e-9)
    assert np.all(r["reaction"][during, 0] < 0.01)          # gate
    assert np.allclose(r["reaction"][during, 1], 0.3, atol=0.01)
    assert m["mean_force_after_detection_post_N"] <= 1.2 * imp["mean_force_post_N"]


def test_stop_is_gravity_compensation_and_damping(elbow):
    """stop: from the detection on, tau = -tau_g(q) - Kd q' with tau_g from a separately
    parsed plant and Kd the null-space damping (20 N m s/rad); the arm comes to rest."""
    from drake_imp.sim.parts import load_robot
    r = elbow["monitor_stop"][0]
    exp = load_experiment(ELBOW)
    plant = load_robot(exp.cases["monitor_stop"])
    ctx = plant.CreateDefaultContext()
    k = int(np.argmax(r["collision"][:, 0] > 0.5))
    for j in (k + 1, k + 100, len(r.t) - 1):
        plant.SetPositions(ctx, r["q"][j])
        expected = -plant.CalcGravityGeneralizedForces(ctx) - 20.0 * r["v"][j]
        assert np.allclose(r["tau"][j], expected, atol=1e-9)
    assert np.abs(r["v"][-1]).max() < 0.05
    assert collision_metrics(r)["detections"] == 1          # a stop latches


@pytest.mark.parametrize("key, value, words", [
    ("thresholds", -5.0, "must be positive"),
    ("thresholds", ".nan", "finite"),
    ("reaction", "dodge", "yield_nullspace"),
    ("observer_gain", ".inf", "finite"),
    ("thresholds", "{joint1: 3.0}", "every joint"),
    ("stop_damping", "1.0e5", "unstable at this period"),
])
def test_bad_monitor_keys_are_one_line_and_exit_2(tmp_path, key, value, words):
    text = ELBOW.read_text().replace(
        "monitor_stop:      {controller: {nullspace: {dob_time_constant: 0.005}, collision: "
        "{thresholds: 30.0, reaction: stop}}}",
        f"monitor_stop:      {{controller: {{collision: {{thresholds: 30.0, {key}: {value}}}}}}}"
        if key != "thresholds" else
        f"monitor_stop:      {{controller: {{collision: {{thresholds: {value}}}}}}}")
    path = tmp_path / "bad.yaml"
    path.write_text(text.replace("models/", str(REPO / "models") + "/"))
    p = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "run", str(path), "--case",
                        "monitor_stop", "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "controller.collision" in lines[0], p.stderr
    assert words in lines[0], lines[0]
    assert "Traceback" not in p.stderr


def test_threshold_tool_proposes_what_holds(tmp_path):
    """inspect --collision-thresholds over the disturbance without the post: its proposal
    (2x the largest fast residual) gives no detection there, and still detects the post
    within 10 ms under the same disturbance."""
    p = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "inspect", str(ELBOW),
                        "--collision-thresholds", "--case", "disturbed_free", "--json",
                        "--quiet", "--duration", "1.5"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    proposal = json.loads(p.stdout)
    assert proposal["joints"][0] == "joint1" and len(proposal["thresholds"]) == 8
    assert np.allclose(proposal["thresholds"],
                       np.maximum(2.0 * np.asarray(proposal["peak"]), 1.0))
    exp = load_experiment(ELBOW, duration=1.5)
    for case, detections in (("disturbed_free", 0), ("disturbed_monitor", None)):
        s = copy.deepcopy(exp.cases[case])
        s.controller.collision = CollisionConfig(thresholds=proposal["thresholds"])
        c = collision_metrics(run_case(s, case))
        if detections == 0:
            assert c["detections"] == 0
        else:
            assert 0.0 <= c["detection_delay_s"] <= 0.010


def test_run_writes_the_collision_metrics_and_figure(tmp_path):
    p = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "run", str(ELBOW), "--case",
                        "monitor_stop", "--out", str(tmp_path), "--duration", "1.0"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())["monitor_stop"]
    for key in ("collision_time_s", "first_contact_s", "detection_delay_s", "detections",
                "collision_joints", "mean_force_after_detection_post_N",
                "max_force_after_detection_post_N"):
        assert key in m, key
    assert (tmp_path / "collision.png").stat().st_size > 10_000
    data = np.load(tmp_path / "monitor_stop.npz")
    assert {"collision", "collision_residual", "tau_ext_hat", "reaction"} <= set(data)
    notes = [ln for ln in p.stderr.splitlines() if "collision detected" in ln]
    assert len(notes) == 1 and "the arm stopped" in notes[0]


def test_panda_elbow_meets_a_box():
    """The Panda's elbow meets a box under joint disturbances: detected (within 10 ms), and
    the box feels at most 1.2x plain impedance's mean force after the detection."""
    exp = load_experiment(PANDA_ELBOW)
    imp = case_metrics(run_case(exp.cases["impedance"], "impedance"))
    r = run_case(exp.cases["monitor_yield"], "monitor_yield")
    m = case_metrics(r)
    assert 0.0 <= m["detection_delay_s"] <= 0.010
    assert m["mean_force_after_detection_box_N"] <= 1.2 * imp["mean_force_box_N"]
    assert m["max_error_m"] < 0.005


def test_control_over_lcm_logs_and_stops_on_a_collision():
    """The robot loop (lockstep over memq://): the detection is logged at the tick `run`
    detects it; with stop_on_collision it is a watchdog stop."""
    from drake_imp.apps.robot_io import RobotStopped, lockstep_in_process
    exp = load_experiment(PANDA_ELBOW, duration=0.9)
    s = copy.deepcopy(exp.cases["monitor_yield"])
    s.controller.robot_compensates_gravity = True
    control, _ = lockstep_in_process(s, "panda")
    events = control.meta["collisions"]
    assert len(events) == 1 and events[0]["reaction"] == "yield_nullspace"
    simulated = collision_metrics(run_case(s, "monitor_yield"))
    assert events[0]["t"] == pytest.approx(simulated["collision_time_s"], abs=1.5 * T)
    with pytest.raises(RobotStopped, match="stop-on-collision"):
        lockstep_in_process(s, "panda", stop_on_collision=True)


#: (scenario, the disturbance case the tool proposes from, the cases checked). The paper's
#: experiment takes elbow_bump's settings (30 N m) instead of the tool's.
FALSE_ALARMS = [
    ("paper_fig2_3", None, ("nominal", "impedance", "ismc", "dob", "proposed",
                            "proposed_bl")),
    ("panda_circle", "proposed", ("proposed", "proposed_heavy")),
    ("model_error", "proposed", ("impedance", "proposed")),
    ("panda_friction_payload", "proposed", ("dob", "proposed")),
    ("contact_wall", "proposed_aware_dist", ("proposed_aware_dist", "dob_aware_dist",
                                            "proposed_naive_dist")),
    ("panda_table", "proposed_aware_dist", ("proposed_aware_dist", "proposed_naive_dist")),
]


@pytest.mark.slow
def test_no_false_detections():
    """The monitor on: zero detections over the 40 s paper experiment (every case, elbow_bump's
    30 N m) and over the other scenarios with what the threshold tool proposes from their own
    disturbance case; the hand contact of contact_wall and panda_table is measured by the F/T
    sensor, so it is no collision. Two processes (the machine's two cores)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from drake_imp.studies.thresholds import count_detections, propose_for_file
    path = {name: str(REPO / "scenarios" / f"{name}.yaml") for name, _, _ in FALSE_ALARMS}
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        # The tool's proposals and the paper's runs (fixed thresholds) first, side by side.
        proposals = {name: pool.submit(propose_for_file, path[name], [source])
                     for name, source, _ in FALSE_ALARMS if source is not None}
        futures = {(name, case): pool.submit(count_detections, path[name], case, [30.0])
                   for name, source, cases in FALSE_ALARMS if source is None
                   for case in cases}
        for name, source, cases in FALSE_ALARMS:
            if source is not None:
                thresholds = proposals[name].result()
                futures.update({(name, case): pool.submit(count_detections, path[name], case,
                                                          thresholds) for case in cases})
        results = {key: f.result() for key, f in futures.items()}
    alarms = {k: v for k, v in results.items() if v["detections"]}
    assert not alarms, alarms
    ratios = {f"{n}/{c}": round(v["max_ratio"], 3) for (n, c), v in results.items()}
    print(ratios)
    assert max(v["max_ratio"] for v in results.values()) < 1.0


def test_stop_on_collision_needs_a_monitor(tmp_path):
    p = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "control", str(PANDA_ELBOW),
                        "--case", "impedance", "--stop-on-collision", "--lcm", "memq://",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "no collision monitor" in p.stderr, p.stderr


def test_momentum_residual_is_exact_on_a_point_mass():
    """One prismatic joint, mass 2 kg (A = 2, h = 0), stepped as the discrete plant steps:
    v_k = v_(k-1) + T (tau + f) / m. The raw residual (a_o = 1) is f exactly; the filtered
    one approaches it as 1 - (1 - a_o)^k."""
    from drake_imp.control.blocks.collision import first_order_coefficient, momentum_residual
    m, f, tau = 2.0, 7.0, np.array([3.0])
    A = np.array([[m]])
    v_prev = np.array([0.1])
    v = v_prev + T * (tau + f) / m
    raw = momentum_residual(np.zeros(1), A, v_prev, -tau, v, T, 1.0)
    assert raw[0] == pytest.approx(f, rel=1e-12)
    a = 1.0 - math.exp(-500.0 * T)
    r = np.zeros(1)
    for k in range(1, 11):
        r = momentum_residual(r, A, v_prev, -tau, v, T, a)
        assert r[0] == pytest.approx(f * (1.0 - (1.0 - a) ** k), rel=1e-12)
    # What the F/T sensor explains is not external: J^T F = f leaves nothing.
    assert momentum_residual(np.zeros(1), A, v_prev, -tau, v, T, 1.0,
                             sensed=np.array([f]))[0] == pytest.approx(0.0, abs=1e-12)
    assert first_order_coefficient(T, 0.02) == pytest.approx(1.0 - math.exp(-0.05))


def test_reaction_values_gate_only_what_each_reaction_names():
    from drake_imp.control.blocks.collision import reaction_values
    joints = np.array([1.0, 1.0, 0.0])
    y = reaction_values("yield_nullspace", 1.0, True, joints, 0.5, 0.3)
    assert list(y[:4]) == [1.0, 1.0, 0.0, 0.0]              # task DOB / ISMC untouched
    assert list(y[4:7]) == [0.0, 0.0, 1.0] and list(y[7:]) == [0.5, 0.5, 1.0]
    c = reaction_values("compliant", 1.0, True, joints, 0.5, 0.3)
    assert np.allclose(c[:4], [0.0, 0.3, 0.0, 1.0]) and not c[4:7].any() and c[7:].all()
    s = reaction_values("stop", 1.0, True, joints, 0.5, 0.3)
    assert s[2] == 1.0 and s[3] == 1.0
    normal = reaction_values("yield_nullspace", 0.0, False, np.zeros(3), 0.5, 0.3)
    assert np.array_equal(normal, np.concatenate([[1, 1, 0, 0], np.ones(6)]))


def test_thresholds_per_joint_mapping_is_read_in_velocity_order():
    """{joint: value} (the tool's snippet) is resolved against the robot, in velocity order."""
    from drake_imp.studies.thresholds import ThresholdProposal
    names = [f"joint{i}" for i in range(1, 9)]
    values = [float(10 + i) for i in range(8)]
    snippet = ThresholdProposal(names, values, values, 2.0, 1.0, ["x"]).yaml()
    text = ELBOW.read_text().replace("models/", str(REPO / "models") + "/")
    override = "\n".join("    " + line for line in snippet.splitlines())
    text = text.replace("  monitor_stop:      {controller:", "  mapped:\n" + override +
                        "\n  monitor_stop:      {controller:")
    s = load_experiment(text=text, base_dir=REPO).cases["mapped"]
    assert s.controller.collision.thresholds == pytest.approx(values, rel=1e-2)


def test_monitor_step_detects_a_step_and_releases_after_the_hold():
    """The monitor's tick as a pure function on one joint (A = 1, h = 0, raw residual):
    a slow ramp is absorbed by the baseline; a 50 N m step is detected at once; removed, the
    release comes exactly `hold` after the residual fell below the fraction; a latch
    (release None) never releases."""
    from drake_imp.control.blocks.collision import MonitorParams, monitor_step
    th = np.array([10.0])

    def run(release, ext):
        p = MonitorParams(th, 1.0 / th, T, 1.0, 1.0 - math.exp(-T / 0.02), release, 0.05)
        x = np.concatenate([np.zeros(7), [0.0, 0.0, -1.0, 0.0, 0.0, 0.0]])
        v, flags = np.zeros(1), []
        for k, f in enumerate(ext):
            x = monitor_step(x, p, v, np.eye(1), np.zeros(1), np.zeros(1), None, k * T)
            v = v + T * f          # the plant: v' = tau + f with tau = 0
            flags.append(x[7])
        return np.array(flags)

    ramp = np.linspace(0.0, 30.0, 1000)                # 30 N m over 1 s: a disturbance
    assert not run(0.5, ramp).any()
    ext = np.concatenate([np.zeros(100), np.full(100, 50.0), np.zeros(200)])
    flags = run(0.5, ext)
    first = int(np.argmax(flags > 0.5))
    assert 100 <= first <= 103                          # the raw residual shows the step
    down = first + int(np.argmax(flags[first:] < 0.5))
    assert 200 + 50 <= down <= 200 + 50 + 5             # below 0.5 from ~tick 201, hold 50
    assert run(None, ext)[300:].all()                   # latched
