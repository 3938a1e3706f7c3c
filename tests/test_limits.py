"""What a robot enforces, reported by every run: the margin to the joints' position limits
(against the URDF's <limit> read independently) and the command's rate over the driver's."""
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from conftest import REPO

from drake_imp.results.metrics import case_metrics
from drake_imp.sim.robot import example_robot_data_root
from drake_imp.sim.scenario import load_experiment
from drake_imp.sim.simulate import run_case

needs_erd = pytest.mark.skipif(example_robot_data_root() is None,
                               reason="needs example-robot-data")


@needs_erd
def test_the_margin_to_the_position_limits_against_the_urdf():
    s = load_experiment(REPO / "scenarios" / "panda_circle_franka.yaml",
                        duration=0.3).cases["proposed_aware"]
    r = run_case(s, "proposed_aware", implementation="fused")
    m = case_metrics(r)
    urdf = ET.parse(str(example_robot_data_root() / "robots" / "panda_description" / "urdf" /
                        "panda_collision.urdf")).getroot()
    limits = {j.get("name"): (float(j.find("limit").get("lower")),
                              float(j.find("limit").get("upper")))
              for j in urdf.findall("joint") if j.get("type") == "revolute"}
    names = r.meta["joint_names"]
    margins = {name: min((r["q"][:, i] - limits[name][0]).min(),
                         (limits[name][1] - r["q"][:, i]).min())
               for i, name in enumerate(names)}
    closest = min(margins, key=margins.get)
    assert m["position_margin_joint"] == closest
    assert m["min_position_margin_rad"] == pytest.approx(margins[closest], abs=1e-12)
    assert 0.0 < m["min_position_margin_rad"] < 1.0        # measured 0.673 rad
    peak = np.abs(np.diff(r["tau"], axis=0)).max() / s.controller.period
    assert m["peak_torque_rate_ratio"] == pytest.approx(peak / 1000.0, rel=1e-12)
    assert m["peak_torque_rate_ratio"] <= 1.0 + 1e-9      # limit_command holds it


def test_a_continuous_joint_has_no_position_margin():
    """The paper's arm has continuous joints (no <limit>): no margin is reported."""
    s = load_experiment(REPO / "scenarios" / "paper_fig2_3.yaml", duration=0.05).cases["nominal"]
    assert "min_position_margin_rad" not in case_metrics(run_case(s, "nominal"))
