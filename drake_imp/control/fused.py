"""The controller as one LeafSystem (``implementation="fused"``): the same math as the block
diagram, called in one output computation per tick (one Python callback).

    estimated_state, reference, memory ─► FusedController ─tick─► Demultiplexer ─► the ports
                  ▲                                                   │ next
                  └──────────────── ZeroOrderHold (C++) ◄─────────────┘

``tick`` = [tau (n); command (n); task_state (2m); reference (3m); u_nom (m); u (m);
d_hat (m); s2 (m); u_ismc (m); d_hat_q (n); tau_raw (n); saturation (n); the monitor's
outputs; the next state] (``layout``) is computed once per tick, in the output (its cache is
what the plant's step, the hold and the run's one logger read). The state (DOB, ISMC
integral, driver replica, monitor, joint DOB) is the hold's: it samples ``next`` at each tick
and returns it on ``memory`` at the next. Every term comes from the blocks' own functions and
matrices: the task model's ``evaluate``, the impedance and tracking-error matrices, the
DOB's ``observer_system``, the ISMC's ``sliding_output`` and integral matrix, the actuator's
``torque``.

It covers every option of the block form: any task axes, the impedance law, task DOB,
ISMC (with torque-limit anti-windup, also force-aware), null-space posture and joint DOB,
model errors, joint-damping compensation, torque limits, force awareness and a target
inertia, the robot's own gravity compensation, the driver model, the collision monitor with
its reactions, and a live session's switches and gains. ``unsupported`` is where an
uncovered option would be named (the component refuses it; the tools fall back).
"""
from __future__ import annotations

from typing import List, Optional

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from drake_imp.control.blocks.dob import observer_system
from drake_imp.control.blocks.driver_model import (
    driver_step,
    hold_steps,
    own_limited,
    own_step_limit,
)
from drake_imp.control.blocks.ismc import sliding_output
from drake_imp.control.blocks.tank import storage, tank_step
from drake_imp.control.blocks.task_state import TaskDynamics
from drake_imp.control.blocks.tracking_error import tracking_error_matrix
from drake_imp.control.control_math import (
    clip_reference,
    error_state_matrix,
    impedance_command,
    impedance_gain_matrix,
    ismc_control,
)


def unsupported(config, live: bool = False) -> List[str]:
    """The options of ``config`` (and a live session) the fused form does not cover, by
    name (empty: it covers them all). The component refuses a case with any, in one line,
    and the tools that default to the fused form build the blocks there instead."""
    return []


def choose_implementation(config, requested: Optional[str] = None, default: str = "fast",
                          live: bool = False) -> str:
    """The controller form a run builds: ``requested`` (a command line's flag), else the
    scenario's ``controller.implementation``, else ``default``. A fused form that was asked
    for and does not cover the case raises ValueError (one line naming what); a fused
    *default* falls back to the blocks ("fast") there."""
    chosen = requested or config.implementation
    if chosen is None:
        return "fast" if default == "fused" and unsupported(config, live) else default
    missing = unsupported(config, live) if chosen == "fused" else []
    if missing:
        raise ValueError(f"implementation fused: the case uses {', '.join(missing)}, which "
                         f"the fused form does not cover (use fast, the block diagram)")
    return chosen


def scenario_unsupported(s) -> List[str]:
    """unsupported() for a scenario's case (the app-side check before building it)."""
    return unsupported(s.controller)


class FusedController(LeafSystem):
    """Inputs ``estimated_state`` (2n), ``reference`` (3m), ``memory`` (nx: the held next
    state, see the module; with force awareness ``external_wrench``, with a sensing monitor
    ``ft_wrench``, live ``switches`` and ``impedance_gains``); output ``tick``.

    Built by RobustImpedanceController from its own blocks' settings: ``task`` (a
    TaskSpaceModel, used for its model, context and settings, not as a system), ``actuator``
    (a fast TaskSpaceActuator, likewise), K, B, the DOB's (tau, order), the ISMC's (d_max,
    phi) and the joint DOB's tau, at ``period``; ``xdot0``, ``v0``: the task and joint
    velocities at t = 0 (the observers' memories)."""

    def __init__(self, task, actuator, K, B, period: float, dob=None, ismc=None,
                 joint_dob=None, xdot0=None, v0=None, robot_gravity: bool = False,
                 torque_limits=None, anti_windup_ismc: str = "none",
                 anti_windup_dob: bool = True, force=None, driver=None, monitor=None,
                 posture: bool = False, stop_damping=None, live: bool = False,
                 gains_input: bool = False, tank=None, frame=None, task_error=None):
        super().__init__()
        self._task, self._act = task, actuator
        # The task-error clip c (ReferenceClip): x_d* = x - sat_c(x - x_d) for all but the
        # task model.
        self._clip = None if task_error is None else np.asarray(task_error, dtype=float)
        # K, B per axis of ``frame`` V (None: the task axes; see ImpedanceLaw).
        self._frame = None if frame is None else np.asarray(frame, dtype=float)
        self._robot_gravity = bool(robot_gravity)      # command = tau + tau_g (= tau - g)
        # Torque limits (TorqueLimiter's clip); the ISMC re-seated or frozen on a clipped
        # tick (IntegralSlidingMode's z, no longer the fast integral with its seat), the
        # DOBs fed what the clipped torque commands (AppliedAcceleration).
        self._limits = None if torque_limits is None else np.asarray(torque_limits, float)
        # The driver model (controller.driver_model): ``driver`` = (own max step or None,
        # replica (delay, a, max step), whether the DOBs see the acting torque). The acting
        # torque is replica(command) + tau - command, as _add_driver_model wires it.
        self._driver = driver
        rate = driver is not None and driver[1][2] is not None
        # The joint-limit guard's hold (actuator.holds): the DOB fed the task acceleration
        # applied, the ISMC re-seated on a tick where the task yields, as the blocks do.
        self._aw_ismc = anti_windup_ismc if (self._limits is not None or rate
                                             or actuator.holds) else "none"
        self._applied = (self._limits is not None and anti_windup_dob) or (
            driver is not None and driver[2])
        self._rate_flags = rate and self._limits is None
        # A live session: inputs ``switches`` (3: DOB, ISMC, force awareness) and
        # ``impedance_gains`` (2m: [K; B]); the ISMC is IntegralSlidingMode's (z, re-seated on
        # any change of either, and while switched off), force awareness always built and
        # switched (SwitchGate), the impedance law the ImpedanceLaw block's with the gains.
        self._live = bool(live)
        # ``gains_input`` (a schedule's or a policy's gains, without a live panel): input
        # ``impedance_gains`` only, the impedance law and IntegralSlidingMode's z with them.
        self._variable = self._live or bool(gains_input)
        # The collision monitor (a CollisionMonitor, used for its settings and its tick):
        # its state, blend and reaction vector are this system's state; the reaction read
        # at a tick is the one the last update wrote, as the block's state output is.
        self._mon = monitor
        self._reaction = None if monitor is None else monitor.reaction
        if monitor is not None and self._reaction in ("compliant", "stop"):
            self._aw_ismc = "reset" if self._aw_ismc == "none" else self._aw_ismc
        self._posture_scale = posture and self._reaction == "yield_nullspace"
        self._jgate = joint_dob is not None and self._reaction in ("yield_nullspace",
                                                                   "compliant")
        self._stop_D = None if stop_damping is None else np.asarray(stop_damping, float)
        self._K = np.asarray(K, float)
        n, m = self.n, self.m = task.n, task.m
        self._zm, self._zn = np.zeros(m), np.zeros(n)
        self.T = float(period)
        self._d = TaskDynamics()
        # The impedance law as the block's MatrixGain sums it (Eigen: column by column):
        # u_nom = (((-K x - B x') + K x_d) + B x_d') + x_d'', elementwise, exactly.
        D = impedance_gain_matrix(np.asarray(K, float), np.asarray(B, float), self._frame)
        self._gains = [np.diag(D[:, j * m:(j + 1) * m]).copy() for j in range(4)]
        self._D = D if self._frame is not None else None        # full matrices: one product
        self._E = tracking_error_matrix(m)
        self._x = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self._r = self.DeclareVectorInputPort("reference", 3 * m)
        # Force awareness (ExternalForceAcceleration): ``force`` = (dob, ismc, M_d or None);
        # input external_wrench F (m): Lambda^-1 F to the DOB, Lambda^-1 F or M_d^-1 F to
        # the ISMC, and with M_d u += (M_d^-1 - Lambda^-1) F.
        self._force = force
        self._f = None
        if force is not None:
            self._f = self.DeclareVectorInputPort("external_wrench", m)
        self._sw = self._gains_in = None
        if self._live:
            from drake_imp.control.blocks.switches import SWITCHES
            self._sw = self.DeclareVectorInputPort("switches", len(SWITCHES))
        if self._variable:
            self._gains_in = self.DeclareVectorInputPort("impedance_gains", 2 * m)
        known_dob = force is not None and force[0]
        self._known_ismc = force is not None and force[1]
        sizes, x0 = [], []
        self._dob = self._ismc = self._jdob = None
        if dob is not None:                       # (Ad, B, C) on [task_state; u]
            Ad, Bd, Cd, xd0 = observer_system(m, dob[0], dob[1], period, xdot0,
                                              known_acceleration=known_dob, reads_state=True)
            # (A x) + (B u) as the block's LinearSystem sums it. One product [A B] [x; u]
            # saves 8 us a tick but sums in another order, which the 1e6 N/m impact of
            # elbow_bump/disturbed_joint_dob amplified to 5e-5 m within 1 s (measured).
            self._dob = (Ad, Bd, Cd, slice(sum(sizes), sum(sizes) + len(xd0)))
            sizes.append(len(xd0))
            x0.append(xd0)
        # The ISMC as the blocks build it: without anti-windup and live inputs, the
        # SlidingModeLaw's integral z_int (from 0) and seat c; otherwise IntegralSlidingMode's
        # z (seated at -e_z(0)), W_prev with a known w, and live the last switches and gains.
        self._zmode = ismc is not None and (self._aw_ismc != "none" or self._variable)
        if ismc is not None:    # z_int[k+1] = z_int + (-T A_z) e_z, or z (anti-windup)
            TA = self.T * error_state_matrix(np.asarray(K, float), np.asarray(B, float),
                                             self._frame)
            k0 = sum(sizes)
            if self._zmode:
                k = 2 * m + (m if self._known_ismc else 0) + (3 + 2 * m if self._live else 0)
                M = TA
                self._zsl = (slice(k0, k0 + 2 * m), slice(k0 + 2 * m, k0 + 3 * m),
                             slice(k0 + k - 3 - 2 * m, k0 + k))      # z; W_prev; last
                start = np.zeros(k)
                if self._live:
                    start[-3 - 2 * m:] = np.concatenate([[1.0, 1.0, 0.0], K, B])
            else:
                k = 3 * m if self._known_ismc else 2 * m       # [z_int; W_int]
                M = -TA if not self._known_ismc else np.block(
                    [[-TA, np.zeros((2 * m, m))], [np.zeros((m, 2 * m)), self.T * np.eye(m)]])
                start = np.zeros(k)
            self._ismc = (M, float(ismc[0]), float(ismc[1]), slice(k0, k0 + k))
            sizes.append(k)
            x0.append(start)
        if driver is not None:                    # [own limiter; replica] DriverTorque states
            own, (delay, _, _, franky), _ = driver
            # (franky's own limit keeps its last command in the first n of the slice)
            self._own = None if own is None else slice(sum(sizes), sum(sizes) + 2 * n)
            if own is not None:
                sizes.append(2 * n)
                x0.append(np.zeros(2 * n))
            self._replica = slice(sum(sizes), sum(sizes) + (2 + delay) * n)
            sizes.append((2 + delay) * n)
            x0.append(np.zeros((2 + delay) * n))
        if monitor is not None:                   # [monitor; blend; reaction]
            k0 = sum(sizes)
            nm = monitor._k + 6
            self._mon_sl = (slice(k0, k0 + nm), slice(k0 + nm, k0 + nm + 2 + n),
                            slice(k0 + nm + 2 + n, k0 + nm + 2 + n + 4 + 2 * n))
            sizes.append(nm + 2 + n + 4 + 2 * n)
            x0.append(np.concatenate(monitor.initial_state()))
            self._ft = (self.DeclareVectorInputPort("ft_wrench", 6) if monitor.senses_wrench
                        else None)
        # The energy tank (control/blocks/tank.py's tank_step): ``tank`` = (initial, max, min,
        # refill); state [level; K_k-1], K_-1 the stiffness asked for at t0 (the
        # initialization event seats it, as EnergyTank does).
        self._tank = None
        if tank is not None:
            self._tank = (tuple(float(v) for v in tank), slice(sum(sizes), sum(sizes) + 1 + m))
            sizes.append(1 + m)
            x0.append(np.concatenate([[float(tank[0])], np.asarray(K, float)]))
        if joint_dob is not None:                 # on [q; v] and q''_cmd
            Aj, Bj, Cj, xj0 = observer_system(n, joint_dob, 2, period, v0, reads_state=True)
            self._jdob = (Aj, Bj, Cj, slice(sum(sizes), sum(sizes) + len(xj0)))
            sizes.append(len(xj0))
            x0.append(xj0)
        self.nx = int(sum(sizes))
        self.x0 = np.concatenate(x0) if x0 else np.zeros(0)
        # The state [DOB; ISMC; driver; monitor; joint DOB] is held between ticks outside
        # this system, by a C++ ZeroOrderHold that samples ``next`` at each tick and feeds it
        # back on ``memory`` (no feedthrough: no loop), so no Python runs for the update.
        # ``start`` = [t0; x0]: written by the initialization event (x0 with the ISMC's z(0)
        # seated), read instead of ``memory`` at t0, before the hold's first sample.
        self._mem = self.DeclareVectorInputPort("memory", self.nx) if self.nx else None
        self._start = self.DeclareDiscreteState(np.concatenate(([0.0], self.x0)))
        # The ISMC's seat c = -e_z(0): written once, by the initialization event.
        self._seat = self.DeclareDiscreteState(3 * m if self._known_ismc else 2 * m)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.layout = {"tau": n, "command": n, "task_state": 2 * m, "reference": 3 * m,
                       "u_nominal": m, "u": m,
                       "disturbance_estimate": m, "sliding_variable": m, "u_ismc": m,
                       "joint_disturbance_estimate": n, "tau_raw": n, "saturation": n}
        if self._variable and not self._live:
            self.layout["impedance_gains_used"] = 2 * m
        if self._tank is not None:
            self.layout["tank"] = 3
        if actuator.holds:
            self.layout["limit_hold"] = n + m + 1
        if monitor is not None:
            self.layout.update({"collision_state": 4, "collision_residual": n,
                                "external_torque_estimate": n, "collision_joints": n,
                                "reaction": 4 + 2 * n})
        if self.nx:
            self.layout["next"] = self.nx
        self._tick = self.DeclareVectorOutputPort(
            "tick", int(sum(self.layout.values())), self._calc,
            prerequisites_of_calc={p.ticket() for p in (self._x, self._r, self._f,
                                                        getattr(self, "_ft", None), self._sw,
                                                        self._gains_in, self._mem)
                                   if p is not None} | {self.xd_ticket()})

    def _initialize(self, context: Context, discrete_state: DiscreteValues) -> None:
        start = np.concatenate(([context.get_time()], self.x0))
        if self._tank is not None:                  # K_-1: the stiffness asked for at t0
            start[1:][self._tank[1]][1:] = self._gains_in.Eval(context)[:self.m]
        discrete_state.set_value(self._start, start)
        if self._ismc is None:
            return
        d = self._task.evaluate(self._x.Eval(context), self._r.Eval(context), TaskDynamics(),
                                copy_state=True)
        stack = np.concatenate((d.task_state, self._r.Eval(context)))
        w = None
        if self._known_ismc:
            f = self._f.Eval(context)
            w = self._switched(self._lambda_inv_f(d, f), context) if self._live else \
                self._ismc_w(d, f)
        if not self._zmode:
            seat = -self._E.dot(stack)
            if w is not None:                    # W(0) = 0: -T w(0)
                seat = np.concatenate([seat, -self.T * w])
            discrete_state.set_value(self._seat, seat)
        else:                            # IntegralSlidingMode: z(0) = -e_z(0), W_prev = -T w(0)
            x = start[1:]
            z_sl, w_sl, _ = self._zsl
            x[z_sl] = -self._E.dot(stack)
            if w is not None:
                x[w_sl] = -self.T * w
            discrete_state.set_value(self._start, start)

    def reseat(self, context: Context, memory: Optional[np.ndarray], s2: np.ndarray) -> None:
        """s2 = 0 at this context's inputs (RobustImpedanceController.reseat_sliding_surface):
        the SlidingModeLaw's seat, or IntegralSlidingMode's z in ``memory`` (the hold's
        state, changed in place), less ``s2`` in the velocity rows."""
        m, s2 = self.m, np.asarray(s2, dtype=float)
        if not self._zmode:
            seat = context.get_mutable_discrete_state(self._seat).get_mutable_value()
            seat[m:2 * m] -= s2
        else:
            z = self._zsl[0]
            memory[z.start + m:z.start + 2 * m] -= s2

    def driver_snapshot(self, memory: np.ndarray):
        """Copies of the driver model's states in the held state ``memory`` ([own limiter;
        replica], the own one None without it): what ``hold_driver`` starts from."""
        own = None if self._own is None else memory[self._own].copy()
        return own, memory[self._replica].copy()

    def hold_driver(self, memory: np.ndarray, before, command: Optional[np.ndarray],
                    ticks: int) -> None:
        """DriverTorque.hold on the held state ``memory`` (in place): ``ticks`` periods from
        ``before`` with ``command`` held at the driver's input (None: the filtered torque
        held, the own limit's last command too; franky's own limit keeps its last
        command)."""
        own_max, (delay, a, step, franky), _ = self._driver
        own, x = before
        memory[self._replica] = hold_steps(x, command, ticks, self.n, delay, a, step, franky)
        if own is not None:
            memory[self._own] = own if franky else hold_steps(own, command, ticks, self.n, 0,
                                                               1.0, own_max)

    def _switched(self, value: np.ndarray, context: Context, k: int = 2) -> np.ndarray:
        """SwitchGate: ``value`` while switch ``k`` (default force awareness) is on, else 0."""
        return value * (1.0 if self._sw.Eval(context)[k] > 0.5 else 0.0)

    def _lambda_inv_f(self, d: TaskDynamics, f: np.ndarray) -> np.ndarray:
        return d.J.dot(d.solve_mass(d.J.T.dot(f)))

    def _ismc_w(self, d: TaskDynamics, f: np.ndarray, lam=None) -> np.ndarray:
        """The ISMC's known acceleration: M_d^-1 F with a target inertia, else Lambda^-1 F
        (``lam`` when the caller has it)."""
        md = self._force[2]
        if md is not None:
            return f / md
        return self._lambda_inv_f(d, f) if lam is None else lam

    def _calc(self, context: Context, output: BasicVector) -> None:
        m, n = self.m, self.n
        x = self.x0
        if self._mem is not None:          # the held state, or x0 before the first sample
            start = context.get_discrete_state(self._start).get_value()
            x = start[1:] if context.get_time() == start[0] else self._mem.Eval(context)
        ref = self._r.Eval(context)
        d = self._task.evaluate(self._x.Eval(context), ref, self._d)
        ref_in = ref                            # logged as it came (the run's x_d)
        if self._clip is not None:
            ref = clip_reference(d.task_state[:m], ref, self._clip)
        stack = np.concatenate((d.task_state, ref))
        tank_out = None
        if self._variable:                      # ImpedanceLaw with the gains of the tick
            kb = self._gains_in.Eval(context)
            if self._tank is not None:          # EnergyTank: what the law may use
                (_, hi, lo, refill), sl_t = self._tank
                ez = self._E.dot(stack)
                if self._frame is not None:     # the tank's energies in the frame's axes
                    ez = np.concatenate([self._frame.T @ ez[:m], self._frame.T @ ez[m:]])
                K, added, level = tank_step(x[sl_t][0], x[sl_t][1:], kb[:m], kb[m:], ez[:m],
                                            ez[m:], self.T, lo, hi, refill)
                tank_out = (x[sl_t][0], added, storage(K, ez[:m], ez[m:]), level, K)
                kb = np.concatenate([K, kb[m:]])
            u_nom = impedance_command(d.x, d.xdot, ref[:m], ref[m:2 * m], ref[2 * m:],
                                      kb[:m], kb[m:], self._frame)
        elif self._D is not None:
            u_nom = self._D.dot(stack)
        else:
            g = self._gains
            u_nom = g[0] * stack[:m]
            u_nom += g[1] * stack[m:2 * m]
            u_nom += g[2] * stack[2 * m:3 * m]
            u_nom += g[3] * stack[3 * m:4 * m]
            u_nom += stack[4 * m:]
        u = u_nom.copy()
        nxt = np.empty(self.nx)
        if tank_out is not None:
            nxt[self._tank[1]] = np.concatenate([[tank_out[3]], tank_out[4]])
        reaction = None if self._mon is None else x[self._mon_sl[2]]
        gated = self._reaction == "compliant"
        s2 = u_ismc = d_hat = dhat_q = None
        e_z = w_ismc = w_dob = None
        if self._f is not None:
            f = self._f.Eval(context)
            lam = self._lambda_inv_f(d, f)
            if self._live:                      # one switched Lambda^-1 F to both
                lam_on = self._switched(lam, context)
                w_dob = lam_on if self._force[0] else None
                w_ismc = lam_on if self._known_ismc else None
            else:
                w_dob = lam if self._force[0] else None
                if self._known_ismc:
                    w_ismc = self._ismc_w(d, f, lam)
        if self._ismc is not None:
            M, d_max, phi, sl = self._ismc
            e_z = self._E.dot(stack)
            if not self._zmode:                 # SlidingModeLaw: s2 = e' + z_int + c
                out = sliding_output(
                    e_z.tolist(), x[sl].tolist(),
                    context.get_discrete_state(self._seat).get_value().tolist(), m, d_max,
                    phi, None if w_ismc is None else w_ismc.tolist(), self.T)
                s2, u_ismc = np.array(out[:m]), np.array(out[m:])
            else:                               # IntegralSlidingMode: s = e_z + z - [0; W]
                z_sl, w_sl, last_sl = self._zsl
                s_full = e_z + x[z_sl]
                if w_ismc is not None:          # W = W_prev + T w
                    W = x[w_sl] + self.T * w_ismc
                    s_full[m:] -= W
                s2 = s_full[m:]
                u_ismc = np.zeros(m) if self._live and self._sw.Eval(context)[1] < 0.5 \
                    else ismc_control(s2, d_max, phi)
            u += u_ismc if not gated or reaction[0] == 1.0 else reaction[0] * u_ismc
        if self._dob is not None:
            Ad, Bd, Cd, sl_d = self._dob
            d_hat = Cd.dot(np.concatenate((x[sl_d], d.task_state) if w_dob is None else
                                          (x[sl_d], d.task_state, w_dob)))
            if self._live:                      # behind its switch (no reaction gate)
                u += self._switched(-d_hat, context, 0)
            else:
                u += -d_hat if not gated or reaction[0] == 1.0 else reaction[0] * -d_hat
        if self._f is not None and self._force[2] is not None:     # u_force
            u += f / self._force[2] - lam
        if gated:                               # ImpedanceSoftening
            scale = reaction[1]
            if scale != 1.0:
                e = d.task_state[:m] - ref[:m]
                u += (1.0 - scale) * (self._K * e if self._frame is None else
                                      self._frame @ (self._K * (self._frame.T @ e)))
        if self._jdob is not None:
            Aj, Bj, Cj, sl_j = self._jdob
            dhat_q = Cj.dot(np.concatenate((x[sl_j], d.state)))
        tau_raw, qdd, u_applied, hold = self._act.torque(
            d, u, dhat_q, reaction[4 + n:] if self._posture_scale else None,
            reaction[4:4 + n] if self._jgate else None)
        yields = hold is not None and hold[-1] > 0.5    # the task yields: re-seat the ISMC
        if self._reaction == "stop" and reaction[2] >= 0.5:       # StopOverride
            tau_raw = -d.tau_g - self._stop_D * d.v
        tau, flags, u_dob = tau_raw, self._zn, u_applied
        if self._limits is not None:
            tau = np.clip(tau_raw, -self._limits, self._limits)
            flags = (np.abs(tau_raw) > self._limits).astype(float)
        command = tau + d.tau_g if self._robot_gravity else tau
        acting = tau
        reseat = self._limits is not None and bool(flags.any())
        if self._reaction in ("compliant", "stop") and reaction[3] > 0.5:
            reseat = True
        reseat = reseat or yields
        if self._driver is not None:
            own, (delay, a, step, franky), _ = self._driver
            raw, own_clip = command, None
            if own is not None and franky:      # within L T of the replica's filtered torque
                command = own_step_limit(raw, x[self._replica][:n], x[self._own][:n], own)
                own_clip = own_limited(raw, command, own)
                nxt[self._own] = np.concatenate((command, np.zeros(n)))
            elif own is not None:
                command, own_clip, nxt[self._own] = driver_step(x[self._own], raw, n, 0, 1.0,
                                                                own)
            applied, limited, nxt[self._replica] = driver_step(x[self._replica], command, n,
                                                               delay, a, step, franky)
            acting = (applied + tau) + -raw
            if self._rate_flags:                # the robot's limiter, or the own one
                reseat = reseat or bool(limited.any()) or (
                    own_clip is not None and bool(own_clip.any()))
        if self._applied:                       # what the acting (clipped) torque commands
            qdd = d.solve_mass(acting - d.bias)
            u_dob = d.J.dot(qdd) + d.Jdot_v
        if self._ismc is not None:
            if not self._zmode:
                nxt[sl] = x[sl] + M.dot(e_z if w_ismc is None else
                                        np.concatenate((e_z, w_ismc)))
            else:                               # IntegralSlidingMode's update
                nxt[sl] = x[sl]
                z = x[z_sl]
                if w_ismc is not None:
                    nxt[w_sl] = W
                reseat = reseat and self._aw_ismc != "none"
                if reseat and self._aw_ismc == "freeze":
                    nxt[z_sl] = z
                else:
                    TA = M
                    if self._live:              # any change of the switches re-seats;
                        now = np.concatenate([self._sw.Eval(context), kb])   # gains: followed
                        if now[1] < 0.5 or not np.array_equal(now[:3], x[last_sl][:3]):
                            reseat = True
                        nxt[last_sl] = now
                    if self._variable:
                        TA = self.T * error_state_matrix(kb[:m], kb[m:], self._frame)
                    if reseat:
                        z = -e_z
                        if w_ismc is not None:
                            z = z.copy()
                            z[m:] += W
                    nxt[z_sl] = z - TA.dot(e_z)
        if self._dob is not None:
            nxt[sl_d] = Ad.dot(x[sl_d]) + Bd.dot(np.concatenate(
                (d.task_state, u_dob) if w_dob is None else (d.task_state, u_dob, w_dob)))
        if self._jdob is not None:
            nxt[sl_j] = Aj.dot(x[sl_j]) + Bj.dot(np.concatenate((d.state, qdd)))
        extra = ()
        if self._mon is not None:
            mon = self._mon
            sl_m, sl_b, sl_r = self._mon_sl
            xm, k = x[sl_m], mon._k
            sensed = None
            if self._ft is not None and xm[k + 5]:
                sensed = mon.sensed_torque(d.q, self._ft.Eval(context))
            nm, nb, nr = mon.tick(xm, x[sl_b], reaction, d, acting, sensed,
                                  context.get_time())
            nxt[sl_m], nxt[sl_b], nxt[sl_r] = nm, nb, nr
            extra = (xm[k:k + 4], xm[2 * n:3 * n], xm[:n], xm[5 * n:6 * n], reaction)
        zm, zn = self._zm, self._zn            # an absent part's diagnostics (read only)
        output.SetFromVector(np.concatenate((
            tau, command, d.task_state, ref_in, u_nom, u, zm if d_hat is None else d_hat,
            zm if s2 is None else s2, zm if u_ismc is None else u_ismc,
            zn if dhat_q is None else dhat_q, tau_raw, flags)
            + ((kb,) if self._variable and not self._live else ())
            + ((np.array(tank_out[:3]),) if tank_out is not None else ())
            + ((hold,) if hold is not None else ()) + extra + (nxt,)))

