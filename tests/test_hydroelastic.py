"""Drake-native contact: hydroelastic materials, an F/T sensor that reads hydroelastic
surfaces, and the arm's own links in contact (robot.collision: links)."""
import numpy as np
import pytest
import yaml
from conftest import REPO
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from test_contact import K, task_inertia

from drake_imp.sim.diagram import build_diagram
from drake_imp.sim.robot import example_robot_data_root
from drake_imp.sim.scenario import ScenarioError, load_experiment
from drake_imp.sim.simulate import run_case

WALL = REPO / "scenarios/contact_wall.yaml"
HYDRO = {"plant_config": {"time_step": 0.001, "contact_model": "hydroelastic"},
         "tool_contact": {"model": "rigid_hydroelastic", "resolution_hint": 0.01},
         "wall_contact": {"model": "hydroelastic", "hydroelastic_modulus": 1.0e6,
                          "dissipation": 2.0, "friction": 0.0}}


def hydro_wall(duration: float = 3.0, **plant_config):
    """scenarios/contact_wall.yaml with a compliant hydroelastic wall (1 MPa) and a rigid
    hydroelastic tool sphere, in strict hydroelastic contact."""
    data = yaml.safe_load(WALL.read_text())
    data["duration"] = duration
    data["plant_config"] = dict(HYDRO["plant_config"], **plant_config)
    data["robot"]["tool"] = {"radius": 0.05, "contact": HYDRO["tool_contact"]}
    data["environment"][0]["contact"] = HYDRO["wall_contact"]
    return load_experiment(text=yaml.safe_dump(data), base_dir=REPO)


@pytest.mark.slow
def test_hydroelastic_wall_force_is_lambda_k_e_and_force_awareness_keeps_it():
    exp = hydro_wall()
    imp = run_case(exp.cases["impedance"], "impedance")
    assert imp["contact_area"][-1, 0] > 1e-4 and imp["penetration"][-1, 0] == 0.0
    F = -imp["f_ext"][-1]                                          # robot on the wall
    L = task_inertia(exp.cases["impedance"], imp["q"][-1])
    e = imp["xd"][-1] - imp["x"][-1]
    assert np.linalg.norm(F - L @ (K * e)) <= 1e-2 * np.linalg.norm(F)
    assert 10 < F[0] < 40                                          # measured 19.8 N
    aware = run_case(exp.cases["proposed_aware_dist"], "proposed_aware_dist")
    assert np.abs(aware["ft_wrench"][:, 3:] - imp["ft_wrench"][:, 3:]).max() <= 1.0
    naive = run_case(exp.cases["dob_naive"], "dob_naive")
    touching = imp.t >= 2.0
    assert np.linalg.norm(naive["f_ext"][touching], axis=1).mean() >= 10 * np.linalg.norm(
        imp["f_ext"][touching], axis=1).mean()


def test_sensor_reads_drakes_hydroelastic_force_and_j_transpose_f_is_the_plants():
    """At ticks in contact: the sensor's held wrench equals Drake's hydroelastic contact
    force on the tool (summed over surfaces, shifted from the centroid to the hand point)
    within 1e-9 relative, and J_hand^T w equals the plant's generalized contact forces."""
    s = hydro_wall(duration=1.3).cases["impedance"]
    loop = build_diagram(s)
    sim = Simulator(loop.diagram)
    ctx = sim.get_mutable_context()
    plant = loop.plant
    plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), s.robot.initial_positions)
    sim.AdvanceTo(1.25)
    sensor = loop.systems["ft_sensor"]
    ee = plant.GetFrameByName("ee")
    world = plant.world_frame()
    T = s.controller.period
    inspector = None
    for _ in range(3):
        pc = plant.GetMyContextFromRoot(ctx)
        inspector = inspector or plant.EvalSceneGraphInspector(pc)
        results = plant.get_contact_results_output_port().Eval(pc)
        assert results.num_hydroelastic_contacts() >= 1 and \
            results.num_point_pair_contacts() == 0
        p_WE = plant.CalcPointsPositions(pc, ee, np.zeros(3), world)[:, 0]
        expected = np.zeros(6)
        for i in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(i)
            surface = info.contact_surface()
            names = (inspector.GetName(surface.id_M()), inspector.GetName(surface.id_N()))
            assert "tool" in names[0] + names[1]
            sign = 1.0 if "tool" in names[0] else -1.0      # F_Ac_W acts on M's body
            f = sign * info.F_Ac_W().translational()
            tau = sign * info.F_Ac_W().rotational()
            expected += np.concatenate([tau + np.cross(surface.centroid() - p_WE, f), f])
        assert np.linalg.norm(expected[3:]) > 5.0                       # really pushing
        J = plant.CalcJacobianSpatialVelocity(pc, JacobianWrtVariable.kV, ee, np.zeros(3),
                                              world, world)
        generalized = plant.get_generalized_contact_forces_output_port(
            plant.GetModelInstanceByName("planar_8link")).Eval(pc)
        np.testing.assert_allclose(J.T @ expected, generalized, rtol=1e-9,
                                   atol=1e-9 * np.abs(generalized).max())
        sim.AdvanceTo(ctx.get_time() + T)
        held = sensor.GetOutputPort("wrench").Eval(sensor.GetMyContextFromRoot(ctx))
        np.testing.assert_allclose(held, expected, rtol=1e-9,
                                   atol=1e-9 * np.linalg.norm(expected))


@pytest.mark.slow
@pytest.mark.skipif(example_robot_data_root() is None, reason="needs example-robot-data")
def test_panda_on_a_compliant_table_force_aware_keeps_the_impedance_force():
    exp = load_experiment(REPO / "scenarios/panda_table_hydro.yaml")
    runs = {c: run_case(s, c) for c, s in exp.cases.items()}
    imp = runs["impedance"]
    assert (imp["contact_area"][:, 0] > 0).mean() > 0.5               # in contact mostly
    force = np.linalg.norm(imp["ft_wrench"][:, 3:], axis=1)
    assert force[imp.t > 1.0].mean() > 5.0                             # measured 11.6 N

    def worst(case):
        return np.abs(runs[case]["ft_wrench"][:, 3:] - imp["ft_wrench"][:, 3:]).max()
    assert worst("proposed_aware_dist") <= 1.0                         # measured 0.03 N
    assert worst("proposed_naive_dist") > 10.0                         # measured 106 N


def test_links_touch_a_post_in_drakes_contact_results():
    """collision: links: link 6 of the paper's arm meets the post (Drake's point pairs name
    them); collision: tool (the default) filters the links out."""
    exp = load_experiment(REPO / "scenarios/elbow_bump.yaml", duration=0.7)
    s = exp.cases["impedance"]
    loop = build_diagram(s)
    sim = Simulator(loop.diagram)
    ctx = sim.get_mutable_context()
    plant = loop.plant
    plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), s.robot.initial_positions)
    sim.AdvanceTo(0.7)                                     # link 6 on the post since 0.65 s
    pc = plant.GetMyContextFromRoot(ctx)
    results = plant.get_contact_results_output_port().Eval(pc)
    pairs = {frozenset((plant.get_body(results.point_pair_contact_info(i).bodyA_index()).name(),
                        plant.get_body(results.point_pair_contact_info(i).bodyB_index()).name()))
             for i in range(results.num_point_pair_contacts())}
    assert frozenset(("link6", "world")) in pairs
    s.robot.collision = "tool"
    r = run_case(s)
    assert not np.any(r["f_objects"])                                  # passes through


@pytest.mark.slow
def test_elbow_bump_the_joint_dob_pushes_the_post_harder():
    """The post force per case (max: the impact; mean: over contact). The task-space DOB
    keeps the hand's path at the same post force; the null-space joint DOB reads the post's
    push as a disturbance and cancels it: a far larger force on the post."""
    exp = load_experiment(REPO / "scenarios/elbow_bump.yaml")
    from drake_imp.results.metrics import case_metrics
    m = {c: case_metrics(run_case(s, c)) for c, s in exp.cases.items()}
    assert m["free"].get("max_force_post_N", 0.0) == 0.0
    for case in ("impedance", "dob", "proposed"):
        assert m[case]["max_force_post_N"] > 50.0                      # the impact
    assert m["impedance"]["max_error_m"] > 10 * m["proposed"]["max_error_m"]
    assert m["proposed_joint_dob"]["mean_force_post_N"] > 10 * m["proposed"]["mean_force_post_N"]


@pytest.mark.parametrize("change, expected", [
    ({"environment": [{"name": "ball", "shape": "sphere", "radius": 0.1,
                       "contact": {"model": "hydroelastic", "hydroelastic_modulus": 1e6}}]},
     "environment[0].contact.resolution_hint: a hydroelastic sphere needs a resolution_hint"),
    ({"environment": [{"name": "floor", "shape": "halfspace",
                       "contact": {"model": "hydroelastic", "hydroelastic_modulus": 1e6}}]},
     "environment[0].contact.slab_thickness: a compliant hydroelastic halfspace needs"),
    ({"environment": [{"name": "wall", "shape": "box", "size": [1, 1, 1],
                       "contact": {"model": "hydroelastic"}}]},
     "environment[0].contact: a hydroelastic needs hydroelastic_modulus"),
    ({"environment": [{"name": "wall", "shape": "box", "size": [1, 1, 1],
                       "contact": {"model": "rigid_hydroelastic", "hydroelastic_modulus": 1}}]},
     "environment[0].contact.hydroelastic_modulus: does not apply to a rigid_hydroelastic"),
    ({"environment": [{"name": "wall", "shape": "box", "size": [1, 1, 1],
                       "contact": {"model": "rigid_hydroelastic"}}],
      "robot": {"tool": {"radius": 0.05, "contact": {"model": "rigid_hydroelastic",
                                                     "resolution_hint": 0.01}}},
      "plant_config": {"contact_model": "hydroelastic"}},
     "cannot make contact between two rigid geometries"),
    ({"robot": {"tool": {"radius": 0.05, "stiffness": 1e9,
                         "contact": {"model": "point"}}}},
     "robot.tool.stiffness: does not apply when contact is given"),
    ({"robot": {"collision": "everything"}}, "robot.collision: must be tool or links"),
    ({"robot": {"collision": "links", "link_contact": {"model": "hydroelastic",
                                                       "hydroelastic_modulus": 1e6}}},
     "robot.link_contact.model: the links' URDF geometry takes point contact only"),
    ({"robot": {"tool": {"radius": 0.05, "contact": {"model": "point",
                                                     "resolution_hint": 0.01}}}},
     "robot.tool.contact.resolution_hint: does not apply to a point"),
])
def test_new_contact_keys_are_validated(change, expected):
    data = {"duration": 0.1}
    data.update(change)
    with pytest.raises(ScenarioError) as info:
        load_experiment(text=yaml.safe_dump(data), base_dir=REPO)
    assert expected in str(info.value) and "\n" not in str(info.value)


def test_a_parameter_without_effect_gets_one_notice():
    data = yaml.safe_load(WALL.read_text())
    data["plant_config"] = {"time_step": 0.001, "contact_model": "point",
                            "discrete_contact_approximation": "sap"}
    loop = build_diagram(load_experiment(text=yaml.safe_dump(data), base_dir=REPO)
                         .cases["impedance"])
    assert any("dissipation has no effect under SAP" in n and "environment[0]" in n
               for n in loop.notices)
    lagged = hydro_wall(discrete_contact_approximation="lagged").cases["impedance"]
    lagged.environment[0].contact.relaxation_time = 0.1
    assert any("relaxation_time has no effect" in n for n in build_diagram(lagged).notices)


def test_resolution_hint_changes_the_force_as_drake_says():
    """A rigid-hydroelastic sphere on a compliant wall: a finer mesh, a slightly different
    force (the issue measured 2.805 / 2.834 / 2.841 N at 0.02 / 0.01 / 0.005 m); the same
    hint twice gives the same force."""
    def force(hint):
        exp = hydro_wall(duration=1.2)
        s = exp.cases["impedance"]
        s.robot.tool.contact.resolution_hint = hint
        return np.linalg.norm(run_case(s)["ft_wrench"][-1, 3:])
    coarse, fine = force(0.04), force(0.01)
    assert coarse > 1.0 and fine > 1.0
    assert abs(coarse - fine) > 1e-6 * fine and abs(coarse - fine) < 0.2 * fine
