"""Run one scenario case with Drake's Simulator and collect its loggers into a Result."""
from __future__ import annotations

import time
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from drake_imp.control.controller import joint_name
from drake_imp.results.result import Result
from drake_imp.sim.diagram import AddOn, ClosedLoop, build_diagram
from drake_imp.sim.schema import Scenario, broadcast

#: A joint speed above this [rad/s] (or any non-finite state) counts as divergence.
MAX_JOINT_SPEED = 1e3


class SimulationFailed(RuntimeError):
    """A case could not be simulated to its end: Drake raised during the run (``status``
    "failed"); the message names the case and the simulated time."""
    status = "failed"


class SimulationDiverged(SimulationFailed):
    """The closed loop blew up (non-finite state or |q'| > MAX_JOINT_SPEED)."""
    status = "diverged"


class SimulationStopped(SimulationFailed):
    """The run was stopped early: it had already left a constraint (``stop`` of run_case)."""
    status = "stopped"


ProgressFn = Callable[[float, float, float], None]   # (t, duration, wall seconds)
#: Asked after every chunk of a run: a reason to stop it there, or None to go on.
StopFn = Callable[[ClosedLoop, object], Optional[str]]


def rate_limit_stop(limit: Sequence[float]) -> StopFn:
    """Stop a run once its command's rate |tau_k - tau_k-1| / T passed ``limit`` [N m/s, per
    joint] on some joint at some tick (the tuner's constraint, read from the torque log)."""
    limit = np.asarray(limit, dtype=float)
    seen = {"k": 0}

    def stop(loop: ClosedLoop, context) -> Optional[str]:
        sig = loop.signals["tau"]
        data = sig.logger.FindLog(context).data()[sig.start:sig.stop, :]
        k0 = max(seen["k"] - 1, 0)
        seen["k"] = data.shape[1]
        if data.shape[1] - k0 < 2:
            return None
        t = sig.logger.FindLog(context).sample_times()
        rate = np.abs(np.diff(data[:, k0:], axis=1)) / np.diff(t[k0:])
        over = rate > (np.broadcast_to(limit, (rate.shape[0],))[:, None] * (1 + 1e-9))
        if not over.any():
            return None
        j, k = np.argwhere(over)[0]
        return (f"the command's rate passed the driver's limit: {rate[j, k]:.4g} N m/s on "
                f"joint {j + 1} at t = {t[k0 + k + 1]:.3f} s")
    return stop


def _check_state(loop: ClosedLoop, context, case: str) -> None:
    plant_ctx = loop.plant.GetMyContextFromRoot(context)
    x = loop.plant.GetPositionsAndVelocities(plant_ctx)
    n = loop.n
    if not np.all(np.isfinite(x)) or np.max(np.abs(x[n:])) > MAX_JOINT_SPEED:
        raise SimulationDiverged(
            f"case {case!r} diverged at t = {context.get_time():.3f} s "
            f"(max |q'| = {np.nanmax(np.abs(x[n:])):.3g} rad/s)")


def run_case(s: Scenario, case: str = "main", progress: Optional[ProgressFn] = None,
             chunks: int = 100, add_ons: Sequence[AddOn] = (),
             implementation: Optional[str] = None, stop: Optional[StopFn] = None) -> Result:
    """Simulate ``s`` for ``s.duration`` seconds; raise SimulationDiverged on blow-up.
    ``add_ons``: see build_diagram (a system named ``meshcat_visualizer`` is recorded).
    ``stop``: asked after every chunk; a reason raises SimulationStopped there."""
    loop = build_diagram(s, add_ons=add_ons, implementation=implementation)
    simulator = Simulator(loop.diagram)
    ApplySimulatorConfig(s.simulator_config, simulator)
    context = simulator.get_mutable_context()
    context.SetTime(0.0)
    plant_ctx = loop.plant.GetMyMutableContextFromRoot(context)
    loop.plant.SetPositions(plant_ctx, np.asarray(s.robot.initial_positions, dtype=float))
    if s.robot.initial_velocities is not None:
        loop.plant.SetVelocities(plant_ctx, np.asarray(s.robot.initial_velocities, dtype=float))
    visualizer = loop.systems.get("meshcat_visualizer")
    if visualizer is not None:
        visualizer.StartRecording()
    wall0 = time.perf_counter()
    try:
        simulator.Initialize()
        for k in range(1, chunks + 1):
            simulator.AdvanceTo(s.duration * k / chunks)
            _check_state(loop, context, case)
            if progress is not None:
                progress(context.get_time(), s.duration, time.perf_counter() - wall0)
            why = stop(loop, context) if stop is not None else None
            if why:
                raise SimulationStopped(f"case {case!r} stopped at t = "
                                        f"{context.get_time():.3f} s: {why}")
    except SimulationDiverged:
        raise
    except SimulationStopped:
        raise
    except (RuntimeError, ValueError, ArithmeticError) as e:
        _check_state(loop, context, case)       # a blow-up between two checks: diverged
        raise SimulationFailed(f"case {case!r} failed at t = {context.get_time():.3f} s: "
                               + " ".join(str(e).split())[:300]) from None
    wall = time.perf_counter() - wall0
    if visualizer is not None:
        visualizer.StopRecording()
        visualizer.PublishRecording()
    return collect_result(loop, context, s, case, wall)


def run_study_case(s: Scenario, case: str = "main", stop: Optional[StopFn] = None) -> Result:
    """run_case as the studies and the tuner run a case (many closed loops, no picture):
    the fused controller by default (the scenario's ``controller.implementation`` when it
    names one), and the blocks where the fused form does not cover the case."""
    from drake_imp.control.fused import choose_implementation
    return run_case(s, case, stop=stop,
                    implementation=choose_implementation(s.controller, default="fused"))


def collect_result(loop: ClosedLoop, context, s: Scenario, case: str, wall: float) -> Result:
    """The loggers of ``loop`` (in ``context``) as a Result; raise SimulationDiverged on
    non-finite values."""
    signals: Dict[str, np.ndarray] = {}
    t = None
    for name, sig in loop.signals.items():
        log = sig.logger.FindLog(context)
        data = log.data()[sig.start:sig.stop, :].T.copy()
        if t is None:
            t = log.sample_times().copy()
        signals[name] = data
    signals["d_true"] = true_task_disturbance(loop, signals)
    for name, arr in signals.items():
        if not np.all(np.isfinite(arr)):
            raise SimulationDiverged(f"case {case!r}: non-finite values in logged {name!r}")
    return Result(case=case, t=t, signals=signals, wall_s=wall,
                  meta={"n": loop.n, "m": loop.m, "period": s.controller.period,
                        "task_axes": list(s.controller.task_axes), "notices": loop.notices,
                        "torque_limits": s.controller.torque_limits,
                        "velocity_limits": loop.velocity_limits, "objects": loop.objects,
                        "position_limits": loop.position_limits,
                        "driver_rate_limit": driver_rate_limit(s, loop.n),
                        "joint_names": [joint_name(loop.plant, i) for i in range(loop.n)],
                        "impedance_frame": impedance_frame(s),
                        **collision_meta(s, loop.n)})


def impedance_frame(s: Scenario) -> Optional[list]:
    """The frame the per-axis gains (``K``, ``B`` logged) act along, as a list of rows (None:
    the task axes; control/config.py: ImpedanceAxes)."""
    from drake_imp.control.config import impedance_axes
    frame = impedance_axes(s.controller.impedance, s.controller.task_axes).frame
    return None if frame is None else frame.tolist()


def collision_meta(s: Scenario, n: int) -> Dict[str, object]:
    """The collision monitor's thresholds [N m] and reaction (empty without a monitor)."""
    cc = s.controller.collision
    if cc is None:
        return {}
    return {"collision_thresholds": broadcast(cc.thresholds, n),
            "collision_reaction": cc.reaction}


def driver_rate_limit(s: Scenario, n: int) -> Optional[List[float]]:
    """The driver's per-joint rate limit [N m/s], None without one."""
    limit = s.robot.driver.torque_rate_limit
    return None if limit is None else broadcast(limit, n)


def true_task_disturbance(loop: ClosedLoop, signals: Dict[str, np.ndarray]) -> np.ndarray:
    """J A^-1 (tau_dist + tau_friction + J_w^T wrench) [m/s^2] from the *simulated* plant
    (ground truth for the DOB): the task acceleration that what the controller does not know
    causes (model errors excluded)."""
    plant = loop.plant
    ctx = plant.CreateDefaultContext()
    axes = loop.controller.task_rows
    ee = plant.GetFrameByName(loop.controller.end_effector_frame)
    world = plant.world_frame()
    q, tau_d = signals["q"], signals["tau_dist"]
    if "tau_friction" in signals:
        tau_d = tau_d + signals["tau_friction"]
    wrench = None if loop.measured_wrench else signals.get("wrench")   # measured: known
    out = np.zeros((len(q), loop.m))
    if not np.any(tau_d) and (wrench is None or not np.any(wrench)):
        return out
    spatial = loop.controller.task_model_orientation is not None
    # The model per sample, the solves batched (one LAPACK call per block of samples).
    block = 2048
    M = np.empty((block, loop.n, loop.n))
    J = np.empty((block, loop.m, loop.n))
    for k0 in range(0, len(q), block):
        k1 = min(k0 + block, len(q))
        tau = np.array(tau_d[k0:k1], dtype=float)
        for i, k in enumerate(range(k0, k1)):
            plant.SetPositions(ctx, q[k])
            if spatial:
                J[i] = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, ee,
                                                         np.zeros(3), world, world)[axes, :]
            else:
                J[i] = plant.CalcJacobianTranslationalVelocity(
                    ctx, JacobianWrtVariable.kV, ee, np.zeros(3), world, world)[axes, :]
            if wrench is not None and np.any(wrench[k]):
                Jw = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, ee,
                                                       np.zeros(3), world, world)
                tau[i] += Jw.T @ wrench[k]
            M[i] = plant.CalcMassMatrix(ctx)
        b = k1 - k0
        out[k0:k1] = np.einsum("kmn,kn->km", J[:b],
                               np.linalg.solve(M[:b], tau[:, :, None])[:, :, 0])
    return out
