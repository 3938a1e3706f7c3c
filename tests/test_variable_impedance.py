"""Variable impedance (controller.impedance.schedule / gains_input / tank): the closed loop
against the time-varying error dynamics integrated independently, the ISMC following the
schedule (s = 0, no kick), the energy tank, bad gains."""
import numpy as np
import pytest
from conftest import REPO, gantry

from drake_imp.control.blocks.tank import storage, tank_step
from drake_imp.sim.robot import example_robot_data_root
from drake_imp.sim.scenario import ScenarioError, load_experiment
from drake_imp.sim.simulate import run_case

T = 0.001
GANTRY = gantry("""{stiffness: 100.0, damping: 4.0,
              schedule: {mean: [100.0, 60.0], amplitude: [40.0, 20.0], angular_frequency: 37.0,
                         time_constant: 0.01, damping_ratio: 0.2}}""")


# --------------------------------------------------------------------------- the math
def test_the_tank_pays_for_a_change_scales_what_it_cannot_and_refills():
    e, edot, B = np.array([0.1, 0.0]), np.array([0.0, 0.2]), np.array([2.0, 2.0])
    K0 = np.array([100.0, 100.0])
    # A stiffer K costs 1/2 e^T dK e = 0.5 * 0.01 * 50 = 0.25: paid in full from 1.0.
    K, added, nxt = tank_step(1.0, K0, K0 + 50.0, B, e, edot, T, 0.0, 2.0)
    assert np.allclose(K, K0 + 50.0) and added == pytest.approx(0.25)
    assert nxt == pytest.approx(1.0 - 0.25 + T * 2.0 * 0.04)       # refilled by T e'^T B e'
    # A change the tank cannot pay for is scaled to what it holds above min.
    K, added, nxt = tank_step(0.1, K0, K0 + 50.0, B, e, edot, T, 0.05, 2.0)
    assert added == pytest.approx(0.05) and K[0] == pytest.approx(100.0 + 50.0 * 0.05 / 0.25)
    assert nxt == pytest.approx(0.05 + T * 0.08)
    # A softer K gives its energy back, up to max; half a refill stores half.
    K, added, nxt = tank_step(1.9, K0, K0 - 50.0, B, e, edot, T, 0.0, 2.0)
    assert added == pytest.approx(-0.25) and nxt == 2.0
    _, _, half = tank_step(1.0, K0, K0, B, e, edot, T, 0.0, 2.0, refill=0.5)
    assert half == pytest.approx(1.0 + 0.5 * T * 0.08)
    assert storage(K0, e, edot) == pytest.approx(0.5 * 0.04 + 0.5 * 100 * 0.01)


# --------------------------------------------------------------------------- exactness
def test_the_loop_is_the_time_varying_error_dynamics_and_s_stays_zero():
    """A Cartesian gantry (the plant is exactly x'' = F / m) with an exact model and no
    disturbance, a stiffness that changes at every tick (a 37 rad/s sinusoid, smoothed over
    10 ms, B = 2 zeta sqrt(K)): the nominal and the proposed loop both equal the error
    dynamics e'' = -K_k e - B_k e' integrated in numpy with the plant's discretisation
    (semi-implicit Euler at T) to 1e-9 m, and the ISMC's s stays within 1e-9 of 0; both forms
    of the controller (the blocks and the fused form)."""
    exp = load_experiment(text=GANTRY)
    r = {c: run_case(s, c) for c, s in exp.cases.items()}
    r.update({f"{c}_fused": run_case(s, c, implementation="fused")
              for c, s in exp.cases.items()})
    t = r["nominal"].t
    # The schedule and the loop, by hand.
    a = T / (T + 0.01)
    K_s = np.array([100.0, 60.0])
    x, v = np.zeros(2), np.zeros(2)
    goal = np.array([0.03, -0.02])
    xs, Ks = [], []
    for k in range(len(t)):
        target = np.array([100.0, 60.0]) + np.array([40.0, 20.0]) * np.sin(37.0 * k * T)
        K_s = K_s + a * (target - K_s)
        B_k = 2 * 0.2 * np.sqrt(K_s)
        xs.append(x.copy())
        Ks.append(K_s.copy())
        u = -K_s * (x - goal) - B_k * v
        v = v + T * u
        x = x + T * v
    xs, Ks = np.array(xs), np.array(Ks)
    assert np.ptp(np.diff(Ks[:, 0])) > 0 and np.all(np.diff(Ks[:, 0]) != 0)  # every tick
    for case in ("nominal", "proposed", "nominal_fused", "proposed_fused"):
        assert np.abs(r[case]["x"] - xs).max() <= 1e-9, case
        assert np.abs(r[case]["K"] - Ks).max() <= 1e-9, case
    assert np.abs(r["proposed"]["s"]).max() <= 1e-9
    assert np.abs(r["proposed_fused"]["s"]).max() <= 1e-9
    assert np.abs(xs[-1] - goal).max() < 0.5 * np.abs(goal).max()      # it moved


def test_fixed_gains_through_the_gains_input_change_nothing():
    """gains_input with the scenario's own gains (a constant source) is the fixed-gain
    controller: the same trajectory to 1e-12 m on the paper's arm."""
    exp = load_experiment(REPO / "scenarios" / "paper_fig2_3.yaml", duration=0.3)
    s = exp.cases["proposed_bl"]
    fixed = run_case(s, "fixed")
    s.controller.impedance.gains_input = True
    varied = run_case(s, "varied")
    assert np.abs(fixed["x"] - varied["x"]).max() <= 1e-12
    assert np.abs(fixed["s"] - varied["s"]).max() <= 1e-9


@pytest.mark.slow
# --------------------------------------------------------------------------- the scenarios
def test_stiffness_pumping_grows_without_the_tank_and_decays_with_it():
    """K = 100 + 30 sin(20 t) on a lightly damped impedance (zeta 0.02), no disturbance:
    without a tank the error grows more than tenfold in 5 s (measured 0.011 m at t = 0, 0.165 m
    in the fifth second); with the tank (half the dissipation refills it) the
    storage never exceeds V(0) + the tank's initial energy (measured 0.0151 against 0.0163)
    and the error decays (0.019 -> 0.012 m); the full-refill tank holds it at its bound."""
    exp = load_experiment(REPO / "scenarios" / "stiffness_pumping.yaml")
    from drake_imp.results.metrics import case_metrics, storage_function

    def error_by_second(r):
        e = np.linalg.norm(r["x"] - r["xd"], axis=1)
        return e[0], [e[(r.t >= i) & (r.t < i + 1)].max() for i in range(5)]
    pumped = run_case(exp.cases["pumped"], "pumped")
    e0, e = error_by_second(pumped)
    assert e[4] >= 10 * e0, (e0, e)
    tank = run_case(exp.cases["tank"], "tank")
    e0, e = error_by_second(tank)
    assert e[4] < 0.8 * e[0] and e[4] < 1.2 * e0, (e0, e)
    V = storage_function(tank)
    assert V.max() <= V[0] + tank["tank_level"][0, 0]
    m = case_metrics(tank)
    assert m["passive"] and m["tank_min_J"] >= 0.0 and m["energy_injected_J"] > 0.0
    assert not case_metrics(pumped).get("passive", False)
    fused = run_case(exp.cases["tank"], "tank", implementation="fused")   # the same tank
    assert np.abs(fused["x"] - tank["x"]).max() <= 1e-12
    assert np.abs(fused["tank_level"] - tank["tank_level"]).max() <= 1e-12


@pytest.mark.slow
@pytest.mark.skipif(example_robot_data_root() is None, reason="needs example-robot-data")
def test_variable_stiffness_the_proposed_case_keeps_the_schedules_nominal():
    """The Panda soft, stiff, soft (K 100 -> 900 -> 100, blended over 0.1 s) under 10 %
    effort disturbances with a 15 % heavy model: the proposed case within 0.5 mm of the
    schedule's nominal while plain impedance is at least 20 times further; no ISMC kick: the
    command's rate around a change is no higher than where K is held."""
    exp = load_experiment(REPO / "scenarios" / "variable_stiffness.yaml")
    from drake_imp.results.metrics import case_metrics
    r = {c: run_case(exp.cases[c], c) for c in ("nominal", "impedance", "proposed")}
    m = {c: case_metrics(r[c], r["nominal"]) for c in r}
    assert m["proposed"]["max_dev_m"] <= 0.5e-3, m["proposed"]["max_dev_m"]
    assert m["impedance"]["max_dev_m"] >= 20 * m["proposed"]["max_dev_m"]
    p = r["proposed"]
    rate = np.abs(np.diff(p["tau"], axis=0)).max(axis=1) / T
    t = p.t[1:]
    near = (np.abs(t - 2.0) < 0.3) | (np.abs(t - 5.0) < 0.3)
    held = (t > 0.5) & ~near
    assert rate[near].max() <= 1.05 * rate[held].max(), (rate[near].max(), rate[held].max())
    du = np.abs(np.diff(p["u_ismc"], axis=0)).max(axis=1)
    assert du[near].max() <= 1.05 * du[held].max()


# --------------------------------------------------------------------------- bad gains
@pytest.mark.parametrize("schedule, words", [
    ("{mean: [100.0], amplitude: [150.0], angular_frequency: 1.0}", "would be negative"),
    ("{times: [0.0, 1.0], stiffness: [[100.0]]}", "same number of entries"),
    ("{times: [1.0, 0.5], stiffness: [[100.0], [200.0]]}", "must increase"),
    ("{times: [0.0], stiffness: [[-1.0]]}", "must not be negative"),
    ("{mean: [.nan]}", "finite"),
])
def test_a_bad_schedule_is_refused_at_load_in_one_line(schedule, words):
    text = GANTRY.replace("schedule: {mean: [100.0, 60.0], amplitude: [40.0, 20.0], "
                          "angular_frequency: 37.0,\n                         time_constant: "
                          "0.01, damping_ratio: 0.2}", f"schedule: {schedule}")
    assert schedule in text
    with pytest.raises(ScenarioError) as e:
        load_experiment(text=text)
    msg = str(e.value)
    assert "controller.impedance.schedule" in msg and words in msg and "\n" not in msg, msg


def test_gains_that_go_bad_at_a_tick_keep_the_last_good_ones_and_say_so_once(capfd):
    """A policy at the component's impedance_gains input that sends NaN, then a negative
    stiffness: the controller keeps the last good gains (the run finishes, finite), says so
    in one line, once."""
    from pydrake.all import (
        AddMultibodyPlant,
        DiagramBuilder,
        LeafSystem,
        LogVectorOutput,
        MultibodyPlantConfig,
        Parser,
        Simulator,
    )

    from drake_imp import (
        ControllerConfig,
        DobConfig,
        ImpedanceConfig,
        IsmcConfig,
        RobustImpedanceController,
        setpoint_reference,
    )

    class Policy(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareVectorOutputPort("gains", 4, self.calc)

        def calc(self, context, out):
            t = context.get_time()
            out.SetFromVector([np.nan] * 4 if 0.1 <= t < 0.15 else [-5.0, 60.0, 4.0, 4.0]
                              if t >= 0.15 else [100.0, 60.0, 4.0, 4.0])
    b = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=T), b)
    Parser(plant).AddModels(str(REPO / "tests" / "data" / "gantry_xy.urdf"))
    plant.Finalize()
    config = ControllerConfig(task_axes=["x", "y"], nullspace=None,
                              impedance=ImpedanceConfig(stiffness=[100.0, 60.0],
                                                        damping=[4.0], gains_input=True),
                              dob=DobConfig(time_constant=0.005),
                              ismc=IsmcConfig(d_max=5.0, boundary_layer=0.05))
    ctrl = b.AddSystem(RobustImpedanceController(plant, config, end_effector_frame="hand",
                                                 initial_positions=[0.0, 0.0]))
    ref = b.AddSystem(setpoint_reference([0.03, -0.02]))
    policy = b.AddSystem(Policy())
    b.Connect(plant.get_state_output_port(), ctrl.GetInputPort("estimated_state"))
    b.Connect(ref.get_output_port(), ctrl.GetInputPort("reference"))
    b.Connect(policy.get_output_port(), ctrl.GetInputPort("impedance_gains"))
    b.Connect(ctrl.GetOutputPort("actuation"), plant.get_actuation_input_port())
    log = LogVectorOutput(ctrl.GetOutputPort("impedance_gains_used"), b, T)
    tau = LogVectorOutput(ctrl.GetOutputPort("generalized_force"), b, T)
    diagram = b.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(0.3)
    ctx = sim.get_context()
    gains = log.FindLog(ctx).data().T
    t = log.FindLog(ctx).sample_times()
    assert np.all(np.isfinite(tau.FindLog(ctx).data()))
    assert np.all(gains[t >= 0.1] == [100.0, 60.0, 4.0, 4.0]), gains[-1]
    assert np.all(gains[t < 0.1] == [100.0, 60.0, 4.0, 4.0])
    err = capfd.readouterr().err
    lines = [ln for ln in err.splitlines() if "impedance_gains" in ln]
    assert len(lines) == 1 and "not finite" in lines[0] and "last good" in lines[0], lines


# --------------------------------------------------------------------------- live
def test_a_live_stiffness_change_is_followed_without_a_reseat_kick():
    """The live panel's stiffness goes through the same path: the ISMC's s is not reset at
    the change (no kick of u_ismc), it follows the new nominal."""
    from drake_imp.apps.live import LiveSession
    s = load_experiment(REPO / "scenarios/push_compliance.yaml").cases["natural"]
    sess = LiveSession.build(s, "natural", realtime_rate=0.0)
    try:
        p = sess.panel
        sess.set(p.amplitude, 30.0)
        sess.advance(1.0)
        sess.set(p.stiffness, 100.0)
        sess.advance(1.5)
        r = sess.result()
    finally:
        sess.meshcat.Delete()
    t = r.t[1:]
    change = t[np.argmax(np.diff(r["impedance_gains"][:, 0]) != 0)]
    ds = np.abs(np.diff(r["s"], axis=0)).max(axis=1)
    du = np.abs(np.diff(r["u_ismc"], axis=0)).max(axis=1)
    before = (t > 0.5) & (t < change - 0.002)
    at = (t >= change - 0.002) & (t <= change + 0.002)
    assert np.abs(r["s"][r.t < change]).max() > 1e-5          # s was not 0 before
    assert ds[at].max() <= 5 * ds[before].max(), (ds[at].max(), ds[before].max())
    assert du[at].max() <= 5 * du[before].max(), (du[at].max(), du[before].max())


def test_the_robot_loop_feeds_the_schedule_as_run_does():
    """drake-imp control's loop (station and control in lockstep over memq://) with a
    schedule and a tank: the same torques as run, tick by tick."""
    from drake_imp.apps.robot_io import lockstep_in_process
    s = load_experiment(REPO / "scenarios" / "stiffness_pumping.yaml", duration=0.3).cases["tank"]
    control, _ = lockstep_in_process(s, "panda")
    r = run_case(s, "tank", implementation=control.meta["implementation"])
    k = min(len(control.t), len(r.t))
    assert k >= 299 and np.abs(control["tau"][:k] - r["tau"][:k]).max() <= 1e-9
