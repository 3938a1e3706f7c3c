"""The robot loop's controller tick in one process: ``RobotControl.handle`` (status in,
command out, then the DOB / ISMC update and the log) fed a recorded status stream, against
the model quantities alone through pydrake, measured interleaved in one run.

    python benchmarks/robot_tick.py [--scenario scenarios/fr3_circle.yaml] [--case proposed]
                                    [--ticks 2000] [--rounds 3] [--collision]
                                    [--forms direct,simulator,fast]
                                    [--states FILE.npz] [--record FILE.npz] [--by-tick]

Forms: ``direct`` (the fused form called on arrays, the robot loop's default), ``simulator``
(the fused form in a Simulator of its diagram), ``fast`` (the block diagram). ``model``: the
model quantities the controller needs at a state, alone (SetPositionsAndVelocities,
CalcMassMatrix, CalcBiasTerm, CalcGravityGeneralizedForces, the hand's transform, its
spatial Jacobian and bias acceleration): the floor a tick cannot go below in pydrake.
``--collision`` adds ``controller.collision: {thresholds: 30}``.

The statuses come from a lockstep run of the case over memq:// (``--record`` writes them,
``--states`` replays them: every form then sees the same robot), with the garbage collector
off as ``RobotControl.run`` serves them. Prints p50 / p99 of each, per round and over all
rounds, and each form's ratio to the model's in the same run. ``--by-tick``: the model
quantities timed after each tick of each form (one plant of their own), so that a burst of the
machine's load falls on both: the ratios of p99 are then the code's, not the moment's.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from drake_imp.sim.scenario import load_experiment  # noqa: E402

SCENARIO, CASE = REPO / "scenarios" / "fr3_circle.yaml", "proposed"


def scenario(path=SCENARIO, case=CASE, collision=False):
    s = load_experiment(Path(path)).cases[case]
    if collision:
        from drake_imp.control.config import CollisionConfig
        s.controller.collision = CollisionConfig(thresholds=30.0)
    return s


def record(ticks: int, s=None):
    """(utime [us], q, v) of ``ticks`` statuses of a lockstep run over memq:// (of ``s``,
    default fr3_circle proposed)."""
    from drake_imp.apps.robot_io import lockstep_in_process
    s = scenario() if s is None else s
    _, station = lockstep_in_process(s, duration=ticks * s.controller.period)
    utime = np.round(station.t * 1e6).astype(np.int64)
    return utime, station["q"], station["v"]


def make_control(s, form: str):
    from pydrake.lcm import DrakeLcm

    from drake_imp.apps.robot_io import RobotControl
    return RobotControl(s, "panda", DrakeLcm("memq://"),
                        implementation="fast" if form == "fast" else "fused",
                        simulator=form == "simulator", warn=lambda *_: None)


def replay(form: str, utime, q, v, ticks: int = None, s=None):
    """Feed the statuses to a fresh RobotControl of ``form`` (of ``s``, default fr3_circle
    proposed); (latency, whole handle) [s] per tick."""
    from drake_imp.apps.robot_io import _no_gc
    control = make_control(scenario() if s is None else s, form)
    ticks = len(utime) if ticks is None else ticks
    handle = np.zeros(ticks)
    with _no_gc():                      # as RobotControl.run serves statuses
        for k in range(ticks):
            t0 = time.perf_counter()
            control.handle(t0, int(utime[k]), q[k], v[k])
            handle[k] = time.perf_counter() - t0
    return control.result()["latency"][:, 0], handle


def model_once(s):
    """A function of (q, v) that computes the model quantities alone (module docstring) on
    a plant and context of its own and returns the time it took [s]."""
    from pydrake.multibody.tree import JacobianWrtVariable

    from drake_imp.sim.parts import make_model_plant
    from drake_imp.sim.schema import robot_description
    plant = make_model_plant(robot_description(s.robot))
    ctx = plant.CreateDefaultContext()
    frame, world = plant.GetFrameByName(s.robot.end_effector_frame), plant.world_frame()
    origin, kv = np.zeros(3), JacobianWrtVariable.kV

    def once(q, v) -> float:
        t0 = time.perf_counter()
        plant.SetPositionsAndVelocities(ctx, np.concatenate((q, v)))
        plant.CalcMassMatrix(ctx)
        plant.CalcBiasTerm(ctx)
        plant.CalcGravityGeneralizedForces(ctx)
        plant.CalcRelativeTransform(ctx, world, frame)
        plant.CalcJacobianSpatialVelocity(ctx, kv, frame, origin, world, world)
        plant.CalcBiasSpatialAcceleration(ctx, kv, frame, origin, world, world)
        return time.perf_counter() - t0
    return once


def model_calls(s, q, v) -> np.ndarray:
    """The model quantities alone at each state [s per state] (module docstring)."""
    once = model_once(s)
    return np.array([once(q[k], v[k]) for k in range(len(q))])


def replay_by_tick(form: str, utime, q, v, s=None):
    """replay, the model quantities alone timed after each tick (model_once), so that both
    see the machine as it is at that tick; (whole handle, model) [s] per tick."""
    from drake_imp.apps.robot_io import _no_gc
    s = scenario() if s is None else s
    control, once = make_control(s, form), model_once(s)
    handle, model = np.zeros(len(utime)), np.zeros(len(utime))
    with _no_gc():
        for k in range(len(utime)):
            t0 = time.perf_counter()
            control.handle(t0, int(utime[k]), q[k], v[k])
            handle[k] = time.perf_counter() - t0
            model[k] = once(q[k], v[k])
    return handle, model


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default=str(SCENARIO))
    p.add_argument("--case", default=CASE)
    p.add_argument("--ticks", type=int, default=2000)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--collision", action="store_true")
    p.add_argument("--forms", default="direct,simulator,fast")
    p.add_argument("--states", help="statuses to replay (from --record)")
    p.add_argument("--record", help="write the statuses of a lockstep run here and stop")
    p.add_argument("--by-tick", action="store_true",
                   help="time the model quantities alone after each tick (both see the "
                        "machine's load of that moment), not in rounds of their own")
    a = p.parse_args(argv)
    s = scenario(a.scenario, a.case, a.collision)
    if a.record:
        utime, q, v = record(a.ticks, s)
        np.savez(a.record, utime=utime, q=q, v=v)
        return 0
    if a.states:
        with np.load(a.states) as z:
            utime, q, v = z["utime"][:a.ticks], z["q"][:a.ticks], z["v"][:a.ticks]
    else:
        utime, q, v = record(a.ticks, s)
    forms = [f for f in a.forms.split(",") if f]
    times = {f: [] for f in forms + ["model"]}
    us = lambda x, pct: np.percentile(x, pct) * 1e6  # noqa: E731
    for r in range(a.rounds):                       # interleaved: each form every round
        for form in forms:
            case = scenario(a.scenario, a.case, a.collision)
            if a.by_tick:
                h, mo = replay_by_tick(form, utime, q, v, s=case)
                times[form].append(h[10:])
                times["model"].append(mo[10:])
            else:
                times[form].append(replay(form, utime, q, v, s=case)[1][10:])   # past the start
        if not a.by_tick:
            times["model"].append(model_calls(s, q, v)[10:])
        print(f"round {r + 1}: " + ", ".join(
            f"{f} {us(times[f][-1], 50):.1f} / {us(times[f][-1], 99):.1f} us"
            for f in times), flush=True)
    floor = np.concatenate(times["model"])
    f50, f99 = us(floor, 50), us(floor, 99)
    print(f"{Path(a.scenario).stem} {a.case}{' + collision' if a.collision else ''}, "
          f"{a.rounds} x {len(utime)} ticks (p50 / p99):")
    print(f"  model quantities alone: {f50:.1f} / {f99:.1f} us")
    for f in forms:
        x = np.concatenate(times[f])
        print(f"  {f:>9}: {us(x, 50):.1f} / {us(x, 99):.1f} us = {us(x, 50) / f50:.2f} x / "
              f"{us(x, 99) / f99:.2f} x the model's")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
