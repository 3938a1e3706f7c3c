"""Bring your own arm: published URDFs as they are (example-robot-data), 6-D tasks."""
import math

import numpy as np
import pytest
from conftest import REPO, scenario
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder

from drake_imp.sim.diagram import build_diagram
from drake_imp.sim.robot import (
    RobotDescription,
    add_simulated_plant,
    example_robot_data_root,
    load_model_info,
)
from drake_imp.sim.scenario import ScenarioError, load_experiment
from drake_imp.sim.simulate import run_case

pytestmark = pytest.mark.skipif(example_robot_data_root() is None,
                                reason="example-robot-data is not installed")

PANDA = "package://example-robot-data/robots/panda_description/urdf/panda_collision.urdf"
FINGERS = {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}
READY = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
PANDA_ROBOT = (f"robot: {{urdf: '{PANDA}', end_effector_frame: panda_hand, "
               f"gravity: [0, 0, -9.81], locked_joints: {FINGERS}, initial_positions: {READY}}}\n")


def panda(**kw) -> RobotDescription:
    return RobotDescription(urdf=PANDA, gravity=(0, 0, -9.81), locked_joints=dict(FINGERS), **kw)


def penetrations(plant, scene_graph, builder, q):
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    plant_ctx = plant.GetMyMutableContextFromRoot(ctx)
    plant.SetPositions(plant_ctx, q)
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(ctx))
    return query.ComputePointPairPenetration()


def test_panda_loads_unmodified_with_only_the_fingers_locked():
    info = load_model_info(panda())
    assert info.num_velocities == 7 == info.num_actuators          # fingers are not joints
    assert info.robot.joint_names == [f"panda_joint{i}" for i in range(1, 8)]
    np.testing.assert_array_equal(info.robot.effort_limits, [87.0] * 4 + [12.0] * 3)
    assert info.robot.welded_root == "panda_link0"                  # floating root welded


def test_panda_self_collision_is_filtered_and_would_be_simulated_otherwise():
    b = DiagramBuilder()
    plant, sg, _ = add_simulated_plant(b, panda(), MultibodyPlantConfig(time_step=1e-3))
    assert penetrations(plant, sg, b, READY) == []
    # The same file parsed plainly (root welded by hand): links overlap at the ready pose.
    b = DiagramBuilder()
    raw, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=1e-3), b)
    parser = Parser(raw)
    parser.package_map().Add("example-robot-data", str(example_robot_data_root()))
    parser.AddModels(url=PANDA)
    raw.WeldFrames(raw.world_frame(), raw.GetFrameByName("panda_link0"))
    raw.Finalize()
    q = np.zeros(raw.num_positions())
    q[:7] = READY
    pairs = penetrations(raw, sg, b, q)
    assert max(p.depth for p in pairs) > 0.01                     # measured: 4.4 cm


def test_mimic_fingers_must_be_locked():
    with pytest.raises(ScenarioError) as info:
        load_experiment(text=PANDA_ROBOT.replace(f"locked_joints: {FINGERS}, ", ""))
    msg = str(info.value)
    assert "robot.locked_joints" in msg and "panda_finger_joint2" in msg and "\n" not in msg


LINK = ('<link name="{name}"><inertial><origin xyz="0 0 {c}"/><mass value="{m}"/><inertia '
        'ixx="{i}" iyy="{i}" izz="{iz}" ixy="0" ixz="0" iyz="0"/></inertial>{geometry}</link>')
JOINT = ('<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
         '<origin xyz="0 0 {z}"/><axis xyz="{axis}"/><limit effort="{effort}" lower="-3" '
         'upper="3" velocity="3"/>{extra}</joint>')


def spatial_arm(tmp_path, *, root_joint=True, kinds=("revolute", "revolute"),
                geometry=("", ""), damping=(0.0, 0.0), extra="", name="arm.urdf"):
    """A 2-joint arm (yaw, then pitch) with 0.4 m links; options inject a published-URDF
    problem. No transmissions: actuators must be added by the loader."""
    parts = ['<robot name="arm">', '<link name="base"/>']
    if root_joint:
        parts = ['<robot name="arm">', '<link name="world"/>', '<link name="base"/>',
                 '<joint name="fix" type="fixed"><parent link="world"/><child link="base"/>'
                 '</joint>']
    axes = ("0 0 1", "0 1 0")
    parent = "base"
    for k in range(2):
        parts.append(LINK.format(name=f"l{k + 1}", c=0.2, m=2.0 - k, i=0.03, iz=0.005,
                                 geometry=geometry[k]))
        dyn = f'<dynamics damping="{damping[k]}"/>' if damping[k] else ""
        parts.append(JOINT.format(name=f"j{k + 1}", kind=kinds[k], parent=parent,
                                  child=f"l{k + 1}", z=0.0 if k == 0 else 0.4, axis=axes[k],
                                  effort=20 - 10 * k, extra=dyn))
        parent = f"l{k + 1}"
    parts += ['<link name="tip"/>', '<joint name="tip_weld" type="fixed"><parent link="l2"/>'
              '<child link="tip"/><origin xyz="0 0 0.4"/></joint>', extra, "</robot>"]
    path = tmp_path / name
    path.write_text("\n".join(parts))
    return path


def arm_scenario(urdf, extra: str = "") -> str:
    return (f"duration: 1.0\nrobot: {{urdf: {urdf}, end_effector_frame: tip, gravity: [0, 0, "
            f"-9.81], initial_positions: [0.3, 0.6]}}\ncontroller: {{task_axes: [x, z], "
            f"nullspace: null}}\nreference: {{type: setpoint, position: [0.2, 0.62]}}\n" + extra)


def test_floating_root_and_missing_transmissions_are_handled(tmp_path):
    urdf = spatial_arm(tmp_path, root_joint=False)
    info = load_model_info(RobotDescription(str(urdf)))
    assert info.robot.welded_root == "base" and info.num_actuators == 2
    np.testing.assert_array_equal(info.robot.effort_limits, [20.0, 10.0])
    r = run_case(scenario(arm_scenario(urdf)))
    assert np.linalg.norm(r["x"][-1] - [0.2, 0.62]) < 1e-4


@pytest.mark.parametrize("problem, key", [
    (dict(kinds=("revolute", "floating")), "joint 'j2' is a floating joint"),
    (dict(kinds=("revolute", "planar")), "joint 'j2' is a planar joint (3 DOF)"),
    (dict(extra='<joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>'
                '<axis xyz="1 0 0"/><mimic joint="j2"/></joint><link name="l3"/>'),
     "robot.locked_joints: joint 'j3' mimics 'j2'"),
])
def test_unsupported_joints_are_refused_naming_them(tmp_path, problem, key):
    urdf = spatial_arm(tmp_path, **problem)
    with pytest.raises(ScenarioError) as info:
        load_experiment(text=arm_scenario(urdf))
    assert key in str(info.value) and "\n" not in str(info.value)


def test_an_extra_joint_can_be_locked_or_is_a_joint(tmp_path):
    extra = ('<joint name="grip" type="prismatic"><parent link="l2"/><child link="finger"/>'
             '<axis xyz="1 0 0"/><limit effort="5" lower="0" upper="0.04" velocity="1"/>'
             '</joint><link name="finger"><inertial><mass value="0.1"/><inertia ixx="1e-5" '
             'iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial></link>')
    urdf = spatial_arm(tmp_path, extra=extra)
    assert load_model_info(RobotDescription(str(urdf))).num_velocities == 3
    locked = load_model_info(RobotDescription(str(urdf), locked_joints={"grip": 0.02}))
    assert locked.num_velocities == 2 and "grip" not in locked.robot.joint_names
    with pytest.raises(ScenarioError, match=r"robot.locked_joints.gripper: no joint named"):
        load_experiment(text=arm_scenario(urdf).replace(
            "initial_positions", "locked_joints: {gripper: 0.0}, initial_positions"))


def test_stl_collision_mesh_is_dropped_with_a_notice(tmp_path):
    (tmp_path / "part.stl").write_text("solid p\nendsolid p\n")
    mesh = '<collision><geometry><mesh filename="part.stl"/></geometry></collision>'
    urdf = spatial_arm(tmp_path, geometry=(mesh, ""))
    loop = build_diagram(scenario(arm_scenario(urdf)))
    assert any("dropped 1 collision mesh" in n and "l1" in n for n in loop.notices)


def test_overlapping_links_do_not_collide(tmp_path):
    box = '<collision><origin xyz="0 0 0.3"/><geometry><box size="0.1 0.1 0.3"/></geometry>' \
          '</collision>'
    urdf = spatial_arm(tmp_path, geometry=(box, box.replace("0.3\"/>", "0.0\"/>", 1)))
    b = DiagramBuilder()
    plant, sg, _ = add_simulated_plant(b, RobotDescription(str(urdf), gravity=(0, 0, -9.81)),
                                       MultibodyPlantConfig(time_step=1e-3))
    assert penetrations(plant, sg, b, [0.3, 0.6]) == []


def test_unknown_package_says_how_to_add_it():
    with pytest.raises(ScenarioError, match=r"robot.urdf: unknown package 'my_arm' .*"
                                            r"robot.packages"):
        load_experiment(text="robot: {urdf: 'package://my_arm/urdf/arm.urdf'}\n")


def test_urdf_damping_is_compensated_where_stable_and_named_where_not(tmp_path):
    """A nominal with URDF damping is close to exact when compensated (vs the same arm without
    damping); a damping too large for the light second link is left to the DOB, named."""
    plain = run_case(scenario(arm_scenario(spatial_arm(tmp_path, name="a.urdf"))))
    damped = spatial_arm(tmp_path, damping=(2.0, 1.0), name="b.urdf")
    r = run_case(scenario(arm_scenario(damped)))
    raw = run_case(scenario(arm_scenario(damped) + "controller: {task_axes: [x, z], "
                            "nullspace: null, joint_damping_compensation: false}\n"))
    compensated, ignored = (np.abs(a["x"] - plain["x"]).max() for a in (r, raw))
    # Measured 0.63 mm vs 24.7 mm. What remains: Drake's discrete plant applies the damping
    # implicitly (D v[k+1]), the controller compensates D v[k] from the sampled velocity.
    assert compensated < 1e-3 and compensated < 0.05 * ignored
    heavy = spatial_arm(tmp_path, damping=(2.0, 400.0), name="c.urdf")
    loop = build_diagram(scenario(arm_scenario(heavy)))
    assert list(loop.controller.uncompensated_damping) == ["j2"]
    assert any("j2" in n and "left to the DOB" in n for n in loop.notices)


@pytest.mark.parametrize("axis", ["rx", "rz"])
def test_orientation_step_follows_the_ideal_impedance_response(axis):
    """A 0.05 rad step of the hand orientation about a world axis (position held) on the
    Panda's 6-D task: the SO(3) error follows e0 (1 + w t) exp(-w t), w = 20 rad/s."""
    s = load_experiment(REPO / "scenarios/panda_orient.yaml", duration=0.6).cases["nominal"]
    model_rpy = RollPitchYaw(math.pi, 0.0, 3.98163397e-04)        # the hand at q0
    k = ["rx", "ry", "rz"].index(axis)
    step = np.zeros(3)
    step[k] = 0.05
    R_d = RotationMatrix(RollPitchYaw(*step)) @ model_rpy.ToRotationMatrix()
    s.reference.orientation.rpy = list(RollPitchYaw(R_d).vector())
    s.reference.orientation.amplitude = 0.0
    r = run_case(s)
    j = s.controller.task_axes.index(axis)
    e = r["x"][:, j] - r["xd"][:, j]
    ideal = -0.05 * (1 + 20 * r.t) * np.exp(-20 * r.t)
    assert abs(e[0] + 0.05) < 1e-5
    assert np.abs(e - ideal).max() < 1e-3                    # 2 % of the step (1 kHz sampling)
    lin = [s.controller.task_axes.index(a) for a in "xyz"]
    assert np.abs(r["x"][:, lin] - r["xd"][:, lin]).max() < 1e-4   # position held


def test_nullspace_natural_frequency_gives_per_joint_gains():
    s = load_experiment(REPO / "scenarios/panda_circle.yaml").cases["proposed"]
    loop = build_diagram(s)
    plant = loop.controller.model_plant
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, READY)
    a = np.diag(plant.CalcMassMatrix(ctx))
    kp, kd = loop.controller.nullspace_gains
    np.testing.assert_allclose(kp, 400 * a, rtol=1e-12)
    np.testing.assert_allclose(kd, 40 * a, rtol=1e-12)


def test_paper_style_posture_gains_are_refused_on_the_panda_with_a_suggestion():
    with pytest.raises(ScenarioError) as info:
        load_experiment(text=PANDA_ROBOT + "controller: {task_axes: [x, y, z], nullspace: "
                        "{stiffness: 400, damping: 40}}\n")
    msg = str(info.value)
    assert "controller.nullspace.damping: max eig(A(q0)^-1 Kd) T" in msg
    assert "natural_frequency" in msg


@pytest.mark.slow
def test_six_joint_arm_with_a_six_d_task_runs_the_proposed_controller():
    """UR5 (STL collision meshes, dropped): 6 joints, 6-D task, empty null space."""
    exp = load_experiment(REPO / "scenarios/ur5_6d.yaml", duration=2.0)
    nominal, plain, proposed = (run_case(exp.cases[c], c) for c in
                                ("nominal", "impedance", "proposed"))
    assert nominal["q"].shape[1] == 6
    lin, ang = [0, 1, 2], [3, 4, 5]
    dev = np.linalg.norm(proposed["x"][:, lin] - nominal["x"][:, lin], axis=1).max()
    dev_rad = np.linalg.norm(proposed["x"][:, ang] - nominal["x"][:, ang], axis=1).max()
    assert dev < 2e-4 and dev_rad < 1e-3                    # measured 0.022 mm, 0.17 mrad
    assert np.linalg.norm(plain["x"][:, lin] - nominal["x"][:, lin], axis=1).max() > 5e-3


def _deviations(r, nominal, t0=0.0):
    lin, ang = [0, 1, 2], [3, 4, 5]
    keep = r.t >= t0
    dev = np.linalg.norm(r["x"][keep][:, lin] - nominal["x"][keep][:, lin], axis=1).max()
    rad = np.linalg.norm(r["x"][keep][:, ang] - nominal["x"][keep][:, ang], axis=1).max()
    return dev, rad


@pytest.mark.slow
def test_panda_circle_reproduces_the_targets():
    exp = load_experiment(REPO / "scenarios/panda_circle.yaml")
    runs = {c: run_case(s, c) for c, s in exp.cases.items()}
    nominal = runs["nominal"]
    err = np.linalg.norm(nominal["x"][:, :3] - nominal["xd"][:, :3], axis=1)
    assert err[nominal.t >= 0.5].max() < 1e-3
    for case in ("proposed", "proposed_heavy"):
        dev, rad = _deviations(runs[case], nominal)
        assert dev < 5e-4 and rad < 1e-3, (case, dev, rad)   # measured 0.016/0.056 mm
    for case in ("impedance", "impedance_heavy"):
        assert _deviations(runs[case], nominal)[0] >= 0.01, case


@pytest.mark.slow
def test_panda_orientation_reproduces_the_targets():
    exp = load_experiment(REPO / "scenarios/panda_orient.yaml")
    nominal = run_case(exp.cases["nominal"], "nominal")
    proposed = run_case(exp.cases["proposed"], "proposed")
    dev, rad = _deviations(proposed, nominal)
    assert dev < 5e-4 and rad < 1e-3                       # measured 0.015 mm, 0.35 mrad
    swing = np.abs(nominal["xd"][:, 5]).max()
    assert swing == pytest.approx(np.radians(20), rel=1e-6)
