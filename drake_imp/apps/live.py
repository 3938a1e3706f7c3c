"""A live session: the case runs in real time with Meshcat, and a person pushes the hand,
turns the DOB, the ISMC and force awareness on and off and changes the impedance.

    drake-imp live scenarios/paper_fig2_3.yaml --case proposed

Every control is a Meshcat slider (on/off switches are 0/1 sliders, so that a test, or a
script, drives a session with ``meshcat.SetSliderValue`` exactly as a person would in the
browser). ``LiveControls`` samples the panel into its state every ``poll`` seconds and feeds
the controller's run-time inputs (``switches``, ``impedance_gains``), the push on the hand
and the joint-disturbance amplitude: the diagram is never rebuilt. ``LiveScene`` draws the
reference, the hand's trail and the measured force as an arrow. On exit the session is
written like a run (npz with the control signals, metrics, figures, a replay HTML).
"""
from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from drake_imp.control.blocks.switches import SWITCHES
from drake_imp.control.config import impedance_axes, per_item
from drake_imp.sim.diagram import Wiring
from drake_imp.sim.schema import Scenario
from drake_imp.sim.systems.disturbance import PushWrench, ScaledSine

LINEAR = ("x", "y", "z")
STOP = "Stop"


@dataclass
class Panel:
    """The slider names of a session (what a person sees in the Meshcat panel)."""
    push: Dict[str, str] = field(default_factory=lambda: {a: f"push {a} [N]" for a in LINEAR})
    measured: str = "push measured by F/T (0/1)"
    amplitude: str = "joint disturbance [N m]"
    switches: Dict[str, str] = field(default_factory=lambda: {
        "dob": "DOB on (0/1)", "ismc": "ISMC on (0/1)", "force_aware": "force aware (0/1)"})
    stiffness: str = "stiffness K [1/s^2]"
    damping_ratio: str = "damping ratio"
    #: With a collision monitor: a push on a link before the hand that no sensor measures.
    link_push: Dict[str, str] = field(default_factory=lambda: {
        a: f"push link {a} [N]" for a in LINEAR})


def pushed_link(plant) -> str:
    """The link a live session's link push acts on: the child of the joint two before the
    last (the paper's arm: link 6; the Panda: its forearm), a link before the hand."""
    from drake_imp.control.controller import joint_name
    names = [joint_name(plant, i) for i in range(plant.num_velocities())]
    joint = plant.GetJointByName(names[max(0, len(names) - 3)])
    return joint.child_body().name()


class LiveControls(LeafSystem):
    """Outputs ``switches`` (3: DOB, ISMC, force awareness), ``impedance_gains`` (2m: K,
    B = 2 zeta sqrt(K)), ``push`` (3, N, world axes), ``push_measured`` (1),
    ``joint_amplitude`` (1, N m) and, for setpoint scenarios, ``reference`` (3m) from
    MeshcatPoseSliders' target. The panel is read into discrete state every ``poll`` s."""

    def __init__(self, meshcat, s: Scenario, case: str, poll: float = 0.01,
                 panel: Optional[Panel] = None):
        super().__init__()
        self.meshcat, self.panel = meshcat, panel or Panel()
        c = s.controller
        self.axes = list(c.task_axes)
        m = self.m = len(self.axes)
        imp = impedance_axes(c.impedance, self.axes)
        K0, B0 = float(imp.K[0]), float(imp.B[0])
        zeta0 = B0 / (2.0 * math.sqrt(K0)) if K0 > 0 else 1.0
        sines = [d for d in (s.disturbance or []) if d.type == "sinusoid"]
        a0 = float(sines[0].amplitude[0]) if sines else 0.0
        p = self.panel
        meshcat.AddButton(f"case: {case}")
        meshcat.AddButton(STOP)
        for a in LINEAR:
            if a in self.axes:
                meshcat.AddSlider(p.push[a], -100.0, 100.0, 0.5, 0.0)
        meshcat.AddSlider(p.measured, 0.0, 1.0, 1.0, 1.0)
        meshcat.AddSlider(p.amplitude, 0.0, max(1000.0, 2 * a0), 1.0, a0)
        defaults = {"dob": c.dob is not None, "ismc": c.ismc is not None,
                    "force_aware": c.external_force.dob or c.external_force.ismc}
        for k in SWITCHES:
            meshcat.AddSlider(p.switches[k], 0.0, 1.0, 1.0, float(defaults[k]))
        meshcat.AddSlider(p.stiffness, 10.0, 2000.0, 10.0, K0)
        meshcat.AddSlider(p.damping_ratio, 0.1, 3.0, 0.05, round(zeta0, 2))
        self.monitor = c.collision is not None
        if self.monitor:
            for a in LINEAR:
                meshcat.AddSlider(p.link_push[a], -500.0, 500.0, 1.0, 0.0)
        self._pose_sliders = None
        if s.reference.type == "setpoint":
            from pydrake.math import RigidTransform
            from pydrake.visualization import MeshcatPoseSliders
            goal = np.zeros(3)
            lin = [a for a in self.axes if a in LINEAR]
            for a, v in zip(lin, per_item(s.reference.position, len(lin))):
                goal[LINEAR.index(a)] = v
            visible = [False, False, False] + [a in lin for a in LINEAR]
            self._pose_sliders = MeshcatPoseSliders(
                meshcat, initial_pose=RigidTransform(goal), prefix="target",
                lower_limit=[-np.pi] * 3 + list(goal - 1.0),
                upper_limit=[np.pi] * 3 + list(goal + 1.0),
                step=[0.01] * 3 + [0.005] * 3, visible=visible)
            self._goal = goal
        # State: switches 3, gains 2m, push 3, measured 1, amplitude 1, target 3, link push 3.
        self._n = 3 + 2 * m + 3 + 1 + 1 + 3 + 3
        self.DeclareDiscreteState(self._read())
        self.DeclarePeriodicDiscreteUpdateEvent(poll, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        o = 0
        for name, size in (("switches", 3), ("impedance_gains", 2 * m), ("push", 3),
                           ("push_measured", 1), ("joint_amplitude", 1)):
            self.DeclareVectorOutputPort(name, size, self._slice(o, size),
                                         prerequisites_of_calc={self.xd_ticket()})
            o += size
        if self._pose_sliders is not None:
            self.DeclareVectorOutputPort("reference", 3 * m, self._calc_reference,
                                         prerequisites_of_calc={self.xd_ticket()})
        if self.monitor:
            self.DeclareVectorOutputPort("link_push", 3, self._slice(self._n - 3, 3),
                                         prerequisites_of_calc={self.xd_ticket()})

    def _read(self) -> np.ndarray:
        mc, p, m = self.meshcat, self.panel, self.m
        sw = [mc.GetSliderValue(p.switches[k]) for k in SWITCHES]
        K = max(mc.GetSliderValue(p.stiffness), 1e-6)
        B = 2.0 * mc.GetSliderValue(p.damping_ratio) * math.sqrt(K)
        push = [mc.GetSliderValue(p.push[a]) if a in self.axes else 0.0 for a in LINEAR]
        target = np.zeros(3)
        if self._pose_sliders is not None:
            names = set(mc.GetSliderNames())
            target = np.array([mc.GetSliderValue(f"target_{a}") if f"target_{a}" in names
                               else self._goal[i] for i, a in enumerate(LINEAR)])
        link = [mc.GetSliderValue(p.link_push[a]) for a in LINEAR] if self.monitor else \
            [0.0, 0.0, 0.0]
        return np.concatenate([sw, [K] * m, [B] * m, push,
                               [mc.GetSliderValue(p.measured)],
                               [mc.GetSliderValue(p.amplitude)], target, link])

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        discrete_state.set_value(0, self._read())

    def _slice(self, start: int, size: int):
        def calc(context: Context, output: BasicVector) -> None:
            output.SetFromVector(context.get_discrete_state(0).get_value()[start:start + size])
        return calc

    def _calc_reference(self, context: Context, output: BasicVector) -> None:
        target = context.get_discrete_state(0).get_value()[-6:-3]
        xd = [target[LINEAR.index(a)] if a in LINEAR else 0.0 for a in self.axes]
        output.SetFromVector(np.concatenate([xd, np.zeros(2 * self.m)]))


class LiveScene(LeafSystem):
    """Publishes to Meshcat every ``period``: the reference as a green ball, the hand's last
    ``trail_s`` seconds as a line, the measured force as a red arrow (1 cm per N)."""

    def __init__(self, meshcat, task_axes, m: int, period: float = 1 / 30, trail_s: float = 3.0,
                 scale: float = 1.0):
        super().__init__()
        from pydrake.geometry import Rgba, Sphere
        self.meshcat, self.axes, self.m = meshcat, list(task_axes), m
        self._x = self.DeclareVectorInputPort("task_state", 2 * m)
        self._r = self.DeclareVectorInputPort("reference", 3 * m)
        self._f = self.DeclareVectorInputPort("external_wrench", m)
        self._collision = self.DeclareVectorInputPort("collision_state", 4)
        self._trail: List[np.ndarray] = []
        self._keep = max(2, int(trail_s / period))
        self._scale = scale
        meshcat.SetObject("/live/reference", Sphere(0.05 * scale), Rgba(0.1, 0.7, 0.2, 1))
        self.DeclarePeriodicPublishEvent(period, 0.0, self._publish)

    def _to3(self, v) -> np.ndarray:
        p = np.zeros(3)
        for j, a in enumerate(self.axes):
            if a in LINEAR:
                p[LINEAR.index(a)] = v[j]
        return p

    def _publish(self, context: Context) -> None:
        from pydrake.geometry import Rgba
        from pydrake.math import RigidTransform
        x = self._to3(self._x.Eval(context)[:self.m])
        self.meshcat.SetTransform("/live/reference",
                                  RigidTransform(self._to3(self._r.Eval(context)[:self.m])))
        self._trail = (self._trail + [x])[-self._keep:]
        collision = self._collision.Eval(context)[0] > 0.5   # the trail turns red
        if len(self._trail) > 1:
            self.meshcat.SetLine("/live/trail", np.asfortranarray(np.array(self._trail).T), 2.0,
                                 Rgba(0.9, 0.1, 0.1, 1) if collision else
                                 Rgba(0.1, 0.4, 0.9, 1))
        f = self._to3(self._f.Eval(context))
        tip = x + 0.01 * self._scale * f
        self.meshcat.SetLine("/live/force", np.asfortranarray(np.stack([x, tip], axis=1)),
                             4.0, Rgba(0.9, 0.1, 0.1, 1))


class LiveWiring(Wiring):
    """The live session's changes to the scenario's loop: the panel (LiveControls) drives
    the controller's run-time inputs (switches, impedance gains), the reference (pose
    target, when it has one), the joint disturbance's amplitude (A sin(w t), w the scenario's
    first sinusoid's) and a push on the hand that the F/T sensor measures or not."""
    live_controller = True
    measured_wrench = True

    def __init__(self, controls: LeafSystem):
        self.controls = controls

    def connect_controller(self, b, ctrl) -> None:
        controls = self.controls
        controls.set_name("live_controls")
        b.AddSystem(controls)
        b.Connect(controls.GetOutputPort("switches"), ctrl.GetInputPort("switches"))
        b.Connect(controls.GetOutputPort("impedance_gains"),
                  ctrl.GetInputPort("impedance_gains"))

    def reference_port(self, b):
        if self.controls.HasOutputPort("reference"):
            return self.controls.GetOutputPort("reference")
        return None

    def joint_disturbance(self, s: Scenario, n: int):
        sines = [d for d in (s.disturbance or []) if d.type == "sinusoid"]
        return ScaledSine(n, sines[0].angular_frequency if sines else 1.0)

    def connect_joint_disturbance(self, b, source) -> None:
        b.Connect(self.controls.GetOutputPort("joint_amplitude"),
                  source.GetInputPort("amplitude"))

    def wrench(self, b, plant, s: Scenario):
        link = pushed_link(plant) if self.controls.monitor else None
        push = PushWrench(plant, s.robot.end_effector_frame, link=link)
        push.set_name("push")
        b.AddSystem(push)
        b.Connect(self.controls.GetOutputPort("push"), push.GetInputPort("push"))
        if link is not None:
            b.Connect(self.controls.GetOutputPort("link_push"), push.GetInputPort("link_push"))
        b.Connect(self.controls.GetOutputPort("push_measured"), push.GetInputPort("measured"))
        return push

    def log(self, log, m: int) -> None:
        c = self.controls               # the control changes, as signals
        log(c.GetOutputPort("switches"), {"switches": (0, 3)}, "switches")
        log(c.GetOutputPort("impedance_gains"), {"impedance_gains": (0, 2 * m)}, "gains")
        log(c.GetOutputPort("push"), {"push": (0, 3)}, "push")
        log(c.GetOutputPort("push_measured"), {"push_measured": (0, 1)}, "push_measured")
        log(c.GetOutputPort("joint_amplitude"), {"joint_amplitude": (0, 1)}, "amplitude")
        if c.monitor:
            log(c.GetOutputPort("link_push"), {"link_push": (0, 3)}, "link_push")


@dataclass
class LiveSession:
    """A case built for live control: ``advance(t)`` runs it (in real time if the rate is
    set); ``result()`` collects the logs; ``meshcat.web_url()`` is the page."""
    scenario: Scenario
    case: str
    meshcat: object
    loop: object = None
    simulator: object = None
    controls: Optional[LiveControls] = None
    panel: Panel = field(default_factory=Panel)

    @classmethod
    def build(cls, s: Scenario, case: str, meshcat=None, realtime_rate: float = 1.0,
              poll: float = 0.01, implementation: Optional[str] = None) -> "LiveSession":
        """``implementation``: the controller's form (None: the scenario's
        controller.implementation, else the blocks)."""
        from drake_imp.apps.replay import make_meshcat, visualizer_add_on
        from drake_imp.sim.diagram import build_diagram
        if s.controller.collision is not None and not s.controller.collision.ft_wrench:
            s = copy.deepcopy(s)        # the session's push on the hand is measured
            s.controller.collision.ft_wrench = True
        meshcat = meshcat or make_meshcat()
        self = cls(scenario=s, case=case, meshcat=meshcat)
        self.controls = LiveControls(meshcat, s, case, poll, self.panel)
        m = len(s.controller.task_axes)
        scale = 0.3 if "z" in s.controller.task_axes else 1.0

        def scene(builder, plant, scene_graph, systems):
            drawing = builder.AddSystem(LiveScene(meshcat, s.controller.task_axes, m,
                                                  scale=scale))
            drawing.set_name("live_scene")
            builder.Connect(systems["controller"].GetOutputPort("task_state"),
                            drawing.GetInputPort("task_state"))
            builder.Connect(systems["reference_port"], drawing.GetInputPort("reference"))
            builder.Connect(systems["ft_sensor"].GetOutputPort("external_wrench"),
                            drawing.GetInputPort("external_wrench"))
            builder.Connect(systems["controller"].GetOutputPort("collision_state"),
                            drawing.GetInputPort("collision_state"))
            return {"live_scene": drawing}
        self.loop = build_diagram(s, add_ons=[visualizer_add_on(meshcat), scene],
                                  wiring=LiveWiring(self.controls),
                                  implementation=implementation)
        self.simulator = Simulator(self.loop.diagram)
        ApplySimulatorConfig(s.simulator_config, self.simulator)
        self.simulator.set_target_realtime_rate(realtime_rate)
        ctx = self.simulator.get_mutable_context()
        plant_ctx = self.loop.plant.GetMyMutableContextFromRoot(ctx)
        self.loop.plant.SetPositions(plant_ctx, np.asarray(s.robot.initial_positions))
        if s.robot.initial_velocities is not None:
            self.loop.plant.SetVelocities(plant_ctx, np.asarray(s.robot.initial_velocities))
        vis = self.loop.systems.get("meshcat_visualizer")
        if vis is not None:
            vis.StartRecording(True)      # record for the replay and show it live
        self.simulator.Initialize()
        from drake_imp.apps.replay import set_camera
        x0 = self.loop.controller.GetOutputPort("task_state").Eval(
            self.loop.controller.GetMyContextFromRoot(ctx))[:m]
        hand = np.zeros(3)
        for j, a in enumerate(s.controller.task_axes):
            if a in LINEAR:
                hand[LINEAR.index(a)] = x0[j]
        set_camera(meshcat, s.controller.task_axes, hand)
        return self

    def set(self, name: str, value: float) -> None:
        """Set a panel slider, as a person would (takes effect at the next poll)."""
        self.meshcat.SetSliderValue(name, float(value))

    def advance(self, t: float) -> None:
        self.simulator.AdvanceTo(t)

    def stop_requested(self) -> bool:
        return self.meshcat.GetButtonClicks(STOP) > 0

    def result(self):
        from drake_imp.sim.simulate import collect_result
        ctx = self.simulator.get_context()
        return collect_result(self.loop, ctx, self.scenario, self.case, 0.0)


def run_live(s: Scenario, case: str, out: Path, duration: Optional[float] = None,
             quiet: bool = False, meshcat=None, optional=None,
             implementation: Optional[str] = None) -> Dict[str, float]:
    """Run a live session until Ctrl-C, the Stop button or ``duration``; write it like a run.
    Returns the achieved real-time factor and the simulated time."""
    import sys
    session = LiveSession.build(s, case, meshcat, implementation=implementation)
    url = session.meshcat.web_url()
    print(f"live session of {case!r}: open {url} (Stop button or Ctrl-C to end)",
          file=sys.stderr, flush=True)
    ctx = session.simulator.get_context()
    wall0, t = time.perf_counter(), 0.0
    try:
        while duration is None or t < duration - 1e-9:
            t = min(t + 0.05, duration) if duration is not None else t + 0.05
            session.advance(t)
            if session.stop_requested():
                break
    except KeyboardInterrupt:
        pass
    wall = time.perf_counter() - wall0
    sim_t = ctx.get_time()
    r = session.result()
    r.wall_s = wall
    write_session(session, r, out, optional,
                  say=None if quiet else (lambda m: print(m, file=sys.stderr, flush=True)))
    rtf = sim_t / wall if wall > 0 else 0.0
    if not quiet:
        print(f"ran {sim_t:.2f} s in {wall:.2f} s (real-time factor {rtf:.3f}); wrote {out}/",
              file=sys.stderr)
    return {"realtime_factor": rtf, "simulated_s": sim_t, "wall_s": wall}


def write_session(session: LiveSession, r, out: Path, optional=None, say=None) -> None:
    """npz (with the control signals), metrics.json, figures and a replay HTML. ``optional``:
    a context manager f(what) around the by-products (figures, replay), so that a failing
    tool skips them with a warning instead of failing the session. ``say``: a one-line
    message before each step that takes a while (the figures, the replay)."""
    import json
    from contextlib import nullcontext

    from drake_imp.apps.replay import save_replay
    from drake_imp.results.figures import make_figures
    from drake_imp.results.files import atomic_write_text, save_npz
    from drake_imp.results.metrics import case_metrics
    out.mkdir(parents=True, exist_ok=True)
    save_npz(out / f"{session.case}.npz", r)
    metrics = {session.case: case_metrics(r)}
    atomic_write_text(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    guard = optional or (lambda what: nullcontext())
    say = say or (lambda m: None)
    say(f"writing the figures (PNG) to {out}/ ...")
    with guard("the figures (PNG)"):
        make_figures({session.case: r}, session.scenario.controller.task_axes, session.case,
                     out)
    vis = session.loop.systems.get("meshcat_visualizer")
    if vis is not None:
        say(f"writing the 3-D replay {out}/{session.case}.html ...")
        with guard(f"the 3-D replay {session.case}.html"):
            vis.StopRecording()
            vis.PublishRecording()
            save_replay(session.meshcat, r, out / f"{session.case}.html",
                        session.scenario.controller.task_axes)
