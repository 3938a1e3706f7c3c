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

from drake_imp.control.controller import IMPLEMENTATIONS, RobustImpedanceController
from drake_imp.sim.environment import ContactMaterial, ContactSetup, StaticObject, Tool
from drake_imp.sim.parts import make_controller, make_reference
from drake_imp.sim.robot import add_simulated_plant
from drake_imp.sim.scenario import Scenario, broadcast, robot_description, tool_material
from drake_imp.sim.systems.disturbance import (
    DisturbanceSource,
    PushWrench,
    ScaledSine,
    WrenchDisturbance,
    make_sine_disturbance,
)
from drake_imp.sim.systems.ft_sensor import EnvironmentForces, ForceTorqueSensor
from drake_imp.sim.systems.joint_friction import JointFriction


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
    return ContactMaterial(stiffness=ct.stiffness, dissipation=ct.dissipation,
                           friction=ct.friction, model=ct.model,
                           hydroelastic_modulus=ct.hydroelastic_modulus,
                           resolution_hint=ct.resolution_hint,
                           slab_thickness=ct.slab_thickness,
                           relaxation_time=ct.relaxation_time)


def contact_setup(s: Scenario) -> Optional[ContactSetup]:
    """The scenario's environment objects, tool sphere and (``collision: links``) the links'
    material (None when it has none of them)."""
    links = s.robot.collision == "links"
    if not s.environment and s.robot.tool is None and not links:
        return None
    objects = [StaticObject(o.name, o.shape, o.size, o.radius, o.length, o.pose.position,
                            o.pose.rpy, material(o.contact)) for o in s.environment]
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
    return DisturbanceSource(
        n, d.type, amplitude=broadcast(d.amplitude, n), angular_frequency=d.angular_frequency,
        phase=d.phase, value=broadcast(d.value, n), start=d.start, stop=d.stop,
        std=broadcast(d.std, n), seed=d.seed, period=period)


def build_diagram(s: Scenario, add_ons: Sequence[AddOn] = (),
                  implementation: str = "fast", live: Optional[System] = None) -> ClosedLoop:
    """Wire the scenario's closed loop. ``s.robot.urdf`` must be resolved (load_experiment
    does that). ``add_ons``: callables that add systems (visualizers, ...) to the builder.

    ``live``: a controls system (live.LiveControls) whose outputs ``switches``,
    ``impedance_gains``, ``push``, ``push_measured``, ``joint_amplitude`` (and, optionally,
    ``reference``) drive the run: the controller gets its run-time inputs, the joint
    disturbance is A sin(w t) with A from the controls, and a push acts on the hand.

    ``implementation``: "fast" builds the linear parts (reference, impedance law, sinusoidal
    disturbance) from Drake's C++ primitives and uses the closed-form Lambda; "reference" uses
    the Python LeafSystems and the Cholesky/eigen Lambda, the straightforward computation
    that a test pins the fast path against."""
    if implementation not in IMPLEMENTATIONS:
        raise ValueError(f"implementation must be one of {IMPLEMENTATIONS}")
    fast = implementation == "fast"
    b = DiagramBuilder()
    c = s.controller
    T = c.period
    contact = contact_setup(s)
    plant, scene_graph, robot_info = add_simulated_plant(b, robot_description(s.robot),
                                                         s.plant_config,
                                                         before_finalize=contact)
    n = plant.num_velocities()
    m = len(c.task_axes)
    sys: Dict[str, System] = {"plant": plant}

    def add(name: str, system: System) -> System:
        system.set_name(name)
        sys[name] = b.AddSystem(system)
        return system

    ctrl = add("controller", make_controller(s, implementation, live=live is not None))
    b.Connect(plant.get_state_output_port(), ctrl.GetInputPort("estimated_state"))
    if live is not None:
        add("live_controls", live)
        b.Connect(live.GetOutputPort("switches"), ctrl.GetInputPort("switches"))
        b.Connect(live.GetOutputPort("impedance_gains"), ctrl.GetInputPort("impedance_gains"))
    if live is not None and live.HasOutputPort("reference"):
        ref = live
    else:
        ref = add("reference", make_reference(s, m, fast))
    ref_port = ref.GetOutputPort("reference") if ref is live else ref.get_output_port()
    b.Connect(ref_port, ctrl.GetInputPort("reference"))
    ts = s.plant_config.time_step
    # The controller computes tau in velocity order; the plant's actuation input is in
    # actuator order (u = B^+ tau). Both plants come from one URDF, so their B agree.
    check_same_actuators(ctrl.model_plant, plant)
    torque = ctrl.GetOutputPort("generalized_force")
    actuation = ctrl.GetOutputPort("actuation")
    if ts > 0 and abs(ts - T) <= 1e-12 * T:
        b.Connect(actuation, plant.get_actuation_input_port())
    else:
        zoh = add("zero_order_hold", ZeroOrderHold(T, plant.num_actuators()))
        b.Connect(actuation, zoh.get_input_port())
        b.Connect(zoh.get_output_port(), plant.get_actuation_input_port())

    # Joint-torque disturbance terms (+ plant-only friction) -> applied_generalized_force;
    # wrench terms -> applied_spatial_force. The controller sees none of them.
    terms = [d for d in (s.disturbance or []) if d.type != "wrench"]
    wrenches = [d for d in (s.disturbance or []) if d.type == "wrench"]
    sources = [joint_disturbance(d, n, T, fast) for d in terms]
    if live is not None:            # the slider's amplitude, the scenario's frequency
        sines = [d for d in terms if d.type == "sinusoid"]
        sources = [ScaledSine(n, sines[0].angular_frequency if sines else 1.0)]
    if not sources:
        sources = [ConstantVectorSource(np.zeros(n))]
    if len(sources) == 1:
        dist = add("disturbance", sources[0])
    else:
        for i, src in enumerate(sources):
            add(f"disturbance_{i}", src)
        dist = add("disturbance", Adder(len(sources), n))
        for i, src in enumerate(sources):
            b.Connect(src.get_output_port(0), dist.get_input_port(i))
    generalized = dist.get_output_port(0)
    fr = s.robot.joint_friction
    if fr is not None:
        friction = add("joint_friction", JointFriction(
            n, broadcast(fr.viscous, n), broadcast(fr.coulomb, n), fr.stribeck_velocity))
        b.Connect(plant.get_state_output_port(), friction.get_input_port())
        total = add("applied_joint_torque", Adder(2, n))
        b.Connect(generalized, total.get_input_port(0))
        b.Connect(friction.get_output_port(), total.get_input_port(1))
        generalized = total.get_output_port()
    b.Connect(generalized, plant.get_applied_generalized_force_input_port())
    if live is not None:
        b.Connect(live.GetOutputPort("joint_amplitude"), dist.GetInputPort("amplitude"))
    wrench = None
    if len(wrenches) > 1:
        raise ValueError("one wrench disturbance term at a time")
    if live is not None:
        wrench = add("push", PushWrench(plant, s.robot.end_effector_frame))
        b.Connect(live.GetOutputPort("push"), wrench.GetInputPort("push"))
        b.Connect(live.GetOutputPort("push_measured"), wrench.GetInputPort("measured"))
        b.Connect(wrench.GetOutputPort("spatial_forces"),
                  plant.get_applied_spatial_force_input_port())
    elif wrenches:
        w = wrenches[0]
        wrench = add("wrench_disturbance", WrenchDisturbance(
            plant, s.robot.end_effector_frame, w.force, w.moment, w.start, w.stop))
        b.Connect(wrench.GetOutputPort("spatial_forces"),
                  plant.get_applied_spatial_force_input_port())
    measured = live is not None or (wrench is not None and wrenches[0].measured)
    # F/T sensor: contact on the tool plus a measured push, held per period.
    sensor = None
    if s.robot.tool is not None or measured:
        fs = s.robot.ft_sensor
        sensor = add("ft_sensor", ForceTorqueSensor(
            plant, s.robot.end_effector_frame, c.task_axes, T, measured_wrench=measured,
            noise_std=broadcast(fs.noise_std, m), seed=fs.seed, time_constant=fs.time_constant))
        b.Connect(plant.get_contact_results_output_port(), sensor.GetInputPort("contact_results"))
        b.Connect(plant.get_state_output_port(), sensor.GetInputPort("plant_state"))
        if measured:
            b.Connect(wrench.GetOutputPort("measured_wrench" if live is not None else "wrench"),
                      sensor.GetInputPort("measured_wrench"))
        if ctrl.HasInputPort("external_wrench"):
            b.Connect(sensor.GetOutputPort("external_wrench"),
                      ctrl.GetInputPort("external_wrench"))

    for add_on in add_ons:
        sys.update(add_on(b, plant, scene_graph, dict(sys, reference_port=ref_port)))

    # Loggers, all sampled at the controller period. (One logger on a Multiplexer of all the
    # ports measured no faster.)
    signals: Dict[str, LoggedSignal] = {}

    def log(port, names_and_slices, name):
        logger = LogVectorOutput(port, b, publish_period=T)
        logger.set_name(f"log_{name}")
        for sig, (start, stop) in names_and_slices.items():
            signals[sig] = LoggedSignal(logger, start, stop)

    log(ctrl.GetOutputPort("task_state"), {"x": (0, m), "xdot": (m, 2 * m)}, "task_state")
    log(ref_port, {"xd": (0, m), "xd_dot": (m, 2 * m)}, "reference")
    if live is not None:            # the control changes, as signals
        log(live.GetOutputPort("switches"), {"switches": (0, 3)}, "switches")
        log(live.GetOutputPort("impedance_gains"), {"impedance_gains": (0, 2 * m)}, "gains")
        log(live.GetOutputPort("push"), {"push": (0, 3)}, "push")
        log(live.GetOutputPort("push_measured"), {"push_measured": (0, 1)}, "push_measured")
        log(live.GetOutputPort("joint_amplitude"), {"joint_amplitude": (0, 1)}, "amplitude")
    log(plant.get_state_output_port(), {"q": (0, n), "v": (n, 2 * n)}, "plant_state")
    log(torque, {"tau": (0, n)}, "tau")
    log(dist.get_output_port(0), {"tau_dist": (0, n)}, "tau_dist")
    if fr is not None:
        log(friction.get_output_port(), {"tau_friction": (0, n)}, "tau_friction")
    if wrench is not None:
        log(wrench.GetOutputPort("wrench"), {"wrench": (0, 6)}, "wrench")
    if contact is not None and contact.environment_geometry:
        k = len(contact.environment_geometry)
        forces = add("environment_forces", EnvironmentForces(contact.environment_geometry))
        b.Connect(plant.get_contact_results_output_port(), forces.get_input_port())
        log(forces.get_output_port(), {"f_objects": (0, 3 * k)}, "object_forces")
    if sensor is not None:
        log(sensor.GetOutputPort("external_wrench"), {"f_ext": (0, m)}, "f_ext")
        log(sensor.GetOutputPort("wrench"), {"ft_wrench": (0, 6)}, "ft_wrench")
        log(sensor.GetOutputPort("penetration"), {"penetration": (0, 1)}, "penetration")
        if s.plant_config.contact_model != "point" and any(
                ct.model != "point" for ct in scenario_materials(s)):
            log(sensor.GetOutputPort("hydroelastic_contact"),
                {"contact_area": (0, 1), "peak_pressure": (1, 2)}, "hydroelastic_contact")
    if ctrl.has["torque_limits"] or s.robot.effort_limits == "urdf":
        log(ctrl.GetOutputPort("generalized_force_raw"), {"tau_raw": (0, n)}, "tau_raw")
        log(ctrl.GetOutputPort("saturation"), {"saturated": (0, n)}, "saturation")
        # net_actuation is in actuator order: logged as B u, in velocity order like tau.
        to_velocity = add("net_actuation_by_joint",
                          MatrixGain(np.asarray(plant.MakeActuationMatrix(), dtype=float)))
        b.Connect(plant.get_net_actuation_output_port(), to_velocity.get_input_port())
        log(to_velocity.get_output_port(), {"tau_net": (0, n)}, "net_actuation")
    log(ctrl.GetOutputPort("u_nominal"), {"u_nom": (0, m)}, "u_nom")
    log(ctrl.GetOutputPort("u"), {"u": (0, m)}, "u")
    if ctrl.has["dob"]:
        log(ctrl.GetOutputPort("disturbance_estimate"), {"d_hat": (0, m)}, "d_hat")
    if ctrl.has["joint_dob"]:
        log(ctrl.GetOutputPort("joint_disturbance_estimate"), {"d_hat_q": (0, n)}, "d_hat_q")
    if ctrl.has["ismc"]:
        log(ctrl.GetOutputPort("sliding_variable"), {"s": (0, m)}, "s")
        log(ctrl.GetOutputPort("u_ismc"), {"u_ismc": (0, m)}, "u_ismc")
    diagram = b.Build()
    diagram.set_name(s.name)
    notices = list(robot_info.notices) + contact_notices(s)
    if ctrl.uncompensated_damping:
        notices.append("URDF joint damping left to the DOB (D T / A_ii >= 0.5, compensating it "
                       "from sampled velocities would be unstable) on " + ", ".join(
                           f"{j} ({r:.2g})" for j, r in ctrl.uncompensated_damping.items()))
    return ClosedLoop(diagram=diagram, plant=plant, systems=sys, controller=ctrl, signals=signals,
                      n=n, m=m, notices=notices,
                      velocity_limits=[float(v) for v in robot_info.velocity_limits],
                      measured_wrench=measured and live is None,
                      objects=[o.name for o in s.environment])
