"""Diagram drawing, inspection, figures and the Meshcat replay."""
import json
import os
import shutil
import xml.etree.ElementTree as ET

import matplotlib.image as mpimg
import numpy as np
import pytest
from browser import screenshot
from conftest import REPO
from pydrake.systems.framework import Diagram

from drake_imp.apps.cli import main
from drake_imp.sim.diagram import build_diagram
from drake_imp.sim.scenario import load_experiment

IN_CI = os.environ.get("CI") == "true"
PAPER = REPO / "scenarios/paper_fig2_3.yaml"


def require(program: str):
    """Skip locally when a Debian program is missing; in CI (which installs it) fail."""
    if shutil.which(program) is None:
        if IN_CI:
            pytest.fail(f"{program} is not installed in CI (tools/install_sysdeps.sh)")
        pytest.skip(f"{program} not installed (apt-get install {program}); CI runs this")


def test_graph_svg_is_valid_and_names_every_system(tmp_path, capsys):
    require("dot")
    out = tmp_path / "d.svg"
    assert main(["graph", str(PAPER), "--case", "proposed", "-o", str(out)]) == 0
    root = ET.parse(out).getroot()                      # valid XML
    assert root.tag.endswith("svg")
    text = "".join(root.itertext())
    loop = build_diagram(load_experiment(PAPER).cases["proposed"])
    for system in loop.diagram.GetSystems():
        assert f"name={system.get_name()}" in text, system.get_name()
    # The controller is drawn as one subsystem with its blocks inside it.
    assert "RobustImpedanceController" in text
    for block in loop.controller.GetSystems():
        assert f"name={block.get_name()}" in text, block.get_name()


def test_graph_without_graphviz_says_so(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    code = main(["graph", str(PAPER), "-o", str(tmp_path / "d.svg")])
    err = capsys.readouterr().err
    assert code == 1 and "graphviz" in err and "Traceback" not in err
    assert not (tmp_path / "d.svg").exists()


def test_inspect_lists_exactly_the_diagram_ports(capsys):
    assert main(["inspect", str(PAPER), "--case", "proposed", "--json"]) == 0
    desc = json.loads(capsys.readouterr().out)
    loop = build_diagram(load_experiment(PAPER).cases["proposed"])
    systems = {s["name"]: s for s in desc["systems"]}
    everything = {s.get_name(): s for s in loop.diagram.GetSystems()}
    for parent in loop.diagram.GetSystems():         # nested diagrams: one level expanded
        if isinstance(parent, Diagram):
            everything.update({f"{parent.get_name()}/{s.get_name()}": s
                               for s in parent.GetSystems()})
    assert set(systems) == set(everything)
    for name, system in everything.items():
        d = systems[name]
        assert [p["name"] for p in d["inputs"]] == [
            system.get_input_port(i).get_name() for i in range(system.num_input_ports())]
        assert [p["name"] for p in d["outputs"]] == [
            system.get_output_port(i).get_name() for i in range(system.num_output_ports())]
    assert len(desc["connections"]) == len(loop.diagram.connection_map()) + sum(
        len(p.connection_map()) for p in loop.diagram.GetSystems() if isinstance(p, Diagram))
    dob = systems["controller/dob"]
    assert {"name": "disturbance_estimate", "kind": "vector", "size": 2} in dob["outputs"]
    assert dob["discrete_state_groups"] == [2 * 2 + 2 + 2]       # xi (r m) + v_prev + u_prev
    assert dob["periodic_events"][0]["period_s"] == pytest.approx(0.001)
    assert systems["controller/task_model"]["outputs"][2] == {"name": "task_dynamics",
                                                    "kind": "abstract", "size": None}
    wiring = {f"{c['from']} -> {c['to']}" for c in desc["connections"]}
    assert "controller/u_sum.sum -> controller/dob.u_applied" in wiring
    assert "plant.state -> controller.estimated_state" in wiring


def test_inspect_text(capsys):
    assert main(["inspect", str(PAPER)]) == 0
    out = capsys.readouterr().out
    assert "task_space_actuator" in out and "connections:" in out


def test_every_figure_is_written_for_a_short_run(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", str(PAPER), "--duration", "0.3", "--out", str(out), "--quiet"]) == 0
    for name in ("axis_x", "axis_y", "path", "deviation", "torques", "dob_estimate"):
        img = mpimg.imread(out / f"{name}.png")
        assert img.shape[0] > 200 and img.shape[1] > 300, name
        assert img[..., :3].std() > 0.01, name                 # not a blank canvas
    if shutil.which("dot"):
        ET.parse(out / "diagram.svg")


def test_progress_is_shown_and_quiet_silences_it(tmp_path, capsys):
    f = tmp_path / "e.yaml"
    f.write_text("duration: 0.2\n")
    assert main(["run", str(f), "--out", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err
    assert "0.20 / 0.20 s simulated (100%)" in err and "real time" in err
    assert main(["run", str(f), "--out", str(tmp_path / "b"), "--quiet"]) == 0
    assert "simulated" not in capsys.readouterr().err


@pytest.mark.slow
def test_meshcat_replay_renders_in_headless_chromium(tmp_path, capsys):
    require("chromium")
    out = tmp_path / "r"
    assert main(["run", str(PAPER), "--case", "proposed", "--duration", "0.5", "--meshcat",
                 "--out", str(out), "--quiet"]) == 0
    html = out / "proposed.html"
    assert html.stat().st_size > 10_000
    shot = screenshot(html.as_uri(), log_path=tmp_path / "chromium.log")
    for a in shot.attempts:
        print(f"browser attempt {a.seconds:.2f} s: {a.outcome}")
    assert all(a.seconds <= 15.0 for a in shot.attempts), shot.attempts
    (tmp_path / "shot.png").write_bytes(shot.png)
    img = mpimg.imread(tmp_path / "shot.png")[..., :3]
    assert img.shape[:2] == (600, 800)
    # Not blank: many distinct colours and real contrast (the arm, the joints, the grid) ...
    assert img.std() > 0.05
    assert len(np.unique((img * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 200
    # ... and the arm itself: the URDF's orange joint spheres (rgba 0.9 0.5 0.1) are drawn.
    orange = (img[..., 0] > 0.8) & (img[..., 1] > 0.4) & (img[..., 1] < 0.8) & (img[..., 2] < 0.45)
    assert orange.sum() >= 30, f"{orange.sum()} joint-coloured pixels"
