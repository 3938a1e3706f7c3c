"""RobustImpedanceController as a component: ports, Python config, embedding."""
import importlib.util
import sys

import numpy as np
import pytest
from conftest import OCTAGON, REPO, scenario
from pydantic import ValidationError
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex
from test_model import planar_chain

from drake_imp import (
    OUTPUT_PORTS,
    ControllerConfig,
    ControllerConfigError,
    DobConfig,
    ImpedanceConfig,
    IsmcConfig,
    ModelConfig,
    NullspaceConfig,
    RobustImpedanceController,
    lissajous_reference,
)
from drake_imp.sim.models import octagon_configuration, planar_arm_urdf
from drake_imp.sim.simulate import run_case

PAPER_URDF = REPO / "models/planar_8link.urdf"


def paper_plant(time_step: float = 0.0) -> MultibodyPlant:
    plant = MultibodyPlant(time_step)
    Parser(plant).AddModels(str(PAPER_URDF))
    plant.mutable_gravity_field().set_gravity_vector([0.0, -9.81, 0.0])
    plant.Finalize()
    return plant


def load_example(name: str):
    spec = importlib.util.spec_from_file_location(name, REPO / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


FULL = ControllerConfig(task_axes=["x", "y"], dob=DobConfig(), ismc=IsmcConfig(),
                        nullspace=NullspaceConfig(dob_time_constant=0.005))


@pytest.mark.parametrize("config", [FULL, ControllerConfig(task_axes=["y"], nullspace=None)],
                         ids=["proposed", "bare"])
def test_ports_have_the_documented_names_and_sizes(config):
    c = RobustImpedanceController(paper_plant(), config, initial_positions=OCTAGON)
    n, m = 8, len(config.task_axes)
    inputs = {c.get_input_port(i).get_name(): c.get_input_port(i).size()
              for i in range(c.num_input_ports())}
    assert inputs == {"estimated_state": 2 * n, "reference": 3 * m}
    outputs = {c.get_output_port(i).get_name(): c.get_output_port(i).size()
               for i in range(c.num_output_ports())}
    sizes = {"actuation": n, "generalized_force": n, "task_state": 2 * m, "u_nominal": m,
             "u": m, "disturbance_estimate": m, "sliding_variable": m, "u_ismc": m,
             "joint_disturbance_estimate": n, "generalized_force_raw": n, "saturation": n,
             "collision_state": 4, "collision_residual": n, "external_torque_estimate": n,
             "reaction": 4 + 2 * n, "collision_joints": n}
    assert outputs == sizes and list(outputs) == list(OUTPUT_PORTS)
    assert c.get_output_port(0).get_name() == "actuation"
    # The torque depends on the measured state (direct feedthrough), as in Drake's
    # InverseDynamicsController; the DOB estimate does not depend on the reference.
    assert c.HasDirectFeedthrough(0, 0)


def torque_at_rest(controller: RobustImpedanceController, q: np.ndarray) -> np.ndarray:
    """generalized_force with the robot at rest on the reference (e = e' = 0, u = 0)."""
    ctx = controller.CreateDefaultContext()
    controller.GetInputPort("estimated_state").FixValue(ctx, np.concatenate([q, 0 * q]))
    x = controller.GetOutputPort("task_state").Eval(ctx)[:controller.m]
    controller.GetInputPort("reference").FixValue(
        ctx, np.concatenate([x, np.zeros(2 * controller.m)]))
    return controller.GetOutputPort("generalized_force").Eval(ctx)


@pytest.mark.parametrize("scale", [1.0, 1.3])
def test_at_rest_the_torque_is_the_model_gravity(scale):
    """At rest on the reference and at the posture, tau = g(q) of the *model*: the
    hand-derived planar chain's gravity torque times the model's mass scale."""
    q = np.asarray(OCTAGON) + np.linspace(-0.2, 0.3, 8)
    config = ControllerConfig(model=ModelConfig(mass_scale=scale),
                              nullspace=NullspaceConfig(posture=list(q)))
    tau = torque_at_rest(RobustImpedanceController(paper_plant(), config), q)
    _, g, _, _, _, _ = planar_chain(q, np.zeros(8), np.ones(8), np.ones(8))
    np.testing.assert_allclose(tau, scale * g, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("scale", [1.0, 1.3])
def test_with_robot_gravity_the_model_gravity_is_left_out_of_the_command(scale):
    """robot_compensates_gravity: the robot adds g(q) itself, so at rest on the reference the
    command is tau - g_model = 0 (g_model: the hand-derived planar chain's gravity times the
    model's mass scale), and away from rest it differs from the plain command by g_model."""
    q = np.asarray(OCTAGON) + np.linspace(-0.2, 0.3, 8)
    _, g, _, _, _, _ = planar_chain(q, np.zeros(8), np.ones(8), np.ones(8))

    def config(robot_gravity: bool) -> ControllerConfig:
        return ControllerConfig(model=ModelConfig(mass_scale=scale),
                                nullspace=NullspaceConfig(posture=list(q)),
                                robot_compensates_gravity=robot_gravity)
    robot = RobustImpedanceController(paper_plant(), config(True))
    plain = RobustImpedanceController(paper_plant(), config(False))
    np.testing.assert_allclose(torque_at_rest(robot, q), 0.0, atol=1e-9)
    moved = q + 0.05                      # off the posture and the reference: u != 0

    def command(c: RobustImpedanceController) -> np.ndarray:
        ctx = c.CreateDefaultContext()
        c.GetInputPort("estimated_state").FixValue(ctx, np.concatenate([moved, 0.1 + 0 * q]))
        c.GetInputPort("reference").FixValue(ctx, np.zeros(3 * c.m))
        return c.GetOutputPort("generalized_force").Eval(ctx).copy()
    _, g_moved, _, _, _, _ = planar_chain(moved, np.zeros(8), np.ones(8), np.ones(8))
    tau_plain, tau_robot = command(plain), command(robot)
    assert np.abs(tau_plain - scale * g_moved).max() > 1.0        # a real command
    np.testing.assert_allclose(tau_plain - tau_robot, scale * g_moved, rtol=1e-10, atol=1e-9)


def test_model_errors_stay_in_the_controllers_own_context():
    """A perturbed model does not touch the plant it was built from, and changing the
    parameters in someone else's context of that plant does not reach the controller."""
    plant = paper_plant()
    q = np.asarray(OCTAGON) + 0.1
    heavy = RobustImpedanceController(plant, ControllerConfig(
        model=ModelConfig(mass_scale=2.0), nullspace=NullspaceConfig(posture=list(q))))
    exact = RobustImpedanceController(plant, ControllerConfig(
        nullspace=NullspaceConfig(posture=list(q))))
    tau_exact = torque_at_rest(exact, q)
    np.testing.assert_allclose(torque_at_rest(heavy, q), 2.0 * tau_exact, rtol=1e-12,
                               atol=1e-9)
    other = plant.CreateDefaultContext()          # e.g. the simulated plant's context
    for i in range(1, plant.num_bodies()):
        plant.get_body(BodyIndex(i)).SetMass(other, 10.0)
    plant.SetPositions(other, q)
    assert np.abs(plant.CalcGravityGeneralizedForces(other)).max() > 5 * np.abs(tau_exact).max()
    np.testing.assert_array_equal(torque_at_rest(exact, q), tau_exact)


@pytest.mark.parametrize("config, key", [
    (ControllerConfig(impedance=ImpedanceConfig(stiffness=[1.0, 2.0, 3.0])),
     "config.impedance.stiffness: needs 1 or 2 values"),
    (ControllerConfig(task_axes=["x", "x"]), "config.task_axes: must be distinct"),
    (ControllerConfig(nullspace=NullspaceConfig(posture=[0.0] * 3)), "config.nullspace.posture"),
    (ControllerConfig(model=ModelConfig(mass_scale=[1.0, 2.0])), "config.model.mass_scale"),
    (ControllerConfig(torque_limits="urdf"), "config.torque_limits: 'urdf' is resolved"),
])
def test_bad_python_config_names_the_option(config, key):
    """What depends on the robot is refused by the controller."""
    with pytest.raises(ControllerConfigError) as info:
        RobustImpedanceController(paper_plant(), config, initial_positions=OCTAGON)
    assert key in str(info.value)


@pytest.mark.parametrize("make, loc", [
    (lambda: ControllerConfig(task_axes=["x", "q"]), ("task_axes", 1)),
    (lambda: IsmcConfig(d_max=-1.0), ("d_max",)),
    (lambda: IsmcConfig(d_max=float("nan")), ("d_max",)),
    (lambda: DobConfig(order=1), ("order",)),
    (lambda: ControllerConfig(period=0.0), ("period",)),
    (lambda: ControllerConfig(dob={"time_constant": -1.0}), ("dob", "time_constant")),
    (lambda: ControllerConfig(bogus=1), ("bogus",)),
])
def test_bad_python_config_is_refused_when_built_naming_the_field(make, loc):
    """The schema the scenario loader validates YAML with checks Python objects too."""
    with pytest.raises(ValidationError) as info:
        make()
    assert info.value.errors()[0]["loc"] == loc


def test_given_initial_positions_the_component_checks_it_can_control_the_arm_there():
    """The loader's q0 checks (check_model_at_q0) in the component: the stretched-out arm
    (q = 0, along x) cannot move its hand along x; posture gains far too high for 1 kHz are
    refused with a suggestion; without initial_positions nothing is checked."""
    with pytest.raises(ControllerConfigError, match="config.task_axes: no joint moves 'ee' "
                                                    "along x at q0"):
        RobustImpedanceController(paper_plant(), ControllerConfig(), initial_positions=[0.0] * 8)
    fast = ControllerConfig(nullspace=NullspaceConfig(natural_frequency=5000.0))
    with pytest.raises(ControllerConfigError, match=r"config.nullspace.natural_frequency: max "
                                                    r"eig\(A\(q0\)\^-1 Kd\) T = .* >= 2"):
        RobustImpedanceController(paper_plant(), fast, initial_positions=OCTAGON)
    RobustImpedanceController(paper_plant(), ControllerConfig())      # q0 = default: unchecked


def test_a_field_set_later_is_validated_too():
    config = ControllerConfig()
    with pytest.raises(ValidationError):
        config.period = -1.0
    config.impedance.stiffness = 300.0              # one value for every axis
    assert config.impedance.stiffness == [300.0]


def test_model_plant_must_be_usable():
    with pytest.raises(ValueError, match="finalized"):
        RobustImpedanceController(MultibodyPlant(0.0), ControllerConfig())
    with pytest.raises(ValueError, match="no frame named 'hand'"):
        RobustImpedanceController(paper_plant(), ControllerConfig(), end_effector_frame="hand")


ROBUST = ("controller: {dob: {}, ismc: {d_max: 92, boundary_layer: 0.1}, "
          "nullspace: {dob_time_constant: 0.005}}\n")


def test_embedded_by_hand_equals_the_scenario_runner():
    """The example's hand-built diagram (user plant, Python config, Drake loggers) and the
    YAML scenario runner give the same trajectory on the same setup."""
    example = load_example("embed_in_your_diagram")
    ref = lissajous_reference([2.5, 2.5], [0.2, 0.37])
    t, x, xd, data = example.simulate(duration=0.5, reference=ref, disturbance_amplitude=200.0)
    r = run_case(scenario("duration: 0.5\ndisturbance: {type: sinusoid, amplitude: 200.0}\n"
                          + ROBUST))
    assert len(t) == len(r.t) and np.abs(x - xd).max() > 1e-3     # a real motion
    np.testing.assert_allclose(x, r["x"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(data["generalized_force"], r["tau"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(data["disturbance_estimate"], r["d_hat"], rtol=0, atol=1e-9)


def test_embed_example_runs_with_its_spline_reference():
    example = load_example("embed_in_your_diagram")
    t, x, xd, data = example.simulate(duration=3.0)
    err = np.linalg.norm(x - xd, axis=1)
    assert t[-1] == pytest.approx(3.0)
    assert np.linalg.norm(xd[-1] - [0.3, -0.2]) < 1e-9         # the spline's goal
    assert err.max() < 1e-3 and err[-1] < 1e-4                  # rejects 200 sin t N m
    assert np.abs(data["disturbance_estimate"]).max() > 100     # the DOB did work


def test_hardware_loop_example_equals_the_closed_diagram(tmp_path):
    """Stepping the controller by hand against a separately simulated robot reproduces the
    closed-loop Diagram of the same setup (the scenario runner on the same 3-link arm)."""
    example = load_example("hardware_loop")
    t, x, states = example.run(duration=1.0)
    urdf = tmp_path / "arm3.urdf"
    urdf.write_text(planar_arm_urdf(example.LENGTHS, example.MASSES, name="arm3"))
    r = run_case(scenario(
        f"duration: 1.0\nrobot: {{urdf: {urdf}}}\nreference: {{type: setpoint, position: "
        "[0.3, -0.6]}\ndisturbance: {type: sinusoid, amplitude: 5.0}\n"
        "controller: {dob: {}, ismc: {d_max: 20.0, boundary_layer: 0.05}}\n"))
    np.testing.assert_allclose(states[:, :3], r["q"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(x, r["x"], rtol=0, atol=1e-12)
    assert np.linalg.norm(x[-1] - [0.3, -0.6]) < 1e-4 < np.linalg.norm(x[0] - [0.3, -0.6])
    np.testing.assert_array_equal(states[0, :3], octagon_configuration(3))


def first_python_block(path, heading: str) -> str:
    text = path.read_text()
    section = text[text.index(heading):]
    return section[section.index("```python") + len("```python"):section.index("```\n\n")]


def test_docs_home_snippet_builds_a_scenarios_parts(monkeypatch):
    """The docs home's snippet, as written: the Panda scenario's robot, controller, reference."""
    from drake_imp.sim.robot import example_robot_data_root
    if example_robot_data_root() is None:
        pytest.skip("needs example-robot-data")
    monkeypatch.chdir(REPO)
    scope = {}
    exec(compile(first_python_block(REPO / "docs/index.md", "## Python API"),
                 "docs/index.md", "exec"), scope)
    assert scope["plant"].num_velocities() == 7 and scope["controller"].m == 6
    assert scope["controller"].HasOutputPort("actuation")
    assert scope["reference"].get_output_port().size() == 18


def test_api_page_snippet_runs(monkeypatch):
    """docs/api.md's snippet, as written, builds a loop that tracks its path."""
    code = first_python_block(REPO / "docs/api.md", "# Python API")
    monkeypatch.chdir(REPO)
    scope = {"q0": np.asarray(OCTAGON)}
    exec(compile(code, "docs/api.md", "exec"), scope)
    diagram = scope["builder"].Build()
    sim = scope["Simulator"](diagram)
    ctx = sim.get_mutable_context()
    plant = scope["plant"]
    plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), OCTAGON)
    sim.AdvanceTo(2.5)
    x = scope["log"].FindLog(ctx).data()[:2, -1]
    np.testing.assert_allclose(x, [0.3, -0.2], atol=2e-3)
