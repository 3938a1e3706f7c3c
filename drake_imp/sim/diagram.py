"""build_diagram(scenario) -> the wired closed loop and handles to its loggers.

A thin assembly around the controller component:

    reference ──────────────────────────► controller.reference
    plant.state ────────────────────────► controller.estimated_state
    controller.actuation ─(ZOH if needed)─► plant.actuation      (actuator order)
    disturbance ────────────────────────► plant.applied_generalized_force
    loggers on the controller's outputs, the plant state and the disturbance
    add-ons (e.g. a Meshcat visualizer) passed in by the caller

Digital control: with a discrete plant whose step equals the controller period, the torque is
a direct function of the sampled state and the plant holds it over its step (exact zero-order
hold, no extra delay). With a continuous plant (``time_step: 0``) a ZeroOrderHold samples the
torque at each tick, again without delay (the continuous state does not jump at the tick).
With a discrete plant stepping *faster* than the controller, the ZeroOrderHold adds one plant
step of delay (documented limitation).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, System
from pydrake.systems.primitives import (
    Adder,
    ConstantVectorSource,
    LogVectorOutput,
    MatrixGain,
    VectorLogSink,
    ZeroOrderHold,
)

from drake_imp.control.controller import (
    IMPLEMENTATIONS,
    GravityTorque,
    RobustImpedanceController,
    actuation_pseudoinverse,
)
from drake_imp.sim.environment import ContactMaterial, ContactSetup, StaticObject, Tool
from drake_imp.sim.parts import make_controller, make_gain_source, make_reference
from drake_imp.sim.robot import add_simulated_plant, shared_model_plant
from drake_imp.sim.schema import Scenario, broadcast, robot_description, tool_material
from drake_imp.sim.systems.disturbance import (
    DisturbanceSource,
    WrenchDisturbance,
    make_sine_disturbance,
)
from drake_imp.sim.systems.driver import DriverSensors, DriverTorque
from drake_imp.sim.systems.ft_sensor import EnvironmentForces, ForceTorqueSensor
from drake_imp.sim.systems.joint_friction import JointFriction
from drake_imp.sim.systems.reflexes import RobotReflexes, brake_damping, franka_table

#: The fused controller's tick segment behind each of the component's output ports (the
#: others have the port's name).
FUSED_SEGMENTS = {"generalized_force": "command", "generalized_force_raw": "tau_raw"}


@dataclass
class LoggedSignal:
    logger: VectorLogSink
    start: int          # slice of the logged port
    stop: int


@dataclass
class ClosedLoop:
    diagram: Diagram
    plant: System
    systems: Dict[str, System]
    controller: Optional[RobustImpedanceController] = None
    signals: Dict[str, LoggedSignal] = field(default_factory=dict)
    n: int = 0
    m: int = 0
    notices: List[str] = field(default_factory=list)   # what loading the robot changed
    velocity_limits: Optional[List[float]] = None      # URDF joint velocity limits [rad/s]
    position_limits: Optional[List[List[float]]] = None   # [lower, upper] per joint (q = v)
    measured_wrench: bool = False                      # the wrench disturbance is measured
    objects: List[str] = field(default_factory=list)   # environment objects (f_objects order)


#: An add-on wires extra systems into the builder: f(builder, plant, scene_graph, systems) ->
#: the systems it added, by name (e.g. viz.visualizer_add_on(meshcat)). ``systems`` holds what
#: is already there (plant, controller, ft_sensor, ...) and ``reference_port``.
AddOn = Callable[[DiagramBuilder, System, System, Dict[str, object]], Dict[str, System]]


def check_same_actuators(model, plant) -> None:
    """The controller's model and the simulated plant must order their actuators alike (the
    controller's ``actuation`` is in the model's actuator order)."""
    def order(p):
        return [p.get_joint_actuator(a).joint().name() for a in p.GetJointActuatorIndices()]
    if order(model) != order(plant):
        raise ValueError(f"the controller's model orders its actuators {order(model)}, the "
                         f"simulated plant {order(plant)}")


def material(ct) -> ContactMaterial:
    """A scenario ``contact:`` mapping (ContactConfig) as a ContactMaterial."""
    return ContactMaterial(**dataclasses.asdict(ct))


def contact_setup(s: Scenario) -> Optional[ContactSetup]:
    """The scenario's environment objects, tool sphere and (``collision: links``) the links'
    material (None when it has none of them)."""
    links = s.robot.collision == "links"
    if not s.environment and s.robot.tool is None and not links:
        return None
    objects = [StaticObject(o.name, o.shape, getattr(o, "size", None),
                            getattr(o, "radius", None), getattr(o, "length", None),
                            o.pose.position, o.pose.rpy, material(o.contact))
               for o in s.environment]
    t = s.robot.tool
    tool = None if t is None else Tool(t.frame or s.robot.end_effector_frame, t.radius,
                                       material(tool_material(t)))
    return ContactSetup(objects, tool, material(s.robot.link_contact) if links else None)


def scenario_materials(s: Scenario, keys: bool = False):
    """The scenario's contact materials (ContactConfig), or (key path, material) pairs."""
    materials = [(f"environment[{i}]", o.contact) for i, o in enumerate(s.environment)]
    if s.robot.tool is not None:
        materials.append(("robot.tool", tool_material(s.robot.tool)))
    if s.robot.collision == "links":
        materials.append(("robot.link_contact", s.robot.link_contact))
    return materials if keys else [ct for _, ct in materials]


def contact_notices(s: Scenario) -> List[str]:
    """Material parameters that have no effect under the scenario's contact settings."""
    materials = scenario_materials(s, keys=True)
    pc = s.plant_config
    sap = pc.time_step > 0 and pc.discrete_contact_approximation == "sap"
    out = []
    unused = [k for k, ct in materials if ct.dissipation is not None] if sap else \
        [k for k, ct in materials if ct.relaxation_time is not None]
    if unused:
        out.append(("Hunt-Crossley dissipation has no effect under SAP (it uses "
                    "relaxation_time): " if sap else "relaxation_time has no effect except "
                    "under a discrete plant with discrete_contact_approximation: sap: ")
                   + ", ".join(unused))
    hydro = [k for k, ct in materials if ct.model != "point"]
    if hydro and pc.contact_model == "point":
        out.append("hydroelastic materials have no effect under plant_config.contact_model: "
                   "point: " + ", ".join(hydro))
    return out


def joint_disturbance(d, n: int, period: float, fast: bool = True) -> System:
    """One joint-torque disturbance term as a source system (output 0: n joint torques)."""
    if fast and d.type == "sinusoid":
        return make_sine_disturbance(n, broadcast(d.amplitude, n), d.angular_frequency, d.phase)
    terms = {k: broadcast(v, n) if k in ("amplitude", "value", "std") else v
             for k, v in dataclasses.asdict(d).items() if k != "type"}
    return DisturbanceSource(n, d.type, period=period, **terms)


def add_command_fault(b: DiagramBuilder, command, s: Scenario, n: int, fast: bool = True):
    """The scenario's ``command_fault`` terms added to ``command`` (an output port, n joint
    torques [N m], velocity order): returns the port of the sum, or ``command`` itself
    without a fault. The systems are named ``command_fault*``."""
    terms = s.command_fault or []
    if not terms:
        return command
    total = b.AddSystem(Adder(len(terms) + 1, n))
    total.set_name("command_with_fault")
    b.Connect(command, total.get_input_port(0))
    for i, d in enumerate(terms):
        src = b.AddSystem(joint_disturbance(d, n, s.controller.period, fast))
        src.set_name("command_fault" if len(terms) == 1 else f"command_fault_{i}")
        b.Connect(src.get_output_port(0), total.get_input_port(i + 1))
    return total.get_output_port()


class Wiring:
    """How an app changes the scenario's closed loop beyond adding systems (an add-on adds;
    a wiring replaces): apps/live.LiveWiring drives the run from a Meshcat panel. Every hook
    is called at its step of build_diagram; the defaults change nothing."""
    live_controller = False           # the controller gets run-time inputs (switches, gains)
    measured_wrench = False           # the wrench source's push is behind the F/T sensor

    def connect_controller(self, b: DiagramBuilder, ctrl) -> None:
        """Connect the controller's run-time inputs (with live_controller)."""

    def reference_port(self, b: DiagramBuilder):
        """A reference output port to use instead of the scenario's (None: the scenario's)."""
        return None

    def joint_disturbance(self, s: Scenario, n: int) -> Optional[System]:
        """A joint-torque source to use instead of the scenario's terms (None: those)."""
        return None

    def connect_joint_disturbance(self, b: DiagramBuilder, source: System) -> None:
        """Connect the inputs of the source joint_disturbance returned."""

    def wrench(self, b: DiagramBuilder, plant, s: Scenario) -> Optional[System]:
        """A wrench source on the hand (outputs spatial_forces, wrench, measured_wrench) to
        use instead of the scenario's wrench term (None: that)."""
        return None

    def log(self, log: Callable, m: int) -> None:
        """Log the app's own signals: log(port, {name: (start, stop)}, logger_name)."""


def build_diagram(s: Scenario, add_ons: Sequence[AddOn] = (),
                  implementation: Optional[str] = None,
                  wiring: Optional[Wiring] = None) -> ClosedLoop:
    """Wire the scenario's closed loop. ``s.robot.urdf`` must be resolved (load_experiment
    does that). ``add_ons``: callables that add systems (visualizers, ...) to the builder;
    ``wiring``: an app's changes (Wiring).

    ``implementation``: "fast" builds the linear parts (reference, impedance law, sinusoidal
    disturbance) from Drake's C++ primitives and uses the closed-form Lambda; "reference" uses
    the Python LeafSystems and the Cholesky/eigen Lambda, the straightforward computation
    that a test pins the fast path against; "fused" the controller as one LeafSystem
    (control/fused.py). None: the scenario's ``controller.implementation``, else "fast"."""
    from drake_imp.control.fused import choose_implementation
    wiring = wiring or Wiring()
    implementation = choose_implementation(s.controller, implementation,
                                           live=wiring.live_controller)
    if implementation not in IMPLEMENTATIONS:
        raise ValueError(f"implementation must be one of {IMPLEMENTATIONS}")
    loop = _LoopBuilder(s, implementation, wiring)
    loop.add_plant()
    loop.add_controller()
    loop.add_reference()
    loop.connect_actuation()
    loop.add_joint_disturbances()
    loop.add_wrench()
    loop.add_sensor()
    for add_on in add_ons:
        loop.systems.update(add_on(loop.b, loop.plant, loop.scene_graph,
                                   dict(loop.systems, reference_port=loop.ref_port)))
    loop.add_loggers()
    return loop.finish()


@dataclass
class PlantSide:
    """The scenario's robot as a robot: its plant with everything of the plant side
    (disturbances, friction, payload, contact, effort limits, the robot's own gravity
    compensation, its driver), one exported input ``generalized_force`` [N m, velocity
    order] that it holds over each step (through the driver's torque path when it has one),
    and outputs ``measured_state`` [q; v] (what the driver reports: the plant's state without
    sensors) and ``applied_torque`` (what acts). No controller, no reference, and no logger:
    a VectorLogSink
    doubles its storage when full (at 4, 8, 16, 32 s of 1 kHz samples), a copy of
    milliseconds that a real-time station cannot afford; the station keeps its own log."""
    diagram: Diagram
    plant: System
    n: int
    notices: List[str]


def build_plant_side(s: Scenario) -> PlantSide:
    """The plant side of the scenario's loop, for a robot station (apps/robot_io)."""
    loop = _LoopBuilder(s, "fast", Wiring())
    loop.add_plant()
    to_actuators = loop.add("to_actuator_order",
                            MatrixGain(actuation_pseudoinverse(loop.plant)))
    driver = loop.add_driver_torque()
    if driver is None:
        applied = loop.add("applied_torque", MatrixGain(np.eye(loop.n)))   # tau itself
        loop.b.ExportInput(applied.get_input_port(), "generalized_force")
    else:
        loop.b.ExportInput(driver.GetInputPort("command"), "generalized_force")
        applied = driver
    torque = loop.add_reflexes(applied.get_output_port(0))
    loop.b.Connect(torque, to_actuators.get_input_port())
    loop.b.ExportOutput(torque, "applied_torque")
    if loop.reflexes is not None:
        loop.b.ExportOutput(loop.reflexes.GetOutputPort("reflex"), "reflex")
    loop.b.ExportOutput(loop.measured_state_port(), "measured_state")
    loop.b.Connect(to_actuators.get_output_port(), loop.plant.get_actuation_input_port())
    loop.add_joint_disturbances()
    loop.add_wrench()
    diagram = loop.b.Build()
    diagram.set_name(f"{s.name}_station")
    return PlantSide(diagram, loop.plant, loop.n,
                     list(loop.robot_info.notices) + contact_notices(s))


class _LoopBuilder:
    """The steps of build_diagram, sharing one DiagramBuilder."""

    def __init__(self, s: Scenario, implementation: str, wiring: Wiring):
        self.s, self.implementation, self.wiring = s, implementation, wiring
        self.fast = implementation in ("fast", "fused")    # C++ reference, disturbances
        self.b = DiagramBuilder()
        self.T = s.controller.period
        self.m = len(s.controller.task_axes)
        self.systems: Dict[str, System] = {}
        self.signals: Dict[str, LoggedSignal] = {}
        self.friction = self.wrench = self.sensor = None
        self.sensors = self.torque_driver = None      # the driver's, when it has them
        self.reflexes = None
        self.measured = False

    def add(self, name: str, system: System) -> System:
        system.set_name(name)
        self.systems[name] = self.b.AddSystem(system)
        return system

    def add_plant(self) -> None:
        """The simulated plant (with its environment, tool and link contact)."""
        s = self.s
        self.contact = contact_setup(s)
        self.plant, self.scene_graph, self.robot_info = add_simulated_plant(
            self.b, robot_description(s.robot), s.plant_config, before_finalize=self.contact)
        self.systems["plant"] = self.plant
        self.n = self.plant.num_velocities()

    def add_controller(self) -> None:
        self.ctrl = self.add("controller", make_controller(
            self.s, self.implementation, live=self.wiring.live_controller))
        self.b.Connect(self.measured_state_port(), self.ctrl.GetInputPort("estimated_state"))
        self.wiring.connect_controller(self.b, self.ctrl)
        self.add_gain_schedule()

    def add_gain_schedule(self) -> None:
        """A variable impedance outside a live session: the schedule's source (or the fixed
        gains, for ``gains_input`` alone) at the controller's ``impedance_gains``."""
        source = None if self.wiring.live_controller else make_gain_source(self.s)
        if source is None:
            return
        self.add("gain_schedule", source)
        self.b.Connect(source.get_output_port(), self.ctrl.GetInputPort("impedance_gains"))

    def measured_state_port(self):
        """The state the controller reads: the plant's, or through the driver's sensors."""
        dr, n = self.s.robot.driver, self.n
        self.sensors = None
        if not dr.sensor_path():
            return self.plant.get_state_output_port()
        self.sensors = self.add("driver_sensors", DriverSensors(
            n, self.T, dr.measurement_delay, dr.encoder_resolution,
            broadcast(dr.position_noise, n), broadcast(dr.velocity.noise, n),
            dr.velocity.differentiate, dr.seed))
        self.b.Connect(self.plant.get_state_output_port(), self.sensors.get_input_port())
        return self.sensors.get_output_port()

    def add_driver_torque(self) -> Optional[DriverTorque]:
        """The driver's filter, rate limit and delay (input ``command``, output ``applied``),
        or None when the scenario's driver has none of them."""
        dr, n = self.s.robot.driver, self.n
        if not dr.torque_path():
            return None
        rate = None if dr.torque_rate_limit is None else broadcast(dr.torque_rate_limit, n)
        self.torque_driver = self.add("driver_torque", DriverTorque(
            n, self.T, dr.command_delay, dr.torque_filter_hz, rate,
            franky=dr.rate_limiter == "franky"))
        return self.torque_driver

    def add_reflexes(self, torque):
        """The robot's reflexes (robot.driver.reflexes) on the torque it receives (``torque``,
        velocity order): returns the port of what reaches the motors (the torque, or after a
        reflex the brakes), or ``torque`` itself without reflexes."""
        names = self.s.robot.driver.reflex_names()
        self.reflexes = None
        if not names:
            return torque
        lim = self._position_limits()
        if lim is None:
            raise ValueError("robot.driver.reflexes: needs a robot whose joints have one "
                             "position each")
        info = self.robot_info
        table = franka_table(lim[0], lim[1], info.velocity_limits, info.effort_limits, names)
        context = self.plant.CreateDefaultContext()
        if self.s.robot.initial_positions is not None:
            self.plant.SetPositions(context, np.asarray(self.s.robot.initial_positions, float))
        A = self.plant.CalcMassMatrix(context)
        self.reflexes = self.add("reflexes", RobotReflexes(
            table, self.T, brake_damping(A, self.T), np.diag(A)))
        self.b.Connect(torque, self.reflexes.GetInputPort("command"))
        self.b.Connect(self.plant.get_state_output_port(), self.reflexes.GetInputPort("state"))
        return self.reflexes.GetOutputPort("torque")

    def add_reference(self) -> None:
        port = self.wiring.reference_port(self.b)
        if port is None:
            port = self.add("reference", make_reference(self.s, self.m, self.fast)
                            ).get_output_port()
        self.ref_port = port
        self.b.Connect(port, self.ctrl.GetInputPort("reference"))

    def connect_actuation(self) -> None:
        """The controller computes tau in velocity order; the plant's actuation input is in
        actuator order (u = B^+ tau). Both plants come from one URDF, so their B agree."""
        b, plant, T = self.b, self.plant, self.T
        check_same_actuators(self.ctrl.model_plant, plant)
        actuation = self.ctrl.GetOutputPort("actuation")
        command = add_command_fault(b, self.ctrl.GetOutputPort("generalized_force"), self.s,
                                    self.n, self.fast)
        driver = self.add_driver_torque()
        # Velocity order, when the robot's path has a stage (a fault, the driver, reflexes).
        torque = command if self.s.command_fault else None
        if driver is not None:          # through the driver, then u = B^+ tau
            b.Connect(command, driver.GetInputPort("command"))
            torque = driver.GetOutputPort("applied")
        if self.s.robot.driver.reflex_names():
            torque = self.add_reflexes(torque if torque is not None else command)
        else:
            self.reflexes = None
        if torque is not None:
            to_actuators = self.add("to_actuator_order",
                                    MatrixGain(actuation_pseudoinverse(plant)))
            b.Connect(torque, to_actuators.get_input_port())
            actuation = to_actuators.get_output_port()
        ts = self.s.plant_config.time_step
        if ts > 0 and abs(ts - T) <= 1e-12 * T:
            b.Connect(actuation, plant.get_actuation_input_port())
        else:
            zoh = self.add("zero_order_hold", ZeroOrderHold(T, plant.num_actuators()))
            b.Connect(actuation, zoh.get_input_port())
            b.Connect(zoh.get_output_port(), plant.get_actuation_input_port())

    def add_joint_disturbances(self) -> None:
        """Joint-torque disturbance terms (+ plant-only friction) ->
        applied_generalized_force. The controller sees none of them."""
        b, n, s = self.b, self.n, self.s
        terms = [d for d in (s.disturbance or []) if d.type != "wrench"]
        replaced = self.wiring.joint_disturbance(s, n)
        sources = [replaced] if replaced is not None else \
            [joint_disturbance(d, n, self.T, self.fast) for d in terms]
        if not sources:
            sources = [ConstantVectorSource(np.zeros(n))]
        if len(sources) == 1:
            dist = self.add("disturbance", sources[0])
        else:
            for i, src in enumerate(sources):
                self.add(f"disturbance_{i}", src)
            dist = self.add("disturbance", Adder(len(sources), n))
            for i, src in enumerate(sources):
                b.Connect(src.get_output_port(0), dist.get_input_port(i))
        generalized = dist.get_output_port(0)
        if s.controller.robot_compensates_gravity:      # the robot's own firmware adds g(q)
            generalized = self._add_robot_gravity(generalized)
        fr = s.robot.joint_friction
        if fr is not None:
            self.friction = self.add("joint_friction", JointFriction(
                n, broadcast(fr.viscous, n), broadcast(fr.coulomb, n), fr.stribeck_velocity))
            b.Connect(self.plant.get_state_output_port(), self.friction.get_input_port())
            total = self.add("applied_joint_torque", Adder(2, n))
            b.Connect(generalized, total.get_input_port(0))
            b.Connect(self.friction.get_output_port(), total.get_input_port(1))
            generalized = total.get_output_port()
        b.Connect(generalized, self.plant.get_applied_generalized_force_input_port())
        if replaced is not None:
            self.wiring.connect_joint_disturbance(b, dist)
        self.dist = dist

    def _add_robot_gravity(self, generalized):
        """+g(q) = -tau_g(q) from the robot's own model (its URDF, without plant-only
        payloads), as libfranka and the KUKA FRI add it to a torque command."""
        robot = shared_model_plant(robot_description(self.s.robot))
        gravity = self.add("robot_gravity", GravityTorque(robot, robot.CreateDefaultContext(),
                                                          sign=-1.0))
        self.b.Connect(self.plant.get_state_output_port(), gravity.get_input_port())
        total = self.add("with_robot_gravity", Adder(2, self.n))
        self.b.Connect(generalized, total.get_input_port(0))
        self.b.Connect(gravity.get_output_port(), total.get_input_port(1))
        return total.get_output_port()

    def add_wrench(self) -> None:
        """A wrench term (or the app's push) -> applied_spatial_force."""
        b, s, plant = self.b, self.s, self.plant
        wrenches = [d for d in (s.disturbance or []) if d.type == "wrench"]
        if len(wrenches) > 1:
            raise ValueError("one wrench disturbance term at a time")
        wrench = self.wiring.wrench(b, plant, s)
        if wrench is not None:
            self.systems["push"] = wrench
            self.measured = self.wiring.measured_wrench
        elif wrenches:
            w = wrenches[0]
            wrench = self.add("wrench_disturbance", WrenchDisturbance(
                plant, s.robot.end_effector_frame, w.force, w.moment, w.start, w.stop))
            self.measured = w.measured
        if wrench is not None:
            b.Connect(wrench.GetOutputPort("spatial_forces"),
                      plant.get_applied_spatial_force_input_port())
        self.wrench = wrench

    def add_sensor(self) -> None:
        """F/T sensor: contact on the bodies beyond it plus a measured push, held per period."""
        b, s, plant, m = self.b, self.s, self.plant, self.m
        if s.robot.tool is None and not self.measured:
            return
        fs, dr = s.robot.ft_sensor, s.robot.driver
        noise, seed = (dr.force_torque_noise, dr.seed) if any(dr.force_torque_noise) else \
            (fs.noise_std, fs.seed)
        sensor = self.sensor = self.add("ft_sensor", ForceTorqueSensor(
            plant, s.robot.end_effector_frame, s.controller.task_axes, self.T,
            measured_wrench=self.measured, noise_std=broadcast(noise, m), seed=seed,
            time_constant=fs.time_constant))
        b.Connect(plant.get_contact_results_output_port(), sensor.GetInputPort("contact_results"))
        b.Connect(plant.get_state_output_port(), sensor.GetInputPort("plant_state"))
        if self.measured:
            port = "measured_wrench" if self.wrench.HasOutputPort("measured_wrench") else "wrench"
            b.Connect(self.wrench.GetOutputPort(port), sensor.GetInputPort("measured_wrench"))
        if self.ctrl.HasInputPort("ft_wrench"):
            b.Connect(sensor.GetOutputPort("wrench"), self.ctrl.GetInputPort("ft_wrench"))
        if self.ctrl.HasInputPort("external_wrench"):
            b.Connect(sensor.GetOutputPort("external_wrench"),
                      self.ctrl.GetInputPort("external_wrench"))

    def log(self, port, names_and_slices, name) -> None:
        """A logger on ``port`` sampled at the controller period, sliced into signals."""
        logger = LogVectorOutput(port, self.b, publish_period=self.T)
        logger.set_name(f"log_{name}")
        for sig, (start, stop) in names_and_slices.items():
            self.signals[sig] = LoggedSignal(logger, start, stop)

    def add_loggers(self) -> None:
        """Every signal of a result, at the controller period. (One logger on a Multiplexer
        of all the ports measured no faster.) The fused controller's signals are all in its
        ``tick`` output, computed once per tick: one logger on it takes every one of them
        (``ctrl_log``)."""
        ctrl, plant, log, n, m = self.ctrl, self.plant, self.log, self.n, self.m
        ticks = {}                    # fused: the tick's signals, one logger at the end

        def ctrl_log(port: str, names_and_slices, name: str) -> None:
            if self.implementation != "fused":
                log(ctrl.GetOutputPort(port), names_and_slices, name)
                return
            start = ctrl.tick_layout[FUSED_SEGMENTS.get(port, port)][0]
            ticks.update({sig: (start + a, start + b)
                          for sig, (a, b) in names_and_slices.items()})

        if self.sensors is None:
            ctrl_log("task_state", {"x": (0, m), "xdot": (m, 2 * m)}, "task_state")
        else:   # x is the hand's true position; the controller's view is x_measured
            log(self._true_task_state(), {"x": (0, m), "xdot": (m, 2 * m)}, "task_state")
            ctrl_log("task_state", {"x_measured": (0, m)}, "task_state_measured")
        if self.implementation == "fused":        # the reference the controller read
            ctrl_log("reference", {"xd": (0, m), "xd_dot": (m, 2 * m)}, "reference")
        else:
            log(self.ref_port, {"xd": (0, m), "xd_dot": (m, 2 * m)}, "reference")
        self.wiring.log(log, m)
        log(plant.get_state_output_port(), {"q": (0, n), "v": (n, 2 * n)}, "plant_state")
        ctrl_log("generalized_force", {"tau": (0, n)}, "tau")
        if self.torque_driver is not None:
            log(self.torque_driver.GetOutputPort("applied"), {"tau_applied": (0, n)},
                "tau_applied")
            log(self.torque_driver.GetOutputPort("rate_limited"), {"rate_limited": (0, n)},
                "rate_limited")
        if self.reflexes is not None:
            log(self.reflexes.GetOutputPort("reflex"), {"reflex": (0, 6)}, "reflex")
        if self.sensors is not None:
            log(self.sensors.get_output_port(), {"q_measured": (0, n), "v_measured": (n, 2 * n)},
                "measured_state")
        log(self.dist.get_output_port(0), {"tau_dist": (0, n)}, "tau_dist")
        if self.friction is not None:
            log(self.friction.get_output_port(), {"tau_friction": (0, n)}, "tau_friction")
        if self.wrench is not None:
            log(self.wrench.GetOutputPort("wrench"), {"wrench": (0, 6)}, "wrench")
        self._log_contact()
        if ctrl.has["torque_limits"] or self.s.robot.effort_limits == "urdf":
            ctrl_log("generalized_force_raw", {"tau_raw": (0, n)}, "tau_raw")
            ctrl_log("saturation", {"saturated": (0, n)}, "saturation")
            # net_actuation is in actuator order: logged as B u, in velocity order like tau.
            to_velocity = self.add("net_actuation_by_joint",
                                   MatrixGain(np.asarray(plant.MakeActuationMatrix(),
                                                         dtype=float)))
            self.b.Connect(plant.get_net_actuation_output_port(), to_velocity.get_input_port())
            log(to_velocity.get_output_port(), {"tau_net": (0, n)}, "net_actuation")
        ctrl_log("u_nominal", {"u_nom": (0, m)}, "u_nom")
        ctrl_log("u", {"u": (0, m)}, "u")
        if ctrl.has["dob"]:
            ctrl_log("disturbance_estimate", {"d_hat": (0, m)}, "d_hat")
        if ctrl.has["joint_dob"]:
            ctrl_log("joint_disturbance_estimate", {"d_hat_q": (0, n)}, "d_hat_q")
        if ctrl.has["collision"]:
            ctrl_log("collision_state",
                     {"collision": (0, 1), "detections": (1, 2), "residual_ratio": (3, 4)},
                     "collision_state")
            ctrl_log("collision_residual", {"collision_residual": (0, n)},
                     "collision_residual")
            ctrl_log("external_torque_estimate", {"tau_ext_hat": (0, n)},
                     "external_torque_estimate")
            ctrl_log("reaction", {"reaction": (0, 4 + 2 * n)}, "reaction")
            ctrl_log("collision_joints", {"collision_joints": (0, n)}, "collision_joints")
        if ctrl.has.get("variable"):
            log(ctrl.GetOutputPort("impedance_gains_used"), {"K": (0, m), "B": (m, 2 * m)},
                "gains_used")               # outside the fused form's tick: its own logger
        if ctrl.has.get("tank"):
            ctrl_log("tank", {"tank_level": (0, 1), "tank_added": (1, 2), "storage": (2, 3)},
                     "tank")
        if ctrl.HasOutputPort("limit_hold"):        # the joint-limit guard's hold
            ctrl_log("limit_hold", {"held": (0, n), "yielded": (n, n + m)}, "limit_hold")
        if ctrl.has["ismc"]:
            ctrl_log("sliding_variable", {"s": (0, m)}, "s")
            ctrl_log("u_ismc", {"u_ismc": (0, m)}, "u_ismc")
        if ticks:
            log(ctrl.GetOutputPort("tick"), ticks, "controller_tick")

    def _true_task_state(self):
        """[x; x'] of the true plant state (the controller's own task-model block on a model
        of its own, with the controller's orientation base), for logging only."""
        from drake_imp.control.blocks.task_state import TaskSpaceModel
        from drake_imp.sim.robot import make_model_plant
        model = make_model_plant(robot_description(self.s.robot))
        orientation = self.ctrl.task_model_orientation
        truth = self.add("true_task_state", TaskSpaceModel(
            model, model.CreateDefaultContext(), self.s.robot.end_effector_frame,
            self.s.controller.task_axes,
            orientation_base=None if orientation is None else orientation.R_base))
        self.b.Connect(self.plant.get_state_output_port(), truth.GetInputPort("plant_state"))
        if truth.HasInputPort("reference"):
            self.b.Connect(self.ref_port, truth.GetInputPort("reference"))
        return truth.GetOutputPort("task_state")

    def _log_contact(self) -> None:
        """Per-object forces (environment objects) and the F/T sensor's readings."""
        contact, sensor, log, s = self.contact, self.sensor, self.log, self.s
        if contact is not None and contact.environment_geometry:
            k = len(contact.environment_geometry)
            forces = self.add("environment_forces",
                              EnvironmentForces(contact.environment_geometry))
            self.b.Connect(self.plant.get_contact_results_output_port(),
                           forces.get_input_port())
            log(forces.get_output_port(), {"f_objects": (0, 3 * k)}, "object_forces")
        if sensor is None:
            return
        log(sensor.GetOutputPort("external_wrench"), {"f_ext": (0, self.m)}, "f_ext")
        log(sensor.GetOutputPort("wrench"), {"ft_wrench": (0, 6)}, "ft_wrench")
        log(sensor.GetOutputPort("penetration"), {"penetration": (0, 1)}, "penetration")
        if s.plant_config.contact_model != "point" and any(
                ct.model != "point" for ct in scenario_materials(s)):
            log(sensor.GetOutputPort("hydroelastic_contact"),
                {"contact_area": (0, 1), "peak_pressure": (1, 2)}, "hydroelastic_contact")

    def _position_limits(self) -> Optional[List[List[float]]]:
        """[lower, upper] of each joint in velocity order (None for a plant whose q and v
        differ in size, a quaternion joint say)."""
        if self.plant.num_positions() != self.plant.num_velocities():
            return None
        return [[float(v) for v in self.plant.GetPositionLowerLimits()],
                [float(v) for v in self.plant.GetPositionUpperLimits()]]

    def finish(self) -> ClosedLoop:
        diagram = self.b.Build()
        diagram.set_name(self.s.name)
        ctrl = self.ctrl
        notices = list(self.robot_info.notices) + contact_notices(self.s)
        if ctrl.uncompensated_damping:
            notices.append("URDF joint damping left to the DOB (D T / A_ii >= 0.5, "
                           "compensating it from sampled velocities would be unstable) on "
                           + ", ".join(f"{j} ({r:.2g})"
                                       for j, r in ctrl.uncompensated_damping.items()))
        return ClosedLoop(
            diagram=diagram, plant=self.plant, systems=self.systems, controller=ctrl,
            signals=self.signals, n=self.n, m=self.m, notices=notices,
            velocity_limits=[float(v) for v in self.robot_info.velocity_limits],
            position_limits=self._position_limits(),
            measured_wrench=self.measured and "push" not in self.systems,   # app's: unknown
            objects=[o.name for o in self.s.environment])
