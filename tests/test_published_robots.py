"""Published robots (example-robot-data) as a new user meets them: each works, or is refused
at load with one line naming the file, the key and the cause."""
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO

from drake_imp.sim.robot import RobotDescription, example_robot_data_root, make_model_plant
from drake_imp.sim.scenario import ScenarioError, load_experiment
from drake_imp.sim.simulate import run_case

needs_erd = pytest.mark.skipif(example_robot_data_root() is None,
                               reason="example-robot-data is not installed")
ERD = "package://example-robot-data/robots"
OMEGA = 20.0


def step_deviation(r, step) -> float:
    """max |e - e_ideal| [m] of a step from rest: e_ideal = -step (1 + w t) exp(-w t), on the
    position axes (the first len(step))."""
    k = len(step)
    e = r["x"][:, :k] - r["xd"][:, :k]
    ideal = np.outer((1 + OMEGA * r.t) * np.exp(-OMEGA * r.t), -np.asarray(step))
    return float(np.linalg.norm(e - ideal, axis=1).max())


def cli(*args, cwd=REPO):
    return subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=300)


@needs_erd
def test_so101_holds_a_2cm_step_with_its_actuators_declared_in_reverse():
    exp = load_experiment(REPO / "scenarios/so101_step.yaml")
    plant = make_model_plant(RobotDescription(exp.cases["nominal"].robot.urdf))
    B = plant.MakeActuationMatrix()
    np.testing.assert_array_equal(B, np.eye(6)[:, ::-1])        # gripper first: a reversal
    runs = {c: run_case(s, c) for c, s in exp.cases.items()}
    step = [0.02, 0.0, 0.0]
    # Measured: nominal 0.125 mm, proposed 0.38 mm under 0.5 N m at every joint; impedance
    # 166 mm (the disturbance is large for this light arm).
    assert step_deviation(runs["nominal"], step) < 1e-3
    assert step_deviation(runs["proposed"], step) < 1e-3
    assert step_deviation(runs["impedance"], step) > 1e-2
    for c in ("nominal", "proposed"):
        assert np.linalg.norm(runs[c]["x"][-1] - runs[c]["xd"][-1]) < 1e-3


@needs_erd
@pytest.mark.slow
def test_talos_left_hand_holds_a_2cm_step_with_29_joints_in_the_null_space():
    exp = load_experiment(REPO / "scenarios/talos_left_hand.yaml")
    runs = {c: run_case(s, c) for c, s in exp.cases.items()}
    nominal = runs["nominal"]
    assert nominal.meta["n"] == 32
    assert any("<mimic> tag of 12 fixed joint" in n for n in nominal.meta["notices"])
    step = [0.02, 0.0, 0.0]
    for case in ("nominal", "proposed", "proposed_6d", "nominal_6d"):
        assert step_deviation(runs[case], step) < 1e-3, case      # measured 0.12 mm
    assert step_deviation(runs["impedance"], step) > 2e-3           # measured 3.8 mm
    # 6-D: the hand's orientation is held to within 0.1 mrad by the proposed controller
    # (measured 0.018 mrad) under the disturbance; the undisturbed nominal moves 2.3 mrad
    # (the grippers' URDF damping, too high to compensate at 1 kHz, acts on it unseen).
    rot = runs["proposed_6d"]["x"][:, 3:] - runs["proposed_6d"]["xd"][:, 3:]
    assert np.abs(rot).max() < 1e-4


@needs_erd
def test_kinova_urdf_error_is_one_line_with_the_users_line_number(tmp_path):
    """With urdf_strict (Drake's parser as it is); the lenient default mends it."""
    f = tmp_path / "kinova.yaml"
    f.write_text(f"robot: {{urdf: '{ERD}/kinova_description/robots/kinova.urdf', "
                 f"end_effector_frame: j2s6s200_end_effector, gravity: [0, 0, -9.81], "
                 f"urdf_strict: true}}\n"
                 f"controller: {{task_axes: [x, y, z]}}\n")
    out = cli("run", f, "--out", tmp_path / "out", "--duration", 0.1)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr
    assert "robot.urdf:" in lines[0] and "kinova.urdf:353:" in lines[0]     # the file's line
    assert "Material 'carbon_fiber' was previously defined" in lines[0]
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_a_urdf_without_joints_is_refused_with_one_line(tmp_path):
    urdf = tmp_path / "block.urdf"
    urdf.write_text('<robot name="block"><link name="base"><inertial><mass value="1"/>'
                    '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>'
                    '</link></robot>')
    f = tmp_path / "block.yaml"
    f.write_text(f"robot: {{urdf: {urdf}, end_effector_frame: base}}\n")
    out = cli("run", f, "--out", tmp_path / "out")
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1
    assert "robot.urdf: block.urdf has no joint to control" in out.stderr
    assert "Traceback" not in out.stderr


def arm_text(extra: str = "", robot: str = "", controller: str = "") -> str:
    return (f"duration: 0.2\nrobot: {{urdf: models/planar_8link.urdf{robot}}}\n"
            f"controller: {{task_axes: [x, y]{controller}}}\n{extra}")


@pytest.mark.parametrize("text, expected", [
    # The end effector on a link no joint moves.
    (arm_text(robot=", end_effector_frame: base"),
     "robot.end_effector_frame: no joint moves frame 'base'"),
    # A planar arm asked to move out of its plane.
    (arm_text(controller=", task_axes: [x, y, z]").replace("task_axes: [x, y], ", ""),
     "controller.task_axes: no joint moves 'ee' along z at q0"),
    # A stretched-out arm (at 45 degrees): the task Jacobian at q0 is singular.
    (arm_text(robot=", initial_positions: [0.785, 0, 0, 0, 0, 0, 0, 0]"),
     "robot.initial_positions: the task Jacobian at q0 has rank < 2"),
    # Strict hydroelastic with only point-contact materials.
    (arm_text("plant_config: {time_step: 0.001, contact_model: hydroelastic}\n",
              robot=", tool: {radius: 0.05}"),
     "plant_config.contact_model: hydroelastic (strict) needs hydroelastic properties"),
])
def test_load_time_refusals_name_the_key_and_the_cause(text, expected):
    with pytest.raises(ScenarioError) as info:
        load_experiment(text=text, base_dir=REPO)
    assert expected in str(info.value) and "\n" not in str(info.value)


def test_singular_mass_matrix_is_refused_naming_the_joint(tmp_path):
    """A link without mass or inertia (as icub's neck at q0: smallest eigenvalue 2e-17)."""
    from drake_imp.sim.models import paper_arm_urdf
    text = paper_arm_urdf()
    start = text.index('<link name="link8">')
    stop = text.index("</inertial>", start) + len("</inertial>")
    urdf = tmp_path / "massless_tip.urdf"
    urdf.write_text(text[:start] + '<link name="link8">' + text[stop:])
    with pytest.raises(ScenarioError) as info:
        load_experiment(text=f"robot: {{urdf: {urdf}}}\n")
    msg = str(info.value)
    assert "robot.urdf: the mass matrix is singular at q0" in msg and "joint8" in msg


@needs_erd
def test_icub_singular_mass_matrix_names_the_neck():
    with pytest.raises(ScenarioError) as info:
        load_experiment(text=f"robot: {{urdf: '{ERD}/icub_description/robots/icub.urdf', "
                             f"end_effector_frame: r_hand, gravity: [0, 0, -9.81], "
                             f"initial_positions: {{l_elbow: 0.5, r_elbow: 0.5}}}}\n"
                             f"controller: {{task_axes: [x, z]}}\n")
    assert "mass matrix is singular at q0" in str(info.value) and "neck_yaw" in str(info.value)
    with pytest.raises(ScenarioError) as info:          # all zero: the elbows' limits first
        load_experiment(text=f"robot: {{urdf: '{ERD}/icub_description/robots/icub.urdf', "
                             f"end_effector_frame: r_hand, gravity: [0, 0, -9.81], "
                             f"initial_positions: {{}}}}\ncontroller: {{task_axes: [x, z]}}\n")
    assert "joint 'l_elbow' at 0 is outside its position limits" in str(info.value)


def test_posture_gain_advice_is_a_setting_that_loads():
    """The refusal suggests natural_frequency gains; the suggestion passes the bound."""
    text = arm_text(controller=", nullspace: {natural_frequency: 2000.0}")
    with pytest.raises(ScenarioError) as info:
        load_experiment(text=text, base_dir=REPO)
    msg = str(info.value)
    assert "controller.nullspace.natural_frequency" in msg and ">= 2" in msg
    suggestion = msg[msg.index("nullspace: {") + len("nullspace: "):msg.index("}") + 1]
    assert "2000" not in suggestion
    load_experiment(text=arm_text(controller=f", nullspace: {suggestion}"), base_dir=REPO)


@needs_erd
def test_pinned_joints_are_reported():
    """The double pendulum's placeholder limits pin it under urdf_strict (the lenient default
    reads them as no limit: test_lenient_urdf)."""
    from drake_imp.sim.robot import load_model_info
    info = load_model_info(RobotDescription(
        f"{ERD}/double_pendulum_description/urdf/double_pendulum.urdf", strict=True))
    assert any("lower = upper pin joint1 (at 0), joint2 (at 0)" in n
               for n in info.robot.notices)


@needs_erd
@pytest.mark.slow
def test_kinova_runs_with_the_lenient_pass_and_says_what_it_mended(tmp_path):
    f = tmp_path / "kinova.yaml"
    f.write_text(f"robot: {{urdf: '{ERD}/kinova_description/robots/kinova.urdf', "
                 f"end_effector_frame: j2s6s200_end_effector, gravity: [0, 0, -9.81], "
                 f"initial_positions: {{j2s6s200_joint_2: 2.6, j2s6s200_joint_3: 1.2, "
                 f"j2s6s200_joint_5: 1.5}}}}\n"
                 f"controller: {{task_axes: [x, y, z], nullspace: {{natural_frequency: 5}}}}\n"
                 f"reference: {{type: setpoint, position: 0.3}}\n")
    out = cli("run", f, "--out", tmp_path / "out", "--duration", 0.05)
    assert out.returncode == 0, out.stderr
    notes = [line for line in out.stderr.splitlines() if line.startswith("note:")]
    assert any("kinova.urdf:353: material 'carbon_fiber' defined again" in n for n in notes)
    assert (tmp_path / "out" / "metrics.json").is_file()


def test_a_q0_outside_a_joints_limits_is_refused_at_load(tmp_path):
    """kinova's joint 5 starts at 0.524 rad (its URDF <limit lower>): a q0 of 0.1 there, which
    a discrete plant throws back at t = 0, is refused in one line naming the joint, the value
    and the limits."""
    f = tmp_path / "kinova.yaml"
    f.write_text(f"robot: {{urdf: '{ERD}/kinova_description/robots/kinova.urdf', "
                 f"end_effector_frame: j2s6s200_end_effector, gravity: [0, 0, -9.81], "
                 f"initial_positions: {{j2s6s200_joint_2: 2.6, j2s6s200_joint_3: 1.2, "
                 f"j2s6s200_joint_5: 0.1}}}}\n"
                 f"controller: {{task_axes: [x, y, z], nullspace: {{natural_frequency: 5}}}}\n"
                 f"reference: {{type: setpoint, position: 0.3}}\n")
    out = cli("run", f, "--out", tmp_path / "out", "--duration", 0.05)
    lines = [ln for ln in out.stderr.splitlines() if not ln.startswith("note:")]
    assert out.returncode == 2 and len(lines) == 1, out.stderr
    assert "robot.initial_positions: joint 'j2s6s200_joint_5' at 0.1 is outside its position " \
           "limits [0.523599, 5.75959]" in lines[0], lines[0]


def test_per_joint_keys_take_a_joint_mapping():
    as_list = load_experiment(text=arm_text(
        "disturbance: {type: sinusoid, amplitude: [0, 0, 5, 0, 0, 0, 0, 7]}\n",
        robot=", initial_positions: [-2.7, 0.7, 0.8, 0.8, 0.8, 0.8, 0.8, 0.8]",
        controller=", torque_limits: [50, 50, 50, 50, 50, 50, 50, 9]"), base_dir=REPO)
    as_map = load_experiment(text=arm_text(
        "disturbance: {type: sinusoid, amplitude: {joint3: 5, joint8: 7}}\n",
        robot=", initial_positions: {joint1: -2.7, joint2: 0.7, joint3: 0.8, joint4: 0.8, "
              "joint5: 0.8, joint6: 0.8, joint7: 0.8, joint8: 0.8}",
        controller=", torque_limits: [50, 50, 50, 50, 50, 50, 50, 9]"), base_dir=REPO)
    a, b = as_list.cases["main"], as_map.cases["main"]
    assert a.robot.initial_positions == b.robot.initial_positions
    assert a.disturbance[0].amplitude == b.disturbance[0].amplitude
    with pytest.raises(ScenarioError, match=r"robot.initial_positions.joint9: no joint named "
                                            r"'joint9' \(joints, in velocity order: joint1"):
        load_experiment(text=arm_text(robot=", initial_positions: {joint9: 1.0}"),
                        base_dir=REPO)
    with pytest.raises(ScenarioError, match="controller.nullspace.stiffness: a mapping must "
                                            "name every joint; missing: joint2"):
        load_experiment(text=arm_text(controller=", nullspace: {stiffness: {joint1: 5}}"),
                        base_dir=REPO)


def test_length_errors_say_the_order_they_read():
    with pytest.raises(ScenarioError) as info:
        load_experiment(text=arm_text(controller=", torque_limits: [1, 2]"), base_dir=REPO)
    assert "Drake's velocity order (joint1, joint2, joint3" in str(info.value)


def test_a_case_that_raises_during_the_run_is_failed_not_diverged():
    from pydrake.systems.framework import LeafSystem

    from drake_imp.sim.simulate import SimulationDiverged, SimulationFailed

    class Fuse(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclarePeriodicPublishEvent(0.05, 0.05, self.blow)

        def blow(self, context):
            raise RuntimeError("a fuse went")

    def add_fuse(builder, plant, scene_graph, systems):
        return {"fuse": builder.AddSystem(Fuse())}

    exp = load_experiment(text="duration: 0.2\n")
    with pytest.raises(SimulationFailed) as info:
        run_case(exp.cases["main"], "main", add_ons=[add_fuse])
    assert not isinstance(info.value, SimulationDiverged) and info.value.status == "failed"
    assert "case 'main' failed at t = 0.0" in str(info.value) and "a fuse went" in str(info.value)


@pytest.mark.parametrize("text", [
    arm_text(robot=", end_effector_frame: base"),
    arm_text(robot=", initial_positions: [0.785, 0, 0, 0, 0, 0, 0, 0]"),
    arm_text("plant_config: {time_step: 0.001, contact_model: hydroelastic}\n",
             robot=", tool: {radius: 0.05}"),
    arm_text(robot=", locked_joints: {joint8: .nan}"),
    arm_text(robot=", tool: {radius: .inf}"),
    arm_text("environment: [{}]\n", robot=", tool: {radius: 0.05}"),
    arm_text(controller=", nullspace: {natural_frequency: 2000.0}"),
], ids=["ee_unmoved", "rank", "strict_hydroelastic", "nan_lock", "inf_radius", "empty_object",
        "posture_gains"])
def test_each_refusal_is_exit_2_one_line_no_results(tmp_path, capsys, text):
    from drake_imp.apps.cli import main
    f = tmp_path / "bad.yaml"
    f.write_text(text.replace("models/planar_8link.urdf", str(REPO / "models/planar_8link.urdf")))
    out = tmp_path / "out"
    assert main(["run", str(f), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"drake-imp: error: {f}: ")
    assert not out.exists() or not any(out.iterdir())


def test_a_singular_mass_matrix_is_exit_2_one_line_no_results(tmp_path, capsys):
    from drake_imp.apps.cli import main
    from drake_imp.sim.models import paper_arm_urdf
    text = paper_arm_urdf()
    start = text.index('<link name="link8">')
    stop = text.index("</inertial>", start) + len("</inertial>")
    urdf = tmp_path / "massless_tip.urdf"
    urdf.write_text(text[:start] + '<link name="link8">' + text[stop:])
    f = tmp_path / "bad.yaml"
    f.write_text(f"robot: {{urdf: {urdf}}}\n")
    out = tmp_path / "out"
    assert main(["run", str(f), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "mass matrix is singular at q0" in err[0] and "joint8" in err[0]
    assert not out.exists() or not any(out.iterdir())
