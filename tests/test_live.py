"""A live session driven headless through the Meshcat panel, as a person would drive it."""
import shutil

import matplotlib.image as mpimg
import numpy as np
import pytest
from conftest import REPO
from test_contact import task_inertia
from test_inspection import require

from drake_imp.apps.cli import main
from drake_imp.apps.live import LiveSession
from drake_imp.sim.scenario import load_experiment

PUSH = REPO / "scenarios/push_compliance.yaml"
K = 400.0


@pytest.fixture
def session():
    s = load_experiment(PUSH).cases["natural"]      # setpoint, DOB + ISMC, force aware
    sess = LiveSession.build(s, "natural", realtime_rate=0.0)
    yield sess
    sess.meshcat.Delete()


def test_a_measured_push_gives_like_the_impedance(session):
    p = session.panel
    session.set(p.amplitude, 30.0)
    session.advance(0.5)
    session.set(p.push["x"], 10.0)
    session.set(p.push["y"], 5.0)
    session.advance(2.0)
    r = session.result()
    L = task_inertia(session.scenario, r["q"][-1])
    expected = np.linalg.solve(L * K, [10.0, 5.0])
    np.testing.assert_allclose(r["x"][-1] - r["xd"][-1], expected, rtol=0.05)
    assert np.all(r["push"][-1, :2] == [10.0, 5.0])            # the control is logged


def test_switching_the_dob_off_and_on(session):
    p = session.panel
    session.set(p.amplitude, 30.0)
    session.advance(1.0)
    session.set(p.switches["dob"], 0.0)
    session.advance(2.0)
    session.set(p.switches["dob"], 1.0)
    session.advance(3.5)
    r = session.result()
    err = np.linalg.norm(r["x"] - r["xd"], axis=1)
    on = err[(r.t > 0.5) & (r.t < 1.0)].max()            # measured 9 um
    off = err[(r.t > 1.0) & (r.t < 2.0)].max()           # 220 mm
    back = err[(r.t > 3.0)].max()                        # 4 um: the impedance's own decay
    assert off >= 10 * on, (on, off)
    assert back <= 2 * on, (on, back)
    assert r["switches"][r.t < 1.0 - 0.02, 0].min() == 1 and r["switches"][
        (r.t > 1.02) & (r.t < 2.0), 0].max() == 0


def test_switching_the_ismc_on_causes_no_torque_jump(session):
    p = session.panel
    session.set(p.amplitude, 30.0)
    session.set(p.switches["ismc"], 0.0)
    session.advance(1.0)
    session.set(p.switches["ismc"], 1.0)
    session.advance(1.5)
    r = session.result()
    dtau = np.abs(np.diff(r["tau"], axis=0)).max(axis=1)
    t = r.t[1:]
    before = dtau[(t > 0.5) & (t < 1.0)].max()            # 0.027 N m per step (measured)
    switch = dtau[(t >= 1.0) & (t < 1.1)].max()            # 0.081: the first proportional step
    # The surface is re-seated at the switch, so the ISMC starts from s = 0 inside its
    # boundary layer: a first step of (d_max / phi) s2 ~ 0.6 m/s^2, not the d_max = 25 m/s^2
    # (tens of N m) an un-re-seated surface would start with.
    assert switch <= 5 * before and switch < 0.2, (before, switch)
    assert np.linalg.norm(r["u_ismc"][(r.t > 1.0) & (r.t < 1.02)], axis=1).max() < 0.1 * 25
    assert np.abs(r["u_ismc"][r.t < 1.0 - 0.02]).max() == 0      # it was off
    assert np.abs(r["s"][(r.t > 1.0) & (r.t < 1.0025)]).max() < 1e-3   # starts from s = 0


def test_changing_the_stiffness_changes_the_compliance(session):
    p = session.panel
    session.set(p.stiffness, 100.0)
    session.set(p.push["x"], 10.0)
    session.advance(2.5)
    r = session.result()
    L = task_inertia(session.scenario, r["q"][-1])
    np.testing.assert_allclose(r["x"][-1] - r["xd"][-1], np.linalg.solve(L * 100.0, [10, 0]),
                               rtol=0.05)
    assert r["impedance_gains"][-1, 0] == 100.0
    assert r["impedance_gains"][-1, 2] == pytest.approx(2 * 1.0 * 10.0)   # B = 2 zeta sqrt K


@pytest.mark.slow
def test_the_live_page_renders_in_headless_chromium(session):
    require("chromium")
    from browser import screenshot
    session.advance(0.2)
    shot = screenshot(session.meshcat.web_url(), frames=60)
    assert all(a.seconds <= 15.0 for a in shot.attempts)
    import io
    img = mpimg.imread(io.BytesIO(shot.png))[..., :3]
    assert img.std() > 0.05
    orange = (img[..., 0] > 0.8) & (img[..., 1] > 0.4) & (img[..., 1] < 0.8) & (img[..., 2] < 0.45)
    assert orange.sum() >= 60                                  # the arm's joints are drawn


def test_live_command_writes_the_session(tmp_path, capsys):
    out = tmp_path / "live"
    assert main(["live", str(PUSH), "--case", "natural", "--duration", "0.3", "--out",
                 str(out)]) == 0
    err = capsys.readouterr().err
    assert "http://" in err and "real-time factor" in err
    # Every step after the session that takes a while says what it writes, before it does.
    assert err.index("writing the figures (PNG)") < err.index("writing the 3-D replay") < \
        err.index("real-time factor"), err
    data = np.load(out / "natural.npz")
    for key in ("switches", "impedance_gains", "push", "push_measured", "joint_amplitude"):
        assert key in data.files
    assert (out / "metrics.json").exists() and (out / "natural.html").stat().st_size > 10_000
    assert main(["live", str(REPO / "scenarios/paper_fig2_3.yaml"), "--case", "nominal",
                 "--duration", "0.1", "--out", str(tmp_path / "x")]) == 2
    assert "needs a case with both" in capsys.readouterr().err
    shutil.rmtree(out)


def test_a_push_on_a_link_is_a_collision_and_the_arm_yields():
    """With a collision monitor the panel has a link push (link 6 of the paper's arm, no
    sensor): pushed at 0.5 s, the monitor detects it within one poll (10 ms) and a few ticks,
    the scene's trail turns red, and the joint DOB yields on the pushed link's joints while
    the hand keeps its task."""
    import copy

    from drake_imp.sim.schema import CollisionConfig
    s = copy.deepcopy(load_experiment(REPO / "scenarios/paper_fig2_3.yaml").cases[
        "proposed_bl"])
    s.controller.collision = CollisionConfig(thresholds=[30.0])
    sess = LiveSession.build(s, "proposed_bl", realtime_rate=0.0)
    try:
        p = sess.panel
        sess.set(p.amplitude, 0.0)          # the push alone (docs/collision.md: under 500
        sess.advance(0.5)                   # N m the null space needs its joint DOB)
        sess.set(p.link_push["y"], 300.0)
        sess.advance(1.0)
        r = sess.result()
    finally:
        sess.meshcat.Delete()
    flag = r["collision"][:, 0] > 0.5
    assert not flag[r.t < 0.5].any()
    pushed = r.t[np.argmax(r["link_push"][:, 1] > 0)]
    assert 0.5 <= pushed <= 0.52
    detected = r.t[np.argmax(flag)]
    assert flag.any() and detected - pushed <= 0.010, (pushed, detected)
    k = int(np.argmax(flag)) + 30
    assert r["collision_joints"][k, :6].any() and not r["collision_joints"][k, 6:].any()
    assert r["reaction"][k, 4:10][r["collision_joints"][k, :6] > 0.5].max() < 0.1
    err = np.linalg.norm(r["x"] - r["xd"], axis=1)
    assert err[r.t > 0.6].max() < 0.05
