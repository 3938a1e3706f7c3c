"""Actuators declared in another order than the joints: every torque on its own joint.

Drake orders q and v by the kinematic tree but actuators (and the plant's actuation input)
by declaration. The generator below declares the transmissions tip first, so Drake's
actuation matrix B is a reversal; the controller must send u = B^+ tau.
"""
import numpy as np
import pytest
from conftest import scenario
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder

from drake_imp import ControllerConfig, RobustImpedanceController
from drake_imp.sim.models import octagon_configuration, planar_arm_urdf
from drake_imp.sim.robot import RobotDescription, make_model_plant
from drake_imp.sim.simulate import run_case

N = 4
REVERSED = list(range(N - 1, -1, -1))
OMEGA = 20.0


@pytest.fixture
def reversed_arm(tmp_path):
    path = tmp_path / "reversed.urdf"
    path.write_text(planar_arm_urdf([0.5] * N, [1.0] * N, actuator_order=REVERSED))
    return path


def test_generator_declares_actuators_in_the_given_order(reversed_arm):
    plant = make_model_plant(RobotDescription(str(reversed_arm), gravity=(0, -9.81, 0)))
    B = plant.MakeActuationMatrix()
    np.testing.assert_array_equal(B, np.eye(N)[:, ::-1])          # a reversal, not I


def test_each_torque_reaches_its_own_joint(reversed_arm):
    """The controller's actuation, fed to a plant in actuator order, produces exactly the
    generalized forces it computed (B u = tau), and they are not the reversed ones."""
    model = make_model_plant(RobotDescription(str(reversed_arm), gravity=(0, -9.81, 0)))
    ctrl = RobustImpedanceController(model, ControllerConfig(),
                                     initial_positions=octagon_configuration(N))
    ctx = ctrl.CreateDefaultContext()
    q = octagon_configuration(N) + 0.1
    ctrl.GetInputPort("estimated_state").FixValue(ctx, np.concatenate([q, np.zeros(N)]))
    ctrl.GetInputPort("reference").FixValue(ctx, np.zeros(3 * 2))
    tau = ctrl.GetOutputPort("generalized_force").Eval(ctx)
    u = ctrl.GetOutputPort("actuation").Eval(ctx)
    # What the simulated plant applies per joint (its own B, independent of the controller).
    builder = DiagramBuilder()
    plant = builder.AddSystem(make_model_plant(RobotDescription(str(reversed_arm),
                                                                gravity=(0, -9.81, 0))))
    pctx = plant.CreateDefaultContext()
    plant.get_actuation_input_port().FixValue(pctx, u)
    applied = plant.get_net_actuation_output_port().Eval(pctx)   # actuator order
    per_joint = np.zeros(N)
    for a in plant.GetJointActuatorIndices():
        act = plant.get_joint_actuator(a)
        per_joint[act.joint().velocity_start()] = applied[act.input_start()]
    np.testing.assert_array_equal(per_joint, tau)
    assert np.abs(tau - tau[::-1]).max() > 1.0          # the order matters here


def test_closed_loop_on_the_reversed_arm_follows_the_ideal_impedance(reversed_arm):
    """A 5 cm step of the hand from rest follows e0 (1 + w t) exp(-w t) within 1 mm, as on
    the arm declared root first (with the old direct connection it diverged)."""
    goal = [0.05, -0.04]
    text = (f"duration: 0.6\nrobot: {{urdf: {reversed_arm}}}\ncontroller: {{nullspace: "
            f"{{natural_frequency: 10.0}}}}\nreference: {{type: setpoint, position: {goal}}}\n")
    r = run_case(scenario(text))
    e = r["x"] - r["xd"]
    ideal = np.outer((1 + OMEGA * r.t) * np.exp(-OMEGA * r.t), -np.asarray(goal))
    assert np.linalg.norm(e - ideal, axis=1).max() < 1e-3
    assert np.linalg.norm(e[-1]) < 1e-4
    # tau_net (what the plant applied, logged per joint) equals the commanded tau.
    limited = text.replace("duration: 0.6", "duration: 0.05").replace(
        "controller: {", "controller: {torque_limits: [1000.0], ")
    r2 = run_case(scenario(limited))
    np.testing.assert_allclose(r2["tau_net"], r2["tau"], rtol=0, atol=1e-12)


def test_a_model_with_an_unactuated_joint_is_refused_naming_it(reversed_arm):
    plant = MultibodyPlant(0.0)
    from pydrake.multibody.parsing import Parser
    text = planar_arm_urdf([0.5] * N, [1.0] * N, actuator_order=[0, 1, 2, 3])
    # drop the transmission of joint3: that joint has no actuator
    start = text.index('<transmission name="transmission3">')
    stop = text.index("</transmission>", start) + len("</transmission>")
    Parser(plant).AddModelsFromString(text[:start] + text[stop:], "urdf")
    plant.Finalize()
    with pytest.raises(ValueError, match="joint3 have no actuator"):
        RobustImpedanceController(plant, ControllerConfig(),
                                  initial_positions=octagon_configuration(N))
