"""A scenario's controller against another simulator: the Panda of panda_circle in MuJoCo.

The public route from a scenario to its parts builds the controller and the reference
exactly as ``drake-imp run`` does; MuJoCo (``pip install mujoco``, the ``test`` extra)
simulates the robot from the same URDF, and the loop is stepped by hand at the controller
period, like a robot driver:

    1. read MuJoCo's joint state, reorder it to the model's velocity order (by joint name);
    2. evaluate the controller's ``generalized_force`` (velocity order) and apply it, plus the
       scenario's joint disturbance, as MuJoCo generalized forces (``qfrc_applied``) held
       over one MuJoCo step of T;
    3. advance the controller's Simulator to t + T (its DOB / ISMC states update).

    .venv/bin/python examples/mujoco_plant.py [--duration 10]

MuJoCo gets the URDF's kinematics and inertias only: visuals and collision geometry are
dropped, the scenario's locked joints become fixed joints, mimic tags go.
"""
from __future__ import annotations

import argparse
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

import drake_imp
from drake_imp.sim.robot import resolve_url

REPO = Path(__file__).resolve().parent.parent
SCENARIO = REPO / "scenarios" / "panda_circle.yaml"


def mujoco_model(s):
    """(MjModel, joint names in MuJoCo's order) of the scenario's robot."""
    import mujoco
    root = ET.fromstring(resolve_url(s.robot.urdf, s.robot.packages).read_text())
    for link in root.findall("link"):
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                link.remove(element)
    for joint in root.findall("joint"):
        for mimic in joint.findall("mimic"):
            joint.remove(mimic)
        if joint.get("name") in s.robot.locked_joints:     # locked at 0 in panda_circle
            assert s.robot.locked_joints[joint.get("name")] == 0.0
            joint.set("type", "fixed")
            for child in list(joint):
                if child.tag in ("axis", "limit", "dynamics"):
                    joint.remove(child)
    compiler = ET.SubElement(ET.SubElement(root, "mujoco"), "compiler")
    compiler.set("discardvisual", "true")
    compiler.set("balanceinertia", "false")
    model = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    model.opt.timestep = s.controller.period
    model.opt.gravity[:] = s.robot.gravity
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
    return model, names


def joint_disturbance(s, n: int):
    """The scenario's sinusoidal joint disturbance as a function of t (velocity order)."""
    terms = [d for d in (s.disturbance or []) if d.type == "sinusoid"]
    if len(terms) != len(s.disturbance or []):
        raise ValueError("this example applies sinusoidal joint disturbances only")

    def tau(t: float) -> np.ndarray:
        out = np.zeros(n)
        for d in terms:
            out += np.broadcast_to(np.asarray(d.amplitude, dtype=float), (n,)) * np.sin(
                d.angular_frequency * t + d.phase)
        return out
    return tau


def run(case: str, duration: float | None = None):
    """(t, x) of ``case`` of panda_circle with MuJoCo as the plant."""
    import mujoco
    s = drake_imp.load_experiment(SCENARIO, duration=duration).cases[case]
    model_plant = drake_imp.load_robot(s)
    order = [model_plant.get_joint(j).name() for j in model_plant.GetJointIndices()
             if model_plant.get_joint(j).num_velocities() == 1]
    order.sort(key=lambda name: model_plant.GetJointByName(name).velocity_start())
    mj, mj_names = mujoco_model(s)
    if sorted(mj_names) != sorted(order):
        raise ValueError(f"MuJoCo's joints {mj_names} are not the model's {order}")
    qadr = np.array([mj.jnt_qposadr[mj_names.index(j)] for j in order])
    vadr = np.array([mj.jnt_dofadr[mj_names.index(j)] for j in order])
    n, T = len(order), s.controller.period

    builder = DiagramBuilder()
    controller = builder.AddSystem(drake_imp.make_controller(s))
    reference = builder.AddSystem(drake_imp.make_reference(s))
    builder.Connect(reference.get_output_port(), controller.GetInputPort("reference"))
    builder.ExportInput(controller.GetInputPort("estimated_state"), "estimated_state")
    builder.ExportOutput(controller.GetOutputPort("generalized_force"), "generalized_force")
    builder.ExportOutput(controller.GetOutputPort("task_state"), "task_state")
    brain = builder.Build()
    sim = Simulator(brain)
    ctx = sim.get_mutable_context()
    state_in = brain.GetInputPort("estimated_state")
    tau_out, x_out = brain.GetOutputPort("generalized_force"), brain.GetOutputPort("task_state")

    data = mujoco.MjData(mj)
    data.qpos[qadr] = s.robot.initial_positions
    if s.robot.initial_velocities is not None:
        data.qvel[vadr] = s.robot.initial_velocities
    mujoco.mj_forward(mj, data)
    disturbance = joint_disturbance(s, n)
    state = np.concatenate([data.qpos[qadr], data.qvel[vadr]])
    state_in.FixValue(ctx, state)
    sim.Initialize()                    # the ISMC seats s(0) = 0 on the state just read
    steps = int(round(s.duration / T))
    t, x = np.zeros(steps + 1), np.zeros((steps + 1, controller.m))
    for k in range(steps + 1):
        state = np.concatenate([data.qpos[qadr], data.qvel[vadr]])
        state_in.FixValue(ctx, state)                       # 1. measure
        tau = tau_out.Eval(ctx)                             # 2. command
        t[k], x[k] = ctx.get_time(), x_out.Eval(ctx)[:controller.m]
        if not np.all(np.isfinite(state)) or k == steps:
            break
        data.qfrc_applied[:] = 0.0
        data.qfrc_applied[vadr] = tau + disturbance(k * T)
        mujoco.mj_step(mj, data)                            # held over [t, t + T]
        sim.AdvanceTo((k + 1) * T)                          # 3. controller state update
    return t, x


def deviations(duration: float | None = None) -> dict:
    """Max deviation from MuJoCo's nominal of the impedance and proposed cases [m, rad]."""
    t, nominal = run("nominal", duration)
    out = {}
    for case in ("impedance", "proposed"):
        _, x = run(case, duration)
        out[case] = (float(np.linalg.norm(x[:, :3] - nominal[:, :3], axis=1).max()),
                     float(np.linalg.norm(x[:, 3:] - nominal[:, 3:], axis=1).max()))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--duration", type=float, help="override the scenario's 10 s")
    a = p.parse_args()
    for case, (dev_m, dev_rad) in deviations(a.duration).items():
        print(f"{case:10s} max deviation from MuJoCo's nominal: {dev_m * 1e3:.3f} mm, "
              f"{dev_rad * 1e3:.3f} mrad")


if __name__ == "__main__":
    main()
