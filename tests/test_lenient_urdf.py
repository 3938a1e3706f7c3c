"""The lenient URDF pass: authoring slips that ROS tools accept and Drake's strict parser
refuses are mended in place, with one notice per kind of fix naming file and line; with
``robot.urdf_strict: true`` each is refused exactly as before. Checked on URDFs written here
(which geometry SceneGraph holds, which limits the joints get, the line a later error names)
and on the example-robot-data files that needed it (each then holds a 2 cm step)."""
import subprocess
import sys

import numpy as np
import pytest
import yaml
from conftest import REPO
from pydrake.geometry import Role
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder

from drake_imp.sim.robot import (
    RobotDescription,
    RobotModelError,
    example_robot_data_root,
    load_model_info,
    make_model_plant,
    parse_robot,
)
from drake_imp.sim.scenario import load_experiment
from drake_imp.sim.simulate import run_case

needs_erd = pytest.mark.skipif(example_robot_data_root() is None,
                               reason="example-robot-data is not installed")
ERD = "package://example-robot-data/robots"
INERTIAL = ('<inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" '
            'ixz="0" iyz="0"/></inertial>')


def arm(body: str = "", joint_extra: str = "", tail: str = "", name: str = ' name="arm"',
        limit: str = '<limit lower="-3" upper="3" effort="10" velocity="5"/>') -> str:
    """A 1-joint arm, one element a line: line numbers below are counted in this text."""
    return "\n".join([
        '<?xml version="1.0"?>',                                    # 1
        f'<robot{name}>',                                           # 2
        '  <link name="base"/>',                                    # 3
        f'  <link name="link1">{INERTIAL}',                         # 4
        body,                                                       # 5
        '  </link>',                                                # 6
        '  <joint name="j1" type="revolute">',                      # 7
        '    <parent link="base"/><child link="link1"/><axis xyz="0 0 1"/>',   # 8
        f'    {limit}',                                             # 9
        f'    {joint_extra}',                                       # 10
        '  </joint>',                                               # 11
        tail,                                                       # 12
        '</robot>', ""])


def parse(tmp_path, text: str, file: str = "arm.urdf", geometry: bool = True, **kw):
    """(plant, scene_graph or None, RobotInfo) of the text written to ``file``."""
    path = tmp_path / file
    path.write_text(text)
    if geometry:
        plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0), DiagramBuilder())
    else:
        plant, sg = MultibodyPlant(0.0), None
    info = parse_robot(plant, RobotDescription(str(path), **kw), sg)
    return plant, sg, info


def diffuse(plant, sg, body: str = "link1"):
    """The diffuse RGBA of each illustration geometry of ``body``."""
    inspector = sg.model_inspector()
    out = []
    for gid in plant.GetVisualGeometriesForBody(plant.GetBodyByName(body)):
        props = inspector.GetIllustrationProperties(gid)
        if props is not None and props.HasProperty("phong", "diffuse"):
            out.append(tuple(np.round(props.GetProperty("phong", "diffuse").rgba, 3)))
    return out


def one(notices, needle: str) -> str:
    hits = [n for n in notices if needle in n]
    assert len(hits) == 1, notices
    return hits[0]


BOX = '<geometry><box size="0.1 0.1 0.1"/></geometry>'


def test_a_material_defined_twice_keeps_its_first_definition(tmp_path):
    text = arm(body=f'  <visual>{BOX}<material name="m"><color rgba="1 0 0 1"/></material>'
               f'</visual><visual>{BOX}<material name="m"><color rgba="0 0 1 1"/></material>'
               f'</visual>')
    plant, sg, info = parse(tmp_path, text)
    assert one(info.notices, "material 'm'").startswith("arm.urdf:5: material 'm' defined "
                                                        "again, differently")
    assert diffuse(plant, sg) == [(1, 0, 0, 1), (1, 0, 0, 1)]       # the first one, twice
    with pytest.raises(RobotModelError, match=r"arm.urdf:5: error: Material 'm' was "
                                              r"previously defined"):
        parse(tmp_path, text, strict=True)


def test_a_top_level_material_is_the_first_definition_as_drake_reads_it(tmp_path):
    """Drake reads the robot's own <material> tags before the links' (so does the pass)."""
    text = arm(body=f'  <visual>{BOX}<material name="m"><color rgba="0 1 0 1"/></material>'
               f'</visual>', tail='  <material name="m"><color rgba="1 1 0 1"/></material>')
    plant, sg, info = parse(tmp_path, text)
    assert one(info.notices, "material 'm'").startswith("arm.urdf:5: ")
    assert diffuse(plant, sg) == [(1, 1, 0, 1)]


def test_the_same_material_twice_is_no_fix(tmp_path):
    text = arm(body=f'  <visual>{BOX}<material name="m"><color rgba="1 0 0 1"/></material>'
               f'</visual><visual>{BOX}<material name="m"><color rgba="1 0 0 1.0"/>'
               f'</material></visual>')
    _, _, info = parse(tmp_path, text)
    assert info.notices == []


def test_a_material_used_but_never_defined_is_a_neutral_grey(tmp_path):
    text = arm(body=f'  <visual>{BOX}<material name="FlatBlack"/></visual>')
    plant, sg, info = parse(tmp_path, text)
    assert one(info.notices, "FlatBlack") == ("arm.urdf:5: material 'FlatBlack' used but "
                                             "never defined: a neutral grey")
    assert diffuse(plant, sg) == [(0.6, 0.6, 0.6, 1)]
    with pytest.raises(RobotModelError, match="arm.urdf:5: error: Material 'FlatBlack' not "
                                              "previously defined"):
        parse(tmp_path, text, strict=True)


def test_a_missing_mesh_loses_its_visual_and_its_collision(tmp_path):
    (tmp_path / "there.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n"
                                        "f 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    text = arm(body='  <visual><geometry><mesh filename="file:///nowhere/gone.obj"/></geometry>'
               '</visual><visual><geometry><mesh filename="there.obj"/></geometry></visual>'
               '<collision><geometry><mesh filename="gone.obj"/></geometry></collision>'
               f'<collision>{BOX}</collision>')
    plant, sg, info = parse(tmp_path, text)
    assert one(info.notices, "its <visual>") == (
        "arm.urdf:5: mesh 'file:///nowhere/gone.obj' not found: its <visual> dropped")
    assert one(info.notices, "its <collision>").startswith(
        "arm.urdf:5: mesh 'gone.obj' not found: its <collision> dropped")
    body = plant.GetBodyByName("link1")
    assert len(plant.GetVisualGeometriesForBody(body)) == 1          # there.obj is kept
    assert len(plant.GetCollisionGeometriesForBody(body)) == 1       # the box is kept
    inspector = sg.model_inspector()
    kept = plant.GetVisualGeometriesForBody(body)[0]
    assert inspector.GetShape(kept).source().path().name == "there.obj"
    assert inspector.GetProperties(kept, Role.kIllustration) is not None
    # The scenario collides with the links: a missing collision mesh is refused.
    with pytest.raises(RobotModelError) as e:
        parse(tmp_path, text, link_collision=True)
    assert str(e.value).startswith(f"urdf: {tmp_path / 'arm.urdf'}:5: collision mesh "
                                   f"'gone.obj' of link 'link1' not found, and "
                                   f"robot.collision: links needs it")
    with pytest.raises(RobotModelError, match=r"arm.urdf:5: error: URI 'file:///nowhere/"
                                              r"gone.obj' resolved to"):
        parse(tmp_path, text, strict=True)


def test_a_visual_dropped_for_its_mesh_keeps_the_material_it_defined(tmp_path):
    """A later visual that only names the material gets the dropped one's colour."""
    text = arm(body='  <visual><geometry><mesh filename="gone.obj"/></geometry>'
               '<material name="grey"><color rgba="0.2 0.3 0.4 1"/></material></visual>'
               f'<visual>{BOX}<material name="grey"/></visual>')
    plant, sg, info = parse(tmp_path, text)
    assert diffuse(plant, sg) == [(0.2, 0.3, 0.4, 1)]
    assert not any("FlatBlack" in n or "neutral" in n for n in info.notices)


def test_triple_slash_package_uris_are_read_as_package_uris(tmp_path):
    pkg = tmp_path / "my_pkg"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "package.xml").write_text('<?xml version="1.0"?><package format="2"><name>my_pkg'
                                     '</name><version>0.0.0</version></package>')
    (pkg / "meshes" / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    text = arm(body='  <visual><geometry><mesh filename="package:///my_pkg/meshes/m.obj"/>'
               '</geometry></visual>')
    plant, sg, info = parse(tmp_path, text, packages={"my_pkg": str(pkg)})
    assert one(info.notices, "package:///") == ("arm.urdf:5: read 'package:///' as "
                                               "'package://'")
    body = plant.GetBodyByName("link1")
    shape = sg.model_inspector().GetShape(plant.GetVisualGeometriesForBody(body)[0])
    assert str(shape.source().path()) == str(pkg / "meshes" / "m.obj")
    with pytest.raises(RobotModelError, match=r"arm.urdf:5: error: URI 'package:///my_pkg/"
                                              r"meshes/m.obj' refers to unknown package ''"):
        parse(tmp_path, text, packages={"my_pkg": str(pkg)}, strict=True)


def test_a_robot_without_a_name_takes_the_files_stem(tmp_path):
    plant, _, info = parse(tmp_path, arm(name=""), file="my_arm.urdf")
    assert one(info.notices, "no name") == ("my_arm.urdf:2: the robot has no name: named it "
                                           "'my_arm' (the file's stem)")
    assert plant.GetModelInstanceName(info.model_instance) == "my_arm"
    with pytest.raises(RobotModelError, match="my_arm.urdf:2: error: Your robot must have a "
                                              "name attribute"):
        parse(tmp_path, arm(name=""), file="my_arm.urdf", strict=True)


def test_a_transmission_of_a_missing_joint_is_dropped(tmp_path):
    text = arm(tail='  <transmission name="t"><type>SimpleTransmission</type><joint '
               'name="gone_joint"/><actuator name="m"/></transmission>')
    plant, _, info = parse(tmp_path, text)
    assert one(info.notices, "<transmission>") == (
        "arm.urdf:12: <transmission> of joint gone_joint, which is not in the file: dropped")
    assert plant.num_actuators() == 1            # j1 is actuated (parse_robot adds one)
    with pytest.raises(RobotModelError, match="arm.urdf:12: error: Transmission specifies "
                                              "joint 'gone_joint' which does not exist"):
        parse(tmp_path, text, strict=True)


def test_a_mimic_of_a_missing_joint_is_dropped_and_the_joint_moves(tmp_path):
    text = arm(joint_extra='<mimic joint="gone_joint" multiplier="1" offset="0"/>')
    plant, _, info = parse(tmp_path, text)
    assert one(info.notices, "<mimic>") == (
        "arm.urdf:10: <mimic> of joint gone_joint, which is not in the file: dropped (the "
        "joint moves on its own)")
    assert info.joint_names == ["j1"] and plant.num_velocities() == 1
    with pytest.raises(RobotModelError, match="arm.urdf:10: error: Joint 'j1' mimic element "
                                              "specifies joint 'gone_joint' which does not"):
        parse(tmp_path, text, strict=True)


@pytest.mark.parametrize("geometry", [True, False], ids=["simulated_plant", "model_plant"])
def test_placeholder_limits_are_no_limit_in_the_plant_and_the_model(tmp_path, geometry):
    text = arm(limit='<limit lower="0" upper="0" effort="0" velocity="0"/>')
    plant, _, info = parse(tmp_path, text, geometry=geometry)
    assert one(info.notices, "placeholder") == (
        "arm.urdf:9: joint j1: placeholder limits (lower = upper, effort 0, velocity 0) read "
        "as no limit")
    j = plant.GetJointByName("j1")
    assert j.position_lower_limits()[0] == -np.inf and j.position_upper_limits()[0] == np.inf
    assert j.velocity_upper_limits()[0] == np.inf
    assert not any("pin" in n for n in info.notices)
    _, _, strict = parse(tmp_path, text, geometry=geometry, strict=True)
    assert any("lower = upper pin j1 (at 0)" in n for n in strict.notices)   # as before


def test_real_equal_limits_are_not_a_placeholder(tmp_path):
    """lower = upper with a real effort limit is the author's word: pinned, and said."""
    _, _, info = parse(tmp_path, arm(limit='<limit lower="0.5" upper="0.5" effort="10" '
                                           'velocity="1"/>'))
    assert any("lower = upper pin j1 (at 0.5)" in n for n in info.notices)


def test_line_numbers_after_fixes_are_the_users(tmp_path):
    """After a fix that removes lines (a dropped visual), an error further down still names
    the line of the user's file."""
    text = arm(body='  <visual>\n<geometry>\n<mesh filename="gone.obj"/>\n</geometry>\n'
               '</visual>', tail='  <joint name="j2" type="bogus"><parent link="base"/>'
               '<child link="link1"/></joint>')
    lines = text.splitlines()
    line = next(i for i, s in enumerate(lines, 1) if 'name="j2"' in s)
    assert line == 16
    with pytest.raises(RobotModelError, match=rf"arm.urdf:{line}: error: Joint 'j2' has "
                                              r"unrecognized type: 'bogus'"):
        parse(tmp_path, text)


def test_the_model_plant_gets_the_same_fixes(tmp_path):
    """The controller's model (no geometry) is parsed from the same mended text."""
    text = arm(name="", joint_extra='<mimic joint="gone_joint"/>',
               tail='  <transmission name="t"><joint name="gone"/></transmission>')
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    model = make_model_plant(RobotDescription(str(path)))
    assert model.num_velocities() == 1
    with pytest.raises(RobotModelError):
        make_model_plant(RobotDescription(str(path), strict=True))


def test_urdf_strict_is_a_scenario_key(tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text(arm(body=f'  <visual>{BOX}<material name="FlatBlack"/></visual>'))
    f = tmp_path / "s.yaml"
    f.write_text(f"duration: 0.05\nrobot: {{urdf: {path}, end_effector_frame: link1, "
                 f"initial_positions: [0.3]}}\ncontroller: {{task_axes: [x], "
                 f"nullspace: {{natural_frequency: 5.0}}}}\n"
                 f"reference: {{type: setpoint, position: [0.0]}}\n"
                 f"cases: {{strict: {{robot: {{urdf_strict: true}}}}, lenient: {{}}}}\n"
                 f"baseline: lenient\n")
    out = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "run", str(f), "--case",
                          "strict", "--out", str(tmp_path / "o")], capture_output=True,
                         text=True, cwd=REPO, timeout=300)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "cases.strict.robot.urdf:" in lines[0] or \
        "robot.urdf:" in lines[0], lines
    assert "arm.urdf:5: error: Material 'FlatBlack' not previously defined" in lines[0]


# ----------------------------------------------------------------- example-robot-data
#: file -> (the fix's notice, today's strict refusal), as example-robot-data 6.0.0 has them.
PUBLISHED = {
    "kinova_description/robots/kinova.urdf":
        ("kinova.urdf:353: material 'carbon_fiber' defined again",
         "kinova.urdf:353: error: Material 'carbon_fiber' was previously defined"),
    "anymal_b_simple_description/robots/anymal-kinova.urdf":
        ("anymal-kinova.urdf:1236: material 'carbon_fiber' defined again",
         "anymal-kinova.urdf:1236: error: Material 'carbon_fiber' was previously defined"),
    "hyq_description/robots/hyq_no_sensors.urdf":
        ("hyq_no_sensors.urdf:994: material 'black' defined again",
         "hyq_no_sensors.urdf:994: error: Material 'black' was previously defined"),
    "talos_data/robots/talos_reduced_corrected.urdf":
        ("talos_reduced_corrected.urdf:1233: material 'FlatBlack' used but never defined",
         "talos_reduced_corrected.urdf:1233: error: Material 'FlatBlack' not previously"),
    "romeo_description/urdf/romeo_laas_small.urdf":
        ("romeo_laas_small.urdf:169: mesh 'file:///usr/Romeo/",
         "romeo_laas_small.urdf:172: error: URI 'file:///usr/Romeo/"),
    "talos_data/robots/talos_full_v2.urdf":
        ("talos_full_v2.urdf:31: read 'package:///' as 'package://'",
         "talos_full_v2.urdf:31: error: URI 'package:///example-robot-data/"),
    "talos_data/robots/talos_full_v2_box.urdf":
        ("talos_full_v2_box.urdf:31: read 'package:///' as 'package://'",
         "talos_full_v2_box.urdf:31: error: URI 'package:///example-robot-data/"),
    "ur_description/urdf/ur3.urdf":
        ("ur3.urdf:6: the robot has no name: named it 'ur3'",
         "ur3.urdf:6: error: Your robot must have a name attribute"),
    "talos_data/robots/talos_left_arm.urdf":
        ("talos_left_arm.urdf:348: <transmission> of joint arm_left_1_joint",
         "talos_left_arm.urdf:353: error: Transmission specifies joint 'arm_left_1_joint'"),
    "alex_description/urdf/alex_psyonic_hands.urdf":
        ("alex_psyonic_hands.urdf:1037: <mimic> of joint index_q1",
         "alex_psyonic_hands.urdf:1037: error: Joint 'Left_index_q2' mimic element "
         "specifies joint 'index_q1'"),
}
TALOS_GRIPPERS = {f"gripper_{side}_{j}joint": 0.0 for side in ("left", "right")
                  for j in ("", "inner_double_", "fingertip_1_", "fingertip_2_",
                            "motor_single_", "inner_single_", "fingertip_3_")}


@needs_erd
@pytest.mark.parametrize("file", list(PUBLISHED))
def test_published_urdfs_are_mended_or_refused_as_before_when_strict(file):
    notice, refusal = PUBLISHED[file]
    locked = TALOS_GRIPPERS if "talos_full" in file else {}
    robot = RobotDescription(f"{ERD}/{file}", locked_joints=locked)
    if file.endswith("/ur3.urdf"):          # an empty <robot> (a xacro macro file's output)
        with pytest.raises(RobotModelError, match="ur3.urdf has no joint to control"):
            load_model_info(robot)
    else:
        info = load_model_info(robot)
        assert any(n.startswith(notice) for n in info.robot.notices), info.robot.notices
    robot.strict = True
    with pytest.raises(RobotModelError) as e:
        load_model_info(robot)
    assert refusal in str(e.value) and "\n" not in str(e.value)


OMEGA = 20.0
TALOS_Q0 = {"arm_left_1_joint": 0.2, "arm_left_2_joint": 0.4, "arm_left_4_joint": -1.2,
            "arm_right_2_joint": -0.4, "arm_right_4_joint": -1.2, "leg_left_4_joint": 0.3,
            "leg_right_4_joint": 0.3}
#: name -> (file, end effector, q0, locked joints, task axes): what the robot can do.
STEPS = {
    "kinova": ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector",
               {"j2s6s200_joint_2": 2.6, "j2s6s200_joint_3": 1.2, "j2s6s200_joint_5": 1.5},
               {}, ["x", "y", "z"]),
    "hyq_leg": ("hyq_description/robots/hyq_no_sensors.urdf", "lf_foot",
                {"lf_hfe_joint": 0.4, "lf_kfe_joint": -0.9, "rf_hfe_joint": 0.4,
                 "rf_kfe_joint": -0.9, "lh_hfe_joint": -0.4, "lh_kfe_joint": 0.9,
                 "rh_hfe_joint": -0.4, "rh_kfe_joint": 0.9}, {}, ["x", "y", "z"]),
    "talos_full_v2": ("talos_data/robots/talos_full_v2.urdf", "gripper_left_base_link",
                      TALOS_Q0, TALOS_GRIPPERS, ["x", "y", "z"]),
    "talos_reduced_corrected": ("talos_data/robots/talos_reduced_corrected.urdf",
                                "gripper_left_base_link",
                                {**TALOS_Q0, "gripper_left_joint": -0.5,
                                 "gripper_right_joint": -0.5}, {}, ["x", "y", "z"]),
    "ur3": ("ur_description/urdf/ur3_robot.urdf", "tool0",
            {"shoulder_lift_joint": -1.2, "elbow_joint": 1.5, "wrist_1_joint": -1.0,
             "wrist_2_joint": 1.2}, {}, ["x", "y", "z"]),
    "romeo_laas_small": ("romeo_description/urdf/romeo_laas_small.urdf", "l_gripper",
                         {"LShoulderPitch_joint": 0.5, "LElbowRoll_joint": -1.0,
                          "LElbowYaw_joint": -0.5, "LKneePitch_joint": 0.3,
                          "RKneePitch_joint": 0.3},
                         {"l_gripper_joint": 0.0, "r_gripper_joint": 0.0}, ["x", "y", "z"]),
    # Two joints about x: the pendulum's tip moves in y and z; the step is along y.
    "double_pendulum": ("double_pendulum_description/urdf/double_pendulum.urdf", "link2",
                        {"joint1": 0.3, "joint2": 0.6}, {}, ["y"]),
}


def step_scenario(file, frame, q0, locked, axes) -> dict:
    """A fair generic scenario: a 2 cm step of the hand along the first task axis from rest,
    under 0.05 N m (sin 3t) at every joint, proposed (DOB + ISMC) against the nominal."""
    model = make_model_plant(RobotDescription(f"{ERD}/{file}", locked_joints=locked))
    ctx = model.CreateDefaultContext()
    q = np.zeros(model.num_positions())
    for name, value in q0.items():
        q[model.GetJointByName(name).position_start()] = value
    model.SetPositions(ctx, q)
    x0 = model.CalcRelativeTransform(ctx, model.world_frame(),
                                     model.GetFrameByName(frame)).translation()
    goal = [float(x0["xyz".index(a)]) + (0.02 if i == 0 else 0.0) for i, a in enumerate(axes)]
    return {"name": "step", "duration": 0.6,
            "robot": {"urdf": f"{ERD}/{file}", "end_effector_frame": frame,
                      "gravity": [0.0, 0.0, -9.81], "initial_positions": q0,
                      "locked_joints": locked},
            "controller": {"task_axes": axes, "nullspace": {"natural_frequency": 5.0,
                                                            "dob_time_constant": 0.005},
                           "dob": {"time_constant": 0.002},
                           "ismc": {"d_max": 50.0, "boundary_layer": 0.1}},
            "reference": {"type": "setpoint", "position": goal},
            "disturbance": {"type": "sinusoid", "amplitude": 0.05, "angular_frequency": 3.0},
            "baseline": "nominal",
            "cases": {"nominal": {"disturbance": None, "controller": {"dob": None,
                                                                      "ismc": None}},
                      "proposed": {}}}


@needs_erd
@pytest.mark.parametrize("name", list(STEPS))
def test_mended_published_robots_hold_a_2cm_step(tmp_path, name):
    """Against the ideal response e = -step (1 + w t) exp(-w t), w = 20 rad/s (measured:
    0.09-0.13 mm for every robot and both cases)."""
    f = tmp_path / f"{name}.yaml"
    f.write_text(yaml.safe_dump(step_scenario(*STEPS[name])))
    exp = load_experiment(f)
    for case, s in exp.cases.items():
        r = run_case(s, case)
        e = r["x"][:, 0] - r["xd"][:, 0]
        ideal = -0.02 * (1 + OMEGA * r.t) * np.exp(-OMEGA * r.t)
        assert np.abs(e - ideal).max() < 1e-3, (name, case)
        assert np.abs(r["x"][-1] - r["xd"][-1]).max() < 1e-3, (name, case)
