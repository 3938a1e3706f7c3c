"""The public route from a scenario to its parts, used against another simulator (MuJoCo),
and what the component refuses of a model it cannot drive."""
import importlib.util

import numpy as np
import pytest
from conftest import REPO
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

import drake_imp
from drake_imp import ControllerConfig, RobustImpedanceController
from drake_imp.sim.models import octagon_configuration, planar_arm_urdf
from drake_imp.sim.robot import example_robot_data_root

needs_erd = pytest.mark.skipif(example_robot_data_root() is None,
                               reason="example-robot-data is not installed")


def load_example(name):
    spec = importlib.util.spec_from_file_location(name, REPO / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@needs_erd
def test_a_scenarios_parts_are_what_the_runner_uses():
    exp = drake_imp.load_experiment(REPO / "scenarios/panda_circle.yaml")
    s = exp.cases["proposed"]
    plant = drake_imp.load_robot(s)
    assert plant.num_velocities() == 7 and plant.num_constraints() == 0   # fingers locked
    controller = drake_imp.make_controller(s)
    reference = drake_imp.make_reference(s)
    assert controller.n == 7 and controller.m == 6
    assert reference.get_output_port().size() == 18


@needs_erd
@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("mujoco") is None, reason="mujoco not installed")
def test_panda_circle_in_mujoco_proposed_within_0_1_mm_of_mujocos_nominal():
    """10 s of panda_circle with MuJoCo as the plant (the controller, its model and its
    reference from the scenario): measured 0.016 mm and 0.35 mrad (Drake's own plant: 0.016
    mm, 0.35 mrad); the impedance case 22 mm, so the disturbance is real."""
    deviations = load_example("mujoco_plant").deviations()
    assert deviations["proposed"][0] < 1e-4 and deviations["proposed"][1] < 1e-3
    assert deviations["impedance"][0] > 1e-2


@needs_erd
def test_a_plainly_parsed_panda_is_refused_naming_the_fingers():
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    parser.package_map().Add("example-robot-data", str(example_robot_data_root()))
    parser.AddModels(url="package://example-robot-data/robots/panda_description/urdf/"
                         "panda_collision.urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0"))
    for i in range(1, 8):                                   # the arm's actuators, as a user
        plant.AddJointActuator(f"motor{i}", plant.GetJointByName(f"panda_joint{i}"))
    plant.Finalize()
    assert plant.num_constraints() == 1                     # the fingers' coupler
    with pytest.raises(ValueError, match="panda_finger_joint1, panda_finger_joint2 have no "
                                         "actuator"):
        RobustImpedanceController(plant, ControllerConfig(task_axes=["x", "y", "z"]),
                                  end_effector_frame="panda_hand")


def test_a_model_with_a_coupler_constraint_is_refused():
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(planar_arm_urdf([0.5] * 4, [1.0] * 4), "urdf")
    plant.AddCouplerConstraint(plant.GetJointByName("joint3"), plant.GetJointByName("joint4"),
                               1.0)
    plant.Finalize()
    with pytest.raises(ValueError, match="1 constraint"):
        RobustImpedanceController(plant, ControllerConfig(),
                                  initial_positions=octagon_configuration(4))
    np.testing.assert_equal(plant.num_velocities(), 4)
