"""build_diagram(scenario) -> the wired closed loop and handles to its loggers.

    reference ─► impedance_law ─u_nom─►┐
    task_model ─task_state─►           ├─ u_sum ─u─► task_space_actuator ─tau─► plant
    ismc (z) ───────────────u_ismc────►┤    │                                    ▲
    dob (Q filter) ◄──x', u──────────-d_hat─┘          disturbance ─tau_dist─────┘
    joint_dob (Q filter) ◄── q', q''_cmd ──► d_hat_q ──► task_space_actuator (via N^T)

Digital control: every controller system runs at ``controller.period``. With a discrete plant
whose step equals the period, the torque is a direct function of the sampled state and the
plant holds it over its step (exact zero-order hold, no extra delay). With a continuous plant
(``time_step: 0``) a ZeroOrderHold samples the torque at each tick, again without delay (the
continuous state does not jump at the tick). With a discrete plant stepping *faster* than the
controller, the ZeroOrderHold adds one plant step of delay (documented limitation).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, System
from pydrake.systems.primitives import (Adder, ConstantVectorSource, Demultiplexer, Gain,
                                        LogVectorOutput, VectorLogSink, ZeroOrderHold)

from .robot import add_simulated_plant, make_controller_model
from .scenario import Scenario, broadcast
from .systems.disturbance import DisturbanceSource, make_sine_disturbance
from .systems.dob import JOINT_PORTS, DisturbanceObserver, make_disturbance_observer
from .systems.impedance import ImpedanceLaw, make_impedance_gain
from .systems.ismc import IntegralSlidingMode
from .systems.reference import ReferenceTrajectory, make_reference_source
from .systems.task_space_actuator import TaskSpaceActuator
from .systems.task_state import TaskSpaceModel, axis_rows, compute_task_dynamics
from .systems.tracking_error import make_tracking_error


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
    signals: Dict[str, LoggedSignal] = field(default_factory=dict)
    n: int = 0
    m: int = 0


IMPLEMENTATIONS = ("fast", "reference")


def initial_task_velocity(model, model_ctx, frame: str, task_axes, s: Scenario) -> np.ndarray:
    """x'(0) = J(q0) v0 through the controller's model (for state that C++ systems cannot set
    in an initialization event)."""
    n = model.num_velocities()
    v0 = np.zeros(n) if s.robot.initial_velocities is None else np.asarray(
        s.robot.initial_velocities, dtype=float)
    state = np.concatenate([np.asarray(s.robot.initial_positions, dtype=float), v0])
    return compute_task_dynamics(model, model_ctx.Clone(), model.GetFrameByName(frame),
                                 axis_rows(task_axes), state).xdot


def make_reference(s: Scenario, m: int, fast: bool = True) -> System:
    r = s.reference
    if r.type == "setpoint":
        args = (np.zeros(m), np.zeros(m), np.zeros(m), broadcast(r.position, m))
    else:
        args = (broadcast(r.amplitude, m), broadcast(r.angular_frequency, m),
                broadcast(r.phase, m), broadcast(r.center, m))
    return make_reference_source(*args) if fast else ReferenceTrajectory(*args)


def build_diagram(s: Scenario, meshcat=None, implementation: str = "fast") -> ClosedLoop:
    """Wire the scenario's closed loop. ``s.robot.urdf`` must be resolved (load_experiment
    does that). ``meshcat``: optional pydrake Meshcat to attach a visualizer to.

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
    plant, scene_graph = add_simulated_plant(b, s.robot.urdf, s.robot.gravity, s.plant_config)
    n = plant.num_velocities()
    m = len(c.task_axes)
    model, model_ctx = make_controller_model(
        s.robot.urdf, s.robot.gravity, c.model.mass_scale, c.model.payload_mass,
        s.robot.end_effector_frame)
    sys: Dict[str, System] = {"plant": plant}

    def add(name: str, system: System) -> System:
        system.set_name(name)
        sys[name] = b.AddSystem(system)
        return system

    task = add("task_model", TaskSpaceModel(model, model_ctx, s.robot.end_effector_frame,
                                            c.task_axes, reference_math=not fast))
    b.Connect(plant.get_state_output_port(), task.get_input_port(0))
    ref = add("reference", make_reference(s, m, fast))
    K = broadcast(c.impedance.stiffness, m)
    B = broadcast(c.impedance.damping, m)
    imp = add("impedance_law", make_impedance_gain(K, B) if fast else ImpedanceLaw(K, B))
    b.Connect(task.GetOutputPort("task_state"), imp.GetInputPort("task_state"))
    b.Connect(ref.get_output_port(), imp.GetInputPort("reference"))

    terms = [imp.GetOutputPort("u_nominal")]
    ismc = None
    if c.ismc is not None:
        err = add("tracking_error", make_tracking_error(m))
        b.Connect(task.GetOutputPort("task_state"), err.GetInputPort("task_state"))
        b.Connect(ref.get_output_port(), err.GetInputPort("reference"))
        ismc = add("ismc", IntegralSlidingMode(K, B, c.ismc.d_max, c.ismc.boundary_layer, T))
        b.Connect(err.GetOutputPort("error_state"), ismc.GetInputPort("error_state"))
        terms.append(ismc.GetOutputPort("u_ismc"))
    dob = None
    if c.dob is not None:
        if fast:
            dob = add("dob", make_disturbance_observer(
                m, c.dob.time_constant, c.dob.order, T, initial_velocity=initial_task_velocity(
                    model, model_ctx, s.robot.end_effector_frame, c.task_axes, s)))
        else:
            dob = add("dob", DisturbanceObserver(m, c.dob.time_constant, c.dob.order, T))
        neg = add("negate_d_hat", Gain(-1.0, m))
        if fast:    # x' sliced out of task_state in C++ (one Python callback less per tick)
            split = add("task_state_split", Demultiplexer([m, m]))
            b.Connect(task.GetOutputPort("task_state"), split.get_input_port())
            velocity = split.get_output_port(1)
        else:
            velocity = task.GetOutputPort("task_velocity")
        b.Connect(velocity, dob.GetInputPort("task_velocity"))
        b.Connect(dob.GetOutputPort("disturbance_estimate"), neg.get_input_port())
        terms.append(neg.get_output_port())
    usum = add("u_sum", Adder(len(terms), m))
    for i, port in enumerate(terms):
        b.Connect(port, usum.get_input_port(i))
    if dob is not None:
        b.Connect(usum.get_output_port(), dob.GetInputPort("u_applied"))

    ns = c.nullspace
    joint_dob = ns is not None and ns.dob_time_constant is not None
    act = add("task_space_actuator", TaskSpaceActuator(
        n, m, posture=None if ns is None else (ns.posture or s.robot.initial_positions),
        stiffness=0.0 if ns is None else ns.stiffness, damping=0.0 if ns is None else ns.damping,
        joint_dob=joint_dob))
    b.Connect(task.GetOutputPort("task_dynamics"), act.GetInputPort("task_dynamics"))
    b.Connect(usum.get_output_port(), act.GetInputPort("u_command"))
    jdob = None
    if joint_dob:
        joint_v = add("plant_state_split", Demultiplexer([n, n]))
        b.Connect(plant.get_state_output_port(), joint_v.get_input_port())
        v0 = (np.zeros(n) if s.robot.initial_velocities is None
              else np.asarray(s.robot.initial_velocities, dtype=float))
        jdob = add("joint_dob", make_disturbance_observer(
            n, ns.dob_time_constant, 2, T, initial_velocity=v0, ports=JOINT_PORTS) if fast
            else DisturbanceObserver(n, ns.dob_time_constant, 2, T, ports=JOINT_PORTS))
        b.Connect(joint_v.get_output_port(1), jdob.GetInputPort("joint_velocity"))
        b.Connect(act.GetOutputPort("joint_acceleration_command"),
                  jdob.GetInputPort("joint_acceleration_command"))
        b.Connect(jdob.GetOutputPort("joint_acceleration_disturbance_estimate"),
                  act.GetInputPort("joint_acceleration_disturbance_estimate"))
    ts = s.plant_config.time_step
    if ts > 0 and abs(ts - T) <= 1e-12 * T:
        b.Connect(act.get_output_port(0), plant.get_actuation_input_port())
    else:
        zoh = add("zero_order_hold", ZeroOrderHold(T, n))
        b.Connect(act.get_output_port(0), zoh.get_input_port())
        b.Connect(zoh.get_output_port(), plant.get_actuation_input_port())

    d = s.disturbance
    if d is None:
        dist = add("disturbance", ConstantVectorSource(np.zeros(n)))
    elif fast and d.type == "sinusoid":
        dist = add("disturbance", make_sine_disturbance(n, broadcast(d.amplitude, n),
                                                        d.angular_frequency, d.phase))
    else:
        dist = add("disturbance", DisturbanceSource(
            n, d.type, amplitude=broadcast(d.amplitude, n), angular_frequency=d.angular_frequency,
            phase=d.phase, value=broadcast(d.value, n), start=d.start))
    b.Connect(dist.get_output_port(0), plant.get_applied_generalized_force_input_port())

    if meshcat is not None:
        from .viz import add_visualizer
        sys["meshcat_visualizer"] = add_visualizer(b, scene_graph, meshcat)

    # Loggers, all sampled at the controller period. (One logger on a Multiplexer of all the
    # ports measured no faster.)
    signals: Dict[str, LoggedSignal] = {}

    def log(port, names_and_slices, name):
        logger = LogVectorOutput(port, b, publish_period=T)
        logger.set_name(f"log_{name}")
        for sig, (start, stop) in names_and_slices.items():
            signals[sig] = LoggedSignal(logger, start, stop)

    log(task.GetOutputPort("task_state"), {"x": (0, m), "xdot": (m, 2 * m)}, "task_state")
    log(ref.get_output_port(), {"xd": (0, m), "xd_dot": (m, 2 * m)}, "reference")
    log(plant.get_state_output_port(), {"q": (0, n), "v": (n, 2 * n)}, "plant_state")
    log(act.get_output_port(0), {"tau": (0, n)}, "tau")
    log(dist.get_output_port(0), {"tau_dist": (0, n)}, "tau_dist")
    log(imp.GetOutputPort("u_nominal"), {"u_nom": (0, m)}, "u_nom")
    log(usum.get_output_port(), {"u": (0, m)}, "u")
    if dob is not None:
        log(dob.GetOutputPort("disturbance_estimate"), {"d_hat": (0, m)}, "d_hat")
    if jdob is not None:
        log(jdob.GetOutputPort("joint_acceleration_disturbance_estimate"), {"d_hat_q": (0, n)},
            "d_hat_q")
    if ismc is not None:
        log(ismc.GetOutputPort("sliding_variable"), {"s": (0, m)}, "s")
        log(ismc.GetOutputPort("u_ismc"), {"u_ismc": (0, m)}, "u_ismc")
    diagram = b.Build()
    diagram.set_name(s.name)
    return ClosedLoop(diagram=diagram, plant=plant, systems=sys, signals=signals, n=n, m=m)
