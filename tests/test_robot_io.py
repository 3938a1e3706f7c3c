"""Drive a robot over LCM: the station (the scenario's plant behind Drake's Panda driver
messages) and the control (the scenario's controller), in one process over memq:// and in two
processes over UDP multicast on this host only (ttl=0, a test-only port)."""
import itertools
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from bad_packets import bad_packets, publish_bad_packets_during
from conftest import REPO
from pydrake.lcm import DrakeLcm

from drake_imp.apps.realtime import available as realtime_available
from drake_imp.apps.robot_io import (
    RobotControl,
    RobotStation,
    RobotStopped,
    decode_command,
    encode_command,
    encode_status,
    lockstep_in_process,
)
from drake_imp.sim.robot import example_robot_data_root
from drake_imp.sim.scenario import load_experiment
from drake_imp.sim.simulate import run_case

PAPER = (REPO / "scenarios/paper_fig2_3.yaml", "proposed_bl")
PANDA = (REPO / "scenarios/panda_circle.yaml", "proposed")
needs_erd = pytest.mark.skipif(example_robot_data_root() is None,
                               reason="example-robot-data is not installed")
# Multicast ports of this process: apart for each pytest-xdist worker (gw0, gw1, ...) and,
# within a worker's range, for each process.
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").lstrip("gw") or 0)
_ports = itertools.count(7701 + 1000 * _WORKER + (os.getpid() % 50) * 16)


def url() -> str:
    """A fresh test-only UDP multicast URL; ttl=0 keeps every packet on this host."""
    return f"udpm://239.255.76.67:{next(_ports)}?ttl=0"


def scenario(path, case, duration):
    s = load_experiment(path, duration=duration).cases[case]
    s.controller.robot_compensates_gravity = True     # as the drivers' robots do
    return s


def cli(*args):
    return [sys.executable, "-m", "drake_imp.apps.cli", *map(str, args)]


@pytest.mark.parametrize("which, duration", [
    (PAPER, 1.0), pytest.param(PANDA, 0.5, marks=needs_erd)], ids=["paper_arm", "panda"])
def test_lockstep_in_one_process_reproduces_run(which, duration):
    """Same ordering, no extra delay: station + control over memq:// give run's x (run in
    the robot loop's form of the controller, the fused one)."""
    s = scenario(*which, duration)
    control, station = lockstep_in_process(s, "panda")
    assert control.meta["implementation"] == "fused"
    r = run_case(s, implementation="fused")
    k = len(control.t)
    assert k == len(r.t) - 1
    assert np.abs(control["x"] - r["x"][:k]).max() <= 1e-9
    assert np.abs(station["q"] - r["q"][:k]).max() <= 1e-9


@pytest.mark.parametrize("which", [PAPER, pytest.param(PANDA, marks=needs_erd)],
                         ids=["paper_arm", "panda"])
def test_lockstep_in_two_processes_over_udp_reproduces_run(tmp_path, which):
    path, case = which
    lcm = url()
    station = subprocess.Popen(cli("station", path, "--case", case, "--lcm", lcm, "--lockstep",
                                   "--duration", 0.5, "--out", tmp_path / "station",
                                   "--quiet"), cwd=REPO)
    try:
        control = subprocess.run(cli("control", path, "--case", case, "--lcm", lcm,
                                     "--lockstep", "--duration", 0.5, "--out",
                                     tmp_path / "control", "--quiet"),
                                 cwd=REPO, capture_output=True, text=True, timeout=120)
        assert control.returncode == 0, control.stderr
        assert station.wait(timeout=60) == 0
    finally:
        station.kill()
    logged = np.load(tmp_path / "control" / "control.npz")
    r = run_case(scenario(path, case, 0.5))
    k = len(logged["t"])
    assert k >= 500
    assert np.abs(logged["x"] - r["x"][:k]).max() <= 1e-9


FIRST_STATUSES = """
import numpy as np
from pydrake.lcm import DrakeLcm
from drake_imp.apps.robot_io import RobotControl
from drake_imp.control import jit
from drake_imp.sim.scenario import load_experiment
s = load_experiment("scenarios/fr3_circle.yaml").cases["proposed"]
s.controller.driver_model.measured = True
c = RobotControl(s, "panda", DrakeLcm("memq://"), warn=lambda *a: None,
                 implementation=IMPLEMENTATION)
before = jit.loads()
q0 = np.asarray(s.robot.initial_positions, dtype=float)
utime = 0
for k in range(30):
    utime += 13000 if k == 20 else 1000             # a gap of 12 periods at k = 20
    c.handle(0.0, utime, q0 + 1e-4 * k, np.zeros(7), measured=np.full(7, 0.1 * k))
after = jit.loads()
print(jit.ENABLED, c.reseats, sorted(k for k in after if after[k] != before.get(k, 0)))
"""


@pytest.mark.parametrize("implementation", ["fused", "fast"])
def test_the_loops_first_statuses_load_no_compiled_stage(implementation):
    """numba loads a compiled stage from its cache at its first call (5-7 ms each here: on
    a robot, that many cycles unanswered; franka-sim stopped a run at t = 0.015 s for it;
    the blocks' first status took 32 ms). RobotControl loads every stage its loop calls
    before the first status: in a fresh process, the first statuses (the anchor, s(0) = 0,
    the replica synced to the measured torque, a gap with the replica held and the ISMC
    re-seated) load none, in the direct fused form and in the blocks' Simulator."""
    code = FIRST_STATUSES.replace("IMPLEMENTATION", repr(implementation))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True,
                         text=True, cwd=REPO, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    enabled, reseats, loaded = out.stdout.split(" ", 2)
    if enabled != "True":
        pytest.skip("the stages run as Python here")
    assert int(reseats) == 1 and loaded.strip() == "[]", out.stdout


def _wait_for_commands(lcm: str, control: subprocess.Popen, count: int = 50) -> None:
    """Until ``count`` commands are seen on ``lcm`` (the loop runs), or the control ends."""
    commands = []
    listener = DrakeLcm(lcm)
    listener.Subscribe("PANDA_COMMAND", lambda data: commands.append(1))
    deadline = time.time() + 120
    while len(commands) < count and control.poll() is None and time.time() < deadline:
        listener.HandleSubscriptions(100)
    assert len(commands) >= count, "the control never ran"


@pytest.mark.serial
def test_killed_controller_gets_hold_then_damp_within_10_ms(tmp_path):
    """The station (real time) holds the last command for at most 10 ms of robot time after
    the controller dies, then applies zero torque plus joint damping, and says so. (The
    nominal case: undisturbed, the damped arm stays where it is.)"""
    path, case = PAPER[0], "nominal"
    lcm = url()
    station = subprocess.Popen(cli("station", path, "--case", case, "--lcm", lcm,
                                   "--duration", 4.0, "--out", tmp_path / "station"),
                               cwd=REPO, stderr=subprocess.PIPE, text=True)
    control = subprocess.Popen(cli("control", path, "--case", case, "--lcm", lcm,
                                   "--quiet", "--out", tmp_path / "control"), cwd=REPO)
    # Kill the control once it runs (50 commands seen: not after a fixed sleep, which a
    # loaded machine's start-up can outlast; it did once).
    _wait_for_commands(lcm, control)
    control.kill()                                  # mid-run, no goodbye
    control.wait()
    _, err = station.communicate(timeout=120)
    log = np.load(tmp_path / "station" / "station.npz")
    t, mode = log["t"], log["station_mode"][:, 0]
    commanded = np.nonzero(mode == 0)[0]
    assert 0 < len(commanded) < len(t)
    last = commanded[-1]
    after = mode[last + 1:]
    held = int((after == 1).sum())
    assert np.all(after[:held] == 1) and np.all(after[held:] == 2)       # hold, then damp
    assert t[last + held] - t[last] <= 0.010 + 1e-9                      # within 10 ms
    assert held >= 1 and "zero torque plus joint damping" in err


@pytest.mark.serial
def test_killed_station_stops_the_control_with_one_line_and_a_log(tmp_path):
    path, case = PAPER
    lcm = url()
    station = subprocess.Popen(cli("station", path, "--case", case, "--lcm", lcm,
                                   "--duration", 20.0, "--quiet", "--out", tmp_path / "station"),
                               cwd=REPO)
    control = subprocess.Popen(cli("control", path, "--case", case, "--lcm", lcm, "--out",
                                   tmp_path / "control"), cwd=REPO,
                               stderr=subprocess.PIPE, text=True)
    # Kill the station once the loop runs (50 commands seen: not after a fixed sleep, which
    # a loaded machine's start-up can outlast).
    _wait_for_commands(lcm, control)
    station.send_signal(signal.SIGKILL)
    killed = time.perf_counter()
    _, err = control.communicate(timeout=60)
    lines = [line for line in err.strip().splitlines() if line.startswith("drake-imp")]
    assert control.returncode == 1 and len(lines) == 1, err
    assert "3 periods without a status" in lines[0] and "zero torque sent" in lines[0]
    assert time.perf_counter() - killed < 5.0
    log = np.load(tmp_path / "control" / "control.npz")
    assert len(log["t"]) > 10 and (tmp_path / "control" / "metrics.json").exists()


@pytest.mark.parametrize("field, expected", [
    ("num_joints", "lcmt_panda_status.num_joints: expected 8, got 7"),
    ("control_mode", "lcmt_panda_status.control_mode: expected torque mode"),
])
def test_a_wrong_status_is_refused_with_one_line_and_exit_2(tmp_path, field, expected):
    from drake import lcmt_panda_status
    path, case = PAPER
    lcm = url()
    control = subprocess.Popen(cli("control", path, "--case", case, "--lcm", lcm, "--quiet",
                                   "--out", tmp_path / "control"), cwd=REPO,
                               stderr=subprocess.PIPE, text=True)
    q0 = load_experiment(path).cases[case].robot.initial_positions
    msg = lcmt_panda_status.decode(encode_status("panda", 0, q0, np.zeros(8), np.zeros(8)))
    if field == "num_joints":
        msg.num_joints = 7
    else:
        msg.control_mode = lcmt_panda_status.CONTROL_MODE_POSITION
    publisher = DrakeLcm(lcm)
    deadline = time.time() + 60
    while control.poll() is None and time.time() < deadline:
        publisher.Publish("PANDA_STATUS", msg.encode())
        time.sleep(0.05)
    _, err = control.communicate(timeout=10)
    assert control.returncode == 2
    assert err.strip().splitlines() == [f"drake-imp: error: {expected}"] or \
        expected in err.strip().splitlines()[-1]


def test_a_nan_in_a_status_stops_the_controller_with_zero_torque():
    s = scenario(*PAPER, 1.0)
    lcm = DrakeLcm("memq://")
    control = RobotControl(s, "panda", lcm)
    sent = []
    lcm.Subscribe("PANDA_COMMAND", lambda data: sent.append(decode_command("panda", data, 8)))
    q0 = np.asarray(s.robot.initial_positions)
    for k in range(5):
        lcm.Publish("PANDA_STATUS", encode_status("panda", k * 1000, q0, np.zeros(8),
                                                  np.zeros(8)))
        lcm.HandleSubscriptions(0)
        control.handle(*(lambda r, m: (r, *m))(*control.statuses.pop()))
        lcm.HandleSubscriptions(0)
    assert len(sent) == 5 and np.abs(sent[-1][1]).max() > 1.0       # holding the arm up
    bad = q0.copy()
    bad[3] = np.nan
    lcm.Publish("PANDA_STATUS", encode_status("panda", 5000, bad, np.zeros(8), np.zeros(8)))
    lcm.HandleSubscriptions(0)
    with pytest.raises(RobotStopped, match="non-finite state at t = 0.005 s"):
        control.handle(*(lambda r, m: (r, *m))(*control.statuses.pop()))
    lcm.HandleSubscriptions(0)
    assert len(sent) == 6 and np.array_equal(sent[-1][1], np.zeros(8))


def test_every_skipped_status_is_a_missed_period():
    """Statuses at 0, 1, 3, 4 and 7 ms (one period skipped, then two): the log's ``missed``
    is the number of periods skipped before each answered status, 0 0 1 0 2."""
    s = scenario(*PAPER, 1.0)
    lcm = DrakeLcm("memq://")
    control = RobotControl(s, "panda", lcm)
    q0 = np.asarray(s.robot.initial_positions)
    for ms in (0, 1, 3, 4, 7):
        control.statuses.append((time.perf_counter(), (ms * 1000, q0, np.zeros(8))))
    control.run(duration=0.007, lockstep=True)
    r = control.result()
    assert np.allclose(r.t, [0.0, 0.001, 0.003, 0.004, 0.007])
    assert r["missed"][:, 0].tolist() == [0, 0, 1, 0, 2]


def _loop_with_stalls(s, stalls, implementation=None, reseat_gap=None, gap_driver="command",
                      after_each=None, control_class=RobotControl, station_gap="command",
                      **control_options):
    """Station and control in lockstep (memq://), the control answering no status over each
    (start [s], periods) in ``stalls``; the station holds the last torque meanwhile, as
    franky-sim does (hold 1 s). ``after_each(station, control)``: called after every station
    step that followed an answered status. Returns the control's Result."""
    lcm = DrakeLcm("memq://")
    station = RobotStation(s, "panda", lcm, hold=1.0, say=lambda *_: None, gap=station_gap)
    control = control_class(s, "panda", lcm, warn=lambda *_: None,
                            implementation=implementation, **control_options)
    if reseat_gap is not None:
        control.RESEAT_GAP = reseat_gap
    control.GAP_DRIVER = gap_driver
    skip = {int(round(t0 / station.T)): n for t0, n in stalls}
    left = 0
    for k in range(int(round(s.duration / station.T))):
        station.publish_status()
        lcm.HandleSubscriptions(0)
        received, (utime, q, v) = control.statuses.pop()
        control.statuses.clear()
        left = skip.get(k, left)
        answered = left == 0
        if answered:
            control.handle(received, utime, q, v)
        else:
            left -= 1
        lcm.HandleSubscriptions(0)
        station.step()
        if answered and after_each is not None:
            after_each(station, control)
    return control.result()


#: A lost franky-sim run's stalls (docs/robot.md): 25, 16, 10, 6 and 3 ms in 0.15 s.
STALLS = [(1.0, 25), (1.043, 16), (1.08, 10), (1.1, 6), (1.13, 3)]


@pytest.mark.parametrize("path, case", [
    ("fr3_circle", "proposed"),             # 6-D, driver replica and its limit, the guard
    ("panda_circle", "proposed"),           # task and joint DOBs, posture
    ("panda_elbow_box", "monitor_yield"),   # the collision monitor and its reaction
])
def test_the_robot_loop_ticks_the_fused_form_without_a_simulator(path, case):
    """RobotControl's default: the fused form called on arrays (FusedLoop), no Simulator.
    Against the same form in a Simulator of its diagram, with gaps (the catch-up over missed
    periods, the driver replica held, the ISMC re-seated): the same commands and motion, bit
    for bit (one machine, one session)."""
    stalls = [(0.1, 12), (0.2, 3), (0.3, 1)]
    runs = []
    for simulator in (False, True):
        s = scenario(REPO / f"scenarios/{path}.yaml", case, 0.4)
        runs.append(_loop_with_stalls(s, stalls, "fused", simulator=simulator))
    direct, simulated = runs
    assert direct.meta["ismc_reseats"] == simulated.meta["ismc_reseats"] >= 1
    for key in ("tau", "x", "d_hat", "s", "q"):
        assert np.array_equal(direct[key], simulated[key]), key


@pytest.mark.slow
@pytest.mark.parametrize("implementation", ["fused", "fast"])
def test_after_a_gap_the_ismc_is_reseated_and_the_loop_holds(implementation):
    """fr3_circle's proposed case through the robot loop, with the stalls of a franky-sim run
    that was lost. The replica stepped on the held command is what keeps the hand: with it
    the hand stays within 0.15 mm (measured 0.083 with the ISMC re-seated after each gap of
    10 periods or more, 0.078 without), and is back at the undisturbed run's 0.03 mm within
    0.5 s; stepped on the commands computed over the gaps and never sent, 0.21 mm. (Before
    the ISMC re-seated where the controller's own rate limit clips, that case was lost: 9.6
    mm, still oscillating.) The re-seats: the first status after each long gap has s2 = 0,
    to round-off; shorter gaps re-seat nothing."""
    s = scenario(REPO / "scenarios/fr3_circle.yaml", "proposed", 2.0)

    def error(r, after):
        e = np.linalg.norm(r["x"][:, :3] - r["xd"][:, :3], axis=1)
        return float(e[r.t >= after].max())
    clean = _loop_with_stalls(s, [], implementation)
    kept = _loop_with_stalls(s, STALLS, implementation)
    computed = _loop_with_stalls(s, STALLS, implementation, reseat_gap=10 ** 6,
                                 gap_driver="computed")
    held_only = _loop_with_stalls(s, STALLS, implementation, reseat_gap=10 ** 6)
    long_ones = [(t0, n) for t0, n in STALLS if n + 1 >= 10]
    assert clean.meta["ismc_reseats"] == 0 and kept.meta["ismc_reseats"] == len(long_ones) == 3
    assert error(kept, 1.0) < 0.15e-3 and error(held_only, 1.0) < 0.15e-3
    assert 2 * error(kept, 1.0) < error(computed, 1.0) < 0.5e-3, error(computed, 1.0)
    assert error(kept, 1.7) < 1.5 * error(clean, 1.0)
    for t0, n in long_ones:          # the first answered status after each long stall
        k = int(np.argmin(np.abs(kept.t - (t0 + n * 1e-3))))
        assert abs(kept.t[k] - (t0 + n * 1e-3)) < 1e-9
        assert np.abs(kept["s"][k]).max() < 1e-9, kept["s"][k]
    short = _loop_with_stalls(s, [(1.0, 1), (1.2, 8), (1.4, 9)], implementation)
    assert short.meta["ismc_reseats"] == 1            # the gap of 10 periods only


class _OwnSend(RobotControl):
    """A transport with its own send, as FrankaControl's (no RobotControl.send)."""

    def send(self, utime, tau):
        self.lcm.Publish(self.command_channel, encode_command("panda", utime, tau))


def _replica_against_the_robots_driver(s, stalls, implementation, gap_driver="command",
                                       control_class=RobotControl, station_gap="command"):
    """_loop_with_stalls, and after every answered tick the largest |controller's driver
    replica state - station's driver state| [N m], relative to the largest torque state."""
    worst = [0.0, 1e-12]

    def compare(station, control):
        robot = station.simulator.get_system().GetSubsystemByName("driver_torque")
        mine = control.driver_replica_state()
        theirs = robot.GetMyContextFromRoot(station.context).get_discrete_state(0).get_value()
        worst[0] = max(worst[0], float(np.abs(mine - theirs).max()))
        worst[1] = max(worst[1], float(np.abs(theirs).max()))
    _loop_with_stalls(s, stalls, implementation, gap_driver=gap_driver, after_each=compare,
                      control_class=control_class, station_gap=station_gap)
    return worst[0] / worst[1]


@pytest.mark.parametrize("case, implementation", [
    ("fr3_circle/proposed", "fused"), ("fr3_circle/proposed", "fast"),
    pytest.param("panda_circle_franka/proposed_aware", "fast", marks=needs_erd),
    pytest.param("panda_circle_franka/proposed_aware", "fused", marks=needs_erd)])
def test_after_a_gap_the_driver_replica_is_the_robots_driver_again(case, implementation):
    """Over a gap the robot's driver filters and rate-limits the last command it got, held
    (the station holds it); the controller's replica of the driver then steps the same, not
    the commands the controller computed over the gap and never sent. Checked against the
    station's own driver state after every answered tick, through stalls of 12, 4 and 1
    periods: equal to round-off. With the commands computed over the gap instead, the
    replica is off by a fifth or more of the largest torque state (measured 38 % and 21 %).
    The same for a driver that holds its filtered torque over a gap (libfranka's)."""
    name, case = case.split("/")
    s = scenario(REPO / f"scenarios/{name}.yaml", case, 0.35)
    assert s.controller.driver_model is not None and s.robot.driver.torque_filter_hz
    stalls = [(0.1, 12), (0.2, 4), (0.3, 1)]
    off = _replica_against_the_robots_driver(s, stalls, implementation)
    assert off < 1e-9, off
    off = _replica_against_the_robots_driver(s, stalls, implementation, gap_driver="computed")
    assert off > 0.01, off
    # A transport with a send of its own (libfranka's) holds the same command.
    off = _replica_against_the_robots_driver(s, stalls, implementation,
                                             control_class=_OwnSend)
    assert off < 1e-9, off
    # A driver that filters on the client (libfranka: once per callback, against the
    # robot's last commanded torque) holds the filtered torque over a gap; so does the
    # replica of FrankaControl (GAP_DRIVER "torque"), and the other hold is off.
    off = _replica_against_the_robots_driver(s, stalls, implementation, gap_driver="torque",
                                             station_gap="torque")
    assert off < 1e-9, off
    off = _replica_against_the_robots_driver(s, stalls, implementation, station_gap="torque")
    assert off > 5e-4, off                              # measured 1.5 % and 0.2 %


@needs_erd
@pytest.mark.slow
@pytest.mark.serial
def test_real_time_two_processes_panda_circle(tmp_path):
    """10 s of panda_circle (proposed) at 1 kHz, station and control in real time; the
    deviation from the in-process run is reported, and below 0.1 mm when no period was
    missed (on a loaded 2-core machine some may be)."""
    path, case = PANDA
    lcm = url()
    # A robot's control loop runs SCHED_FIFO on a CPU of its own: so do both here, when the
    # system allows it (root or CAP_SYS_NICE) and there are two CPUs.
    rt = realtime_available() and len(os.sched_getaffinity(0)) >= 2
    cpus = sorted(os.sched_getaffinity(0))[-2:]
    flags = [["--realtime", "--cpu", c] if rt else [] for c in cpus]
    station = subprocess.Popen(cli("station", path, "--case", case, "--lcm", lcm,
                                   "--duration", 10.5, "--quiet", "--out", tmp_path / "station",
                                   *flags[0]), cwd=REPO)
    try:
        control = subprocess.run(cli("control", path, "--case", case, "--lcm", lcm,
                                     "--duration", 10.0, "--quiet", "--out",
                                     tmp_path / "control", *flags[1]), cwd=REPO,
                                 capture_output=True, text=True, timeout=120)
        station.wait(timeout=60)
    finally:
        station.kill()
    # On a loaded (or slow) 2-core machine a > 6 ms gap can trip the watchdog (3 missed
    # periods); a status the control skipped, or a command late at the station (which then
    # holds the previous one), is a period of extra delay, and a few of them can destabilise
    # this perfect-robot case (its light wrist, docs/robot.md) past a joint velocity limit:
    # the watchdog doing its job, reported, not a failure of the loop. A velocity stop
    # without any timing fault would be one.
    assert control.returncode in (0, 1), control.stderr
    logged = np.load(tmp_path / "control" / "control.npz")
    held = np.load(tmp_path / "station" / "station.npz")
    mode, t_station = held["station_mode"][:, 0], held["t"]
    first = int(np.argmax(mode == 0))                          # the first command
    between = (t_station >= t_station[first]) & (t_station <= logged["t"][-1] + 1e-9)
    held = int((mode[between] != 0).sum())                     # held or damped ticks
    missed = int(logged["missed"].sum())
    too_fast = "exceeds its URDF velocity limit" in control.stderr
    stalls = json.loads((tmp_path / "station" / "metrics.json").read_text())["stalls"]
    print(f"missed statuses {missed}, station ticks without a fresh command {held}, "
          f"station stalls {stalls}")
    if control.returncode == 1:
        assert "periods without a status" in control.stderr or \
            (too_fast and missed + held > 0), control.stderr
    r = run_case(scenario(path, case, 10.0))
    # Align on robot time (a late status is skipped, so rows are not one per tick).
    idx = np.round(logged["t"] / 1e-3).astype(int)
    keep = idx < len(r.t)
    n = int(keep.sum())
    dev = np.abs(logged["x"][keep, :3] - r["x"][idx[keep], :3]).max()
    lat = logged["latency"][:, 0]
    print(f"real time ({'SCHED_FIFO' if rt else 'normal scheduling'}): {n} ticks, missed "
          f"{missed}, deviation {dev * 1e3:.4f} mm, latency "
          f"p50 {np.percentile(lat, 50) * 1e3:.3f} ms p99 {np.percentile(lat, 99) * 1e3:.3f} "
          f"ms max {lat.max() * 1e3:.3f} ms")
    # Under load a late status is skipped (the newest counts), so count robot time, not rows.
    assert logged["t"][-1] >= (9.9 if control.returncode == 0 else 0.0)
    if missed <= 20 and not too_fast:   # an idle fast machine: 0-16 missed, 0.018-0.024 mm
        assert dev < 1e-3
    if missed + held == 0:
        assert dev < 1e-4


def test_an_anchored_reference_starts_where_the_robot_is():
    """A robot 0.2 rad off q0 on every joint: refused unless the reference is anchored;
    anchored, the hand's initial error is zero (no step)."""
    s = scenario(*PAPER, 0.05)
    lcm = DrakeLcm("memq://")
    q = np.asarray(s.robot.initial_positions) + 0.2
    control = RobotControl(s, "panda", lcm)
    from drake_imp.apps.robot_io import ProtocolError
    with pytest.raises(ProtocolError, match="joint_position: the robot is 0.2 rad from"):
        control.handle(0.0, 0, q, np.zeros(8))
    s.reference.anchor = True
    control = RobotControl(s, "panda", DrakeLcm("memq://"))
    control.handle(0.0, 0, q, np.zeros(8))
    r = control.result()
    assert np.abs(r["x"][0] - r["xd"][0]).max() < 1e-12
    assert np.abs(r["x"][0]).max() > 0.05                   # far from the scenario's start


def test_iiwa_layout_at_5_ms_in_lockstep_reproduces_run(tmp_path):
    """The IIWA driver's messages (lcmt_iiwa_*, torque-only, status every 5 ms) on the
    paper's arm with a 5 ms controller and plant step: run's trajectory, bitwise close."""
    text = ("duration: 0.5\nplant_config: {time_step: 0.005}\ncontroller: {period: 0.005, "
            "nullspace: {natural_frequency: 0.3}, "
            "robot_compensates_gravity: true}\nreference: {type: setpoint, position: "
            "[0.1, -0.05]}\n")
    s = load_experiment(text=text, base_dir=REPO).cases["main"]
    control, station = lockstep_in_process(s, "iiwa")
    r = run_case(s)
    k = len(control.t)
    assert k == 100 and np.abs(control["x"] - r["x"][:k]).max() <= 1e-9
    assert np.linalg.norm(control["x"][-1] - [0.1, -0.05]) < 2e-3     # it moved there
    with pytest.raises(Exception, match="the iiwa driver runs at 5 ms, the scenario at 1 ms"):
        lockstep_in_process(load_experiment(text="duration: 0.1\n").cases["main"], "iiwa")


def test_control_session_writes_its_log_and_figures(tmp_path):
    from drake_imp.apps.cli import main
    path, case = PAPER
    lcm = url()
    station = subprocess.Popen(cli("station", path, "--case", case, "--lcm", lcm, "--lockstep",
                                   "--duration", 0.2, "--quiet", "--out", tmp_path / "st"),
                               cwd=REPO)
    try:
        assert main(["control", str(path), "--case", case, "--lcm", lcm, "--lockstep",
                     "--duration", "0.2", "--quiet", "--out", str(tmp_path / "c")]) == 0
        station.wait(timeout=60)
    finally:
        station.kill()
    out = tmp_path / "c"
    assert (out / "control.npz").exists() and (out / "metrics.json").exists()
    assert any(p.suffix == ".png" for p in out.iterdir())


@pytest.mark.parametrize("driver", ["panda", "iiwa"])
def test_the_packed_command_is_the_generated_encoders_bytes(driver):
    """encode_command packs in one struct call; the bytes are those of Drake's lcmt class."""
    from drake import lcmt_iiwa_command, lcmt_panda_command, lcmt_panda_status
    tau = np.random.default_rng(3).normal(scale=50.0, size=7)
    if driver == "panda":
        msg = lcmt_panda_command()
        msg.control_mode_expected = lcmt_panda_status.CONTROL_MODE_TORQUE
        msg.num_joint_torque = 7
    else:
        msg = lcmt_iiwa_command()
        msg.num_torques = 7
    msg.utime = 1_234_567_890_123
    msg.joint_torque = tau.tolist()
    data = encode_command(driver, msg.utime, tau)
    assert data == msg.encode()
    assert decode_command(driver, data, 7)[1].tolist() == tau.tolist()


# --------------------------------------------------------------------------- bad packets
def test_bad_packets_are_dropped_counted_and_said_once_per_kind():
    """In one process (memq://): between valid statuses, every kind of bad packet on both
    channels; the control's commands and the station's steps are those of a clean run."""
    s = scenario(*PAPER, 0.05)
    runs = {}
    for dirty in (False, True):
        lcm = DrakeLcm("memq://")
        said = []
        station = RobotStation(s, "panda", lcm, say=lambda *_: None, warn=said.append)
        control = RobotControl(s, "panda", lcm, warn=said.append)
        for k in range(int(round(s.duration / station.T))):
            station.publish_status()
            if dirty and k % 10 == 3:
                for channel in ("PANDA_STATUS", "PANDA_COMMAND"):
                    for packet in bad_packets(channel):
                        lcm.Publish(channel, packet)
            lcm.HandleSubscriptions(0)
            received, (utime, q, v) = control.statuses.pop()
            control.handle(received, utime, q, v)
            lcm.HandleSubscriptions(0)
            station.step()
        runs[dirty] = (control.result(), station.result(), control.bad, station.bad, said)
    clean, dirty = runs[False], runs[True]
    sent = 5 * len(bad_packets("PANDA_STATUS"))        # k = 3, 13, 23, 33, 43
    assert dirty[2].count == sent and dirty[3].count == sent
    assert clean[2].count == 0 and clean[3].count == 0 and clean[4] == []
    assert np.array_equal(dirty[0]["tau"], clean[0]["tau"])
    assert np.array_equal(dirty[1]["q"], clean[1]["q"])
    # Said once per kind and channel: another type (random bytes, the other message, the
    # empty and the 3-byte packets) and truncated (half a message; one that claims 50 joints:
    # LCM reads num_joints values per array, so such a packet is always cut short).
    assert len(dirty[4]) == 4, dirty[4]
    assert any(m.startswith("control: dropped a bad packet on PANDA_STATUS (not an "
                            "lcmt_panda_status") for m in dirty[4])
    assert any("PANDA_COMMAND (a truncated or malformed lcmt_panda_command" in m
               for m in dirty[4])
    assert all("\n" not in m for m in dirty[4])


def _starved_before_it_diverged(folder, err: str) -> bool:
    """Whether a station that stopped with a diverged arm had been left without fresh
    commands: in the 100 ticks before, at least 20 held or damped (the control late on a
    loaded 2-core machine, or its commands displaced in the newest-wins queue). The paper
    arm, its light links driven by a torque held over gaps of up to 10 ms, is then lost the
    way a real arm would be stopped by its communication reflex (seen twice: held on most
    ticks from 0.06 s, |q'| past 1,000 rad/s at 0.27 and 0.73 s). A divergence under a
    steady command stream would be a fault, and fails."""
    if "the simulated robot diverged" not in err:
        return False
    mode = np.load(folder / "station.npz")["station_mode"][:, 0]
    return int((mode[-100:] != 0).sum()) >= 20


@pytest.mark.parametrize("lockstep", [True, pytest.param(False, marks=pytest.mark.serial)],
                         ids=["lockstep", "real_time"])
def test_bad_packets_from_a_third_process_never_stop_the_loop(tmp_path, lockstep):
    """Station and control in two processes over UDP (ttl=0); a third (this test) sends 20
    bad packets on each channel. Both finish with exit 0 (in real time, the control may stop
    on its watchdog instead), no traceback, and count no more than they were sent; in
    lockstep they count at least one each and the trajectory is the clean run's. A DrakeLcm
    subscription over UDP keeps one message between two handle calls (1 kHz, handled every
    5 ms: 207 of 1000 received; every 0.1 ms: all), so a bad packet next to a valid one on
    the same channel may displace it or be displaced: in real time a count may fall to 0
    (a clean-clone run: the station counted 0 of 20), which the timing decides, not the
    code; benchmarks/bad_packets_real_time.py measures it. The exact count is checked over
    memq:// (test_bad_packets_are_dropped_counted_and_said_once_per_kind), and lockstep
    stays exact because the station asks again for a displaced answer."""
    path, case = PAPER[0], "nominal"
    lcm = url()
    duration = 3.0
    # Real time as a robot's loop runs it (SCHED_FIFO, a CPU each) when the system allows.
    rt = not lockstep and realtime_available() and len(os.sched_getaffinity(0)) >= 2
    cpus = sorted(os.sched_getaffinity(0))[-2:]
    mode = [["--lockstep"]] * 2 if lockstep else \
        [["--realtime", "--cpu", c] if rt else [] for c in cpus]
    station = subprocess.Popen(cli("station", path, "--case", case, "--lcm", lcm, *mode[0],
                                   "--duration", duration + (0 if lockstep else 0.5),
                                   "--out", tmp_path / "station", "--quiet"),
                               cwd=REPO, stderr=subprocess.PIPE, text=True)
    control = subprocess.Popen(cli("control", path, "--case", case, "--lcm", lcm, *mode[1],
                                   "--duration", duration, "--out", tmp_path / "control",
                                   "--quiet"), cwd=REPO, stderr=subprocess.PIPE, text=True)
    try:
        sent = publish_bad_packets_during(lcm, [station, control])
        _, control_err = control.communicate(timeout=180)
        _, station_err = station.communicate(timeout=60)
    finally:
        station.kill()
        control.kill()
    for who, proc, err in (("control", control, control_err), ("station", station,
                                                                 station_err)):
        assert "Traceback" not in err, (who, err)
        if lockstep:
            assert proc.returncode == 0, (who, err)
        elif who == "control":  # real time on 2 shared cores: a 3-ms gap (a stall, or
            #     statuses displaced in the newest-wins queue) may trip the watchdog, which
            #     is its job (seen once in a full suite run)
            assert proc.returncode == 0 or (proc.returncode == 1 and "periods without a "
                                            "status" in err), (who, err)
        else:   # the station: its simulated arm may be lost only when starved of commands
            assert proc.returncode == 0 or (proc.returncode == 1 and _starved_before_it_diverged(
                tmp_path / "station", err)), (who, err)
    import json
    metrics = {who: json.loads((tmp_path / who / "metrics.json").read_text())
               for who in ("control", "station")}
    print(f"bad packets counted: control {metrics['control']['bad_packets']} of "
          f"{sent['PANDA_STATUS']}, station {metrics['station']['bad_packets']} of "
          f"{sent['PANDA_COMMAND']}")
    least = 1 if lockstep else 0            # real time: the timing decides (docstring)
    assert least <= metrics["control"]["bad_packets"] <= sent["PANDA_STATUS"]
    assert least <= metrics["station"]["bad_packets"] <= sent["PANDA_COMMAND"]
    for who, err, channel in (("control", control_err, "PANDA_STATUS"),
                              ("station", station_err, "PANDA_COMMAND")):
        said = f"dropped a bad packet on {channel}" in err
        assert said == (metrics[who]["bad_packets"] > 0), (who, err)   # said once it drops
    if lockstep:
        logged = np.load(tmp_path / "control" / "control.npz")
        r = run_case(scenario(path, case, duration))
        k = len(logged["t"])
        assert k >= 2900
        assert np.abs(logged["x"] - r["x"][:k]).max() <= 1e-9


def test_the_loop_counts_its_late_answers_and_the_statuses_the_robot_held_over():
    """metrics.json's ``late``: the answers that took longer than the period (sent after
    their cycle); ``held``: the periods whose status never came (the robot held a command)."""
    from drake_imp.apps.robot_io import latency_metrics
    from drake_imp.results.result import Result
    latency = np.array([0.0005, 0.0012, 0.002, 0.0009, 0.001])[:, None]
    missed = np.array([0, 0, 3, 0, 1])[:, None]
    r = Result(case="control", t=np.arange(5) * 1e-3,
               signals={"latency": latency, "missed": missed}, meta={"period": 1e-3})
    m = latency_metrics(r)
    assert m["late"] == 2 and m["held"] == 4 == m["missed_periods"] and m["ticks"] == 5
    # through the loop: lockstep in one process answers every status, none late by design
    s = scenario(PAPER[0], "nominal", 0.05)
    control, _ = lockstep_in_process(s)
    m = latency_metrics(control)
    assert m["held"] == 0 and m["ticks"] == 50 and 0 <= m["late"] <= 50


def test_over_udp_no_status_is_lost_to_a_packet_beside_it():
    """A burst on the status channel between two handle calls: a bad packet, then three
    statuses. The robot loop's LCM (open_lcm: lcm's queue, QUEUE deep) hands all four to
    the control in the order they came: the bad one dropped and counted, the three statuses
    kept (a DrakeLcm subscription over UDP keeps one message of such a burst, here the bad
    packet, and the statuses are lost)."""
    from drake_imp.apps.lcm_transport import QueuedLcm, open_lcm
    u = url()
    lcm = open_lcm(u)
    assert isinstance(lcm, QueuedLcm) and lcm.get_lcm_url() == u
    s = scenario(PAPER[0], "nominal", 0.05)
    control = RobotControl(s, "panda", lcm)
    publisher = DrakeLcm(u)
    q0 = np.asarray(s.robot.initial_positions)
    publisher.Publish("PANDA_STATUS", b"not a status")
    for k in (1, 2, 3):
        publisher.Publish("PANDA_STATUS", encode_status("panda", k * 1000, q0, np.zeros(8),
                                                        np.zeros(8)))
    deadline = time.monotonic() + 30.0
    while len(control.statuses) + control.bad.count < 4 and time.monotonic() < deadline:
        lcm.HandleSubscriptions(100)
    assert [utime for _, (utime, _, _) in control.statuses] == [1000, 2000, 3000]
    assert control.bad.count == 1
    # and publishing: a status through it reaches a DrakeLcm subscriber
    seen = []
    listener = DrakeLcm(u)
    listener.Subscribe("PANDA_COMMAND", seen.append)
    lcm.Publish("PANDA_COMMAND", b"x")
    deadline = time.monotonic() + 30.0
    while not seen and time.monotonic() < deadline:
        listener.HandleSubscriptions(100)
    assert seen == [b"x"]


@pytest.mark.parametrize("implementation", ["fused", "fast"])
def test_the_replica_is_corrected_by_the_torque_the_robot_reports(implementation):
    """controller.driver_model.measured (fr3_circle: franky's step limit, one cycle): at a
    tick k, sync_driver_model recomputes the replica's filtered torque after the command of
    tick k - 1 from the one the robot reports after tick k - 2 (a Franka's tau_J_d). Told
    what the replica itself predicted, it changes nothing; told otherwise, the replica is
    that value stepped through franky's step limit and libfranka's low-pass (by hand)."""
    s = scenario(REPO / "scenarios/fr3_circle.yaml", "proposed", 0.1)
    s.controller.driver_model.measured = True
    lcm = DrakeLcm("memq://")
    station = RobotStation(s, "panda", lcm, say=lambda *_: None)
    control = RobotControl(s, "panda", lcm, implementation=implementation,
                           warn=lambda *_: None)
    ctl, n = control.controller, control.n
    assert ctl.measured_driver_model()
    before = []
    for _ in range(40):
        station.publish_status()
        lcm.HandleSubscriptions(0)
        received, (utime, q, v) = control.statuses.pop()
        before.append(control.driver_replica_state().copy())     # after the command of k - 1
        control.handle(received, utime, q, v)
        lcm.HandleSubscriptions(0)
        station.step()
    x = control.driver_replica_state().copy()                      # after the last command
    sent = control.last_sent()
    assert np.abs(x[:n]).max() > 0.1
    control.sync_driver_model(before[-1][:n], sent)              # what it predicted
    np.testing.assert_allclose(control.driver_replica_state(), x, rtol=0, atol=1e-12)
    measured = before[-1][:n] + np.linspace(-2.0, 2.0, n)         # the robot did otherwise
    control.sync_driver_model(measured, sent)
    a = 1e-3 / (1e-3 + 1.0 / (2 * np.pi * 100.0))                 # libfranka's 100 Hz at 1 kHz
    step = np.minimum(np.maximum(sent, measured - 1.0), measured + 1.0)   # L T = 1 N m
    y = a * step + (1 - a) * measured
    np.testing.assert_allclose(control.driver_replica_state(), np.concatenate((y, y, y)),
                               rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="finite"):
        control.sync_driver_model(np.full(n, np.nan), sent)


def _hand_error(r) -> float:
    """Max |x - x_d| of the hand's position after the first second [m]."""
    after = r.t >= 1.0
    return float(np.linalg.norm((r["x"] - r["xd"])[after][:, :3], axis=1).max())


@pytest.mark.slow
def test_late_answers_cost_little_with_the_torque_the_station_reports():
    """The station's lockstep loop with answers planted late (5 % of the cycles at random,
    eight seeds: the station holds the robot's filtered torque for that cycle, as a Franka
    does, and applies the late command at the next). The station reports the torque that
    acted (joint_torque_desired); with controller.driver_model.measured the observers and
    the ISMC take it (stages.measured_correction). Median over the seeds: the proposed case
    within 20 % of its error with every answer on time, and its excess over on time at most
    half the replica's alone (not told). Measured: 1.10 x on time, excess 0.28 of the
    replica's (1.36 x). Eight seeds, as a single run's peak is chaotic in its details
    (docs/franka.md: a rounding-level change moves one seed's peak by up to 40 %)."""
    from drake_imp.apps.robot_io import LateAnswers

    def run(measured, late=None):
        s = scenario(REPO / "scenarios/fr3_circle.yaml", "proposed", 4.0)
        s.controller.driver_model.measured = measured
        r, _ = lockstep_in_process(s, late=late)
        assert r.meta["late_answers"] == (0 if late is None else
                                          pytest.approx(0.05 * 4000, rel=0.3))
        return _hand_error(r)
    on_time = run(False)
    assert run(True) == on_time                     # on time the robot says what it predicted
    seeds = [LateAnswers(1.5e-3, fraction=0.05, seed=k) for k in range(8)]
    told = np.median([run(True, late) for late in seeds])
    alone = np.median([run(False, late) for late in seeds])
    assert told <= 1.2 * on_time and told - on_time <= 0.5 * (alone - on_time), \
        (on_time, told, alone)


@pytest.mark.slow
@pytest.mark.parametrize("path, case", [
    (p.stem, c) for p in sorted((REPO / "scenarios").glob("fr3_*.yaml"))
    for c, s in load_experiment(p).cases.items() if s.controller.driver_model is not None])
def test_with_every_answer_on_time_measured_is_the_mirror(path, case):
    """controller.driver_model.measured on every Franka scenario in the station's lockstep
    loop, every answer on time: the station's report is what the replica predicts, so the
    run is the mirror's, bit for bit, until a reflex of the robot's stops it (then the robot
    did otherwise, and says so: fr3_joint_limit's unguarded case at 1.24 s)."""
    runs, stops = [], []
    for measured in (False, True):
        s = scenario(REPO / f"scenarios/{path}.yaml", case, 1.5)
        s.controller.driver_model.measured = measured
        control, station = lockstep_in_process(s)
        runs.append(control)
        stops.append((station.meta["reflex"] or {}).get("t", np.inf))
    assert stops[0] == stops[1]
    before = runs[0].t <= stops[0]
    assert before.sum() >= 1000
    for key in ("tau", "x", "d_hat", "s"):
        assert np.array_equal(runs[0][key][before], runs[1][key][before]), key


def test_the_loops_log_is_written_in_place_and_grows():
    """TickLog: each row a view into a preallocated block, a new block when one is full and
    the rows written never moved (a row handed out stays the log's row); array() is the
    rows written, in order, as a copy; a pending row is not the log's until counted."""
    from drake_imp.apps.robot_io import TickLog
    log = TickLog(3, block=4)
    assert log.last() is None and log.array().shape == (0, 3)
    rows = []
    for k in range(10):
        row = log.next_row()
        row[:] = (k, 2 * k, -k)
        rows.append(row)
    a = log.array()
    assert a.shape == (10, 3) and np.array_equal(a[:, 0], np.arange(10))
    assert np.array_equal(a[:, 1], 2 * np.arange(10)) and list(log.last()) == [9, 18, -9]
    rows[1][2] = 7.0                                # the first rows are still the log's
    assert log.array()[1, 2] == 7.0 and log.written()[1, 2] == 7.0
    a[0, 0] = 99.0
    assert log.array()[0, 0] == 0.0                 # a copy
    log.pending()[:] = 5.0                          # the next row, not counted
    assert log.rows == 10 and log.array().shape == (10, 3)
    log.count()
    assert log.rows == 11 and list(log.last()) == [5.0, 5.0, 5.0]
    assert log.written().shape == (11, 3) and np.array_equal(log.written()[:10], log.array()[:10])
