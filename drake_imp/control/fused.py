"""The controller as one LeafSystem (``implementation="fused"``): its tick is the compiled
composition of the controller's stages (``stages.controller_tick``), one output computation
per tick (one Python callback).

    estimated_state, reference, memory ─► FusedController ─tick─► Demultiplexer ─► the ports
                  ▲                                                   │ next
                  └──────────────── ZeroOrderHold (C++) ◄─────────────┘

``tick`` = [tau (n); command (n); task_state (2m); reference (3m); u_nom (m); u (m);
d_hat (m); s2 (m); u_ismc (m); d_hat_q (n); tau_raw (n); saturation (n); the monitor's
outputs; the next state] (``layout``) is computed once per tick, in the output (its cache is
what the plant's step, the hold and the run's one logger read). The state (DOB, ISMC
integral, driver replica, monitor, joint DOB) is the hold's: it samples ``next`` at each tick
and returns it on ``memory`` at the next. Per tick: pydrake's model quantities at the state
(``model_quantities``), then ``controller_tick`` on them with the case's settings packed once
(``stages.pack``). The blocks call the same stages, so the forms compute each stage alike;
the robot loop calls ``compute`` without a Simulator (FusedLoop).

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

from drake_imp.control import jit
from drake_imp.control import stages as tick
from drake_imp.control.blocks.dob import observer_system
from drake_imp.control.blocks.driver_model import (
    hold_steps,
)
from drake_imp.control.blocks.task_state import (
    BIAS_GIVEN,
    MAX_CONDITION,
    TaskDynamics,
    bias_mode,
    model_calls,
    model_quantities,
    row_index,
)
from drake_imp.control.blocks.tracking_error import tracking_error_matrix
from drake_imp.control.control_math import (
    error_state_matrix,
    impedance_gain_matrix,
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
                 robot_space: bool = False,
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
        #: The tick in the torque the robot is commanded (RobustImpedanceController.
        #: robot_torque_space): its model's bias C v + D v, tau_g not computed.
        self.robot_torque_space = bool(robot_space)
        if self.robot_torque_space and not (self._robot_gravity and self._limits is None
                                            and self._stop_D is None and monitor is None):
            raise ValueError("robot_space: only where the robot compensates gravity, with no "
                             "torque limits, stop reaction or collision monitor")
        self._K = np.asarray(K, float)
        n, m = self.n, self.m = task.n, task.m
        self.T = float(period)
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
        self._B = np.asarray(B, float)
        self._pack()
        _warm_up(self)

    def _inputs(self, context: Context) -> dict:
        """The optional inputs of ``compute`` read from ``context``'s ports."""
        out = {}
        for key, port in (("f", self._f), ("ft", getattr(self, "_ft", None)),
                          ("sw", self._sw), ("kb", self._gains_in)):
            if port is not None:
                out[key] = port.Eval(context)
        return out

    def _pack(self) -> None:
        """The tick's configuration packed for controller_tick (tick.pack)."""
        n, m, act, tk = self.n, self.m, self._act, self._task
        v = {"n": n, "m": m, "nx": self.nx, "T": self.T, "max_condition": MAX_CONDITION,
             "spatial": tk.orientation is not None,
             "rows": row_index(tk.rows, tk.orientation is not None),
             "K": self._K, "B": self._B, "g0": self._gains[0], "g1": self._gains[1],
             "g2": self._gains[2], "g3": self._gains[3], "variable": self._variable,
             "live": self._live, "gated": self._reaction == "compliant",
             "posture_scale": self._posture_scale, "jgate": self._jgate,
             "yield_tolerance": act.YIELD_TOLERANCE}
        if tk.orientation is not None:
            o = tk.orientation
            v.update(rot_index=o.task_index, rot_component=o.component, R_base=o.R_base)
        else:
            v["R_base"] = np.eye(3)
        if self._frame is not None:
            v.update(frame=1, V=self._frame, D=self._D)
        if self._clip is not None:
            v.update(clip=1, c=np.broadcast_to(self._clip, (m,)))
        if self._tank is not None:
            (_, hi, lo, refill), sl = self._tank
            v.update(tank=1, tank_hi=hi, tank_lo=lo, tank_refill=refill, s_tank=sl.start)
        if self._dob is not None:
            Ad, Bd, Cd, sl = self._dob
            v.update(dob=1, Ad=Ad, Bd=Bd, Cd=Cd, s_dob=sl.start, n_dob=sl.stop - sl.start)
        if self._force is not None:
            v.update(force=1, known_dob=bool(self._force[0]), known_ismc=self._known_ismc)
            if self._force[2] is not None:
                v.update(target_inertia=1, md=np.broadcast_to(self._force[2], (m,)))
        if self._ismc is not None:
            M, d_max, phi, sl = self._ismc
            v.update(ismc=1, zmode=self._zmode, TA=M, d_max=d_max, phi=phi, s_ismc=sl.start,
                     n_ismc=sl.stop - sl.start,
                     aw_ismc={"none": 0, "freeze": 1, "reset": 2}[self._aw_ismc])
            if self._zmode:
                z_sl, w_sl, last_sl = self._zsl
                v.update(s_z=z_sl.start, s_w=w_sl.start, s_last=last_sl.start)
        if self._mon is not None:
            mon = self._mon
            sl_m, sl_b, sl_r = self._mon_sl
            pr = mon.params
            v.update(monitor=1, s_mon=sl_m.start, n_mon=sl_m.stop - sl_m.start,
                     s_blend=sl_b.start, s_react=sl_r.start, a_c=mon.a_c,
                     mon_posture_scale=mon._scales[0], mon_stiffness_scale=mon._scales[1],
                     thresholds_inv=pr.inverse_thresholds, mon_T=pr.period, a_o=pr.a_o,
                     a_b=pr.a_b, release_hold=pr.release_hold,
                     release_fraction=-1.0 if pr.release_fraction is None else
                     pr.release_fraction)
        from drake_imp.control.blocks.collision import REACTIONS
        v["reaction"] = REACTIONS.index(self._reaction or "none")
        if act._posture is not None:
            v.update(posture=1, G=act._G, offset=act._offset, lo=act._lo, hi=act._hi,
                     kp=act._kp, posture_q=act._posture)
        g = act._limits
        if g is not None:
            v.update(guard=1, lower=g.lower, upper=g.upper, velocity=g.velocity,
                     margin=g.margin, guard_w=g.natural_frequency,
                     guard_fraction=g.velocity_fraction, guard_damping=g.velocity_damping)
        v["holds"] = bool(act.holds)
        if self._jdob is not None:
            Aj, Bj, Cj, sl = self._jdob
            v.update(jdob=1, Aj=Aj, Bj=Bj, Cj=Cj, s_jdob=sl.start, n_jdob=sl.stop - sl.start)
        if self._stop_D is not None:
            v["stop_D"] = self._stop_D
        if self._limits is not None:
            v.update(limits=1, tau_limits=np.broadcast_to(self._limits, (n,)))
        v.update(aw_ismc=v.get("aw_ismc", 0), applied=bool(self._applied),
                 robot_gravity=self._robot_gravity, rate_flags=bool(self._rate_flags))
        if self._driver is not None:
            own, (delay, a, step, franky), _ = self._driver
            v.update(driver=1, own=own is not None, franky=bool(franky), delay=int(delay),
                     a=float(a), rate=step is not None, s_replica=self._replica.start,
                     n_replica=self._replica.stop - self._replica.start)
            if own is not None:
                v.update(own_step=own, s_own=self._own.start)
            if step is not None:
                v["step"] = step
        ints, scalars, floats = tick.pack(v)
        self._config = (ints, scalars, floats)
        self._values = v                            # FusedLoop.direct packs them again
        self._size = int(sum(self.layout.values()))
        self._none = np.zeros(0)
        self._no_seat = np.zeros(3 * m)

    def compute(self, x: np.ndarray, state: np.ndarray, ref: np.ndarray, t: float,
                seat: Optional[np.ndarray] = None, f=None, ft=None, sw=None,
                kb=None, dtau=None, checked: bool = False) -> np.ndarray:
        """The tick (``layout``) at time ``t`` [s] from the held state ``x`` (nx), the
        estimated ``state`` [q; v] (2n), the reference ``ref`` (3m) and, where the case has
        them, the SlidingModeLaw's ``seat``, the external wrench ``f`` (m), the F/T wrench
        ``ft`` (6), a live session's switches ``sw`` (3) and the gains ``kb`` [K; B] (2m),
        and ``dtau`` (n), the last period's torque as the robot reports it less the
        replica's (stages.measured_correction):
        pydrake's model quantities at the state, then the compiled tick
        (tick.controller_tick). What the output port computes from its inputs, and what a
        robot loop calls without a Simulator (FusedLoop). ``checked``: ``x``, ``state`` and
        ``ref`` (and ``seat``) are writable float arrays and the state is finite (the robot
        loop's status check): not checked again."""
        if not checked:
            state, x, ref = _own(state), _own(x), _own(ref)     # one compiled signature
            if not tick.all_finite(state):          # Drake would abort (DRAKE_DEMAND)
                raise RuntimeError("the controller's estimated state is not finite")
        tk, none = self._task, self._none
        M, bias, tau_g, p, R, Jf, Jdvf = model_quantities(
            tk._plant, tk._ctx, tk._frame, state, tk.orientation is not None, tk._scratch,
            tk._damping, tk._gravity, self.robot_torque_space)
        sensed = self.sensed(x, state, ft)
        out = np.empty(self._size)
        ints, scalars, floats = self._config
        if seat is None:
            seat = self._no_seat
        elif not checked:
            seat = _own(seat)
        tick.controller_tick(ints, scalars, floats, x, seat, float(t), state,
                             ref, M, bias, tau_g, p, R, Jf, Jdvf,
                             none if f is None else _own(f), sensed, len(sensed) > 0,
                             none if sw is None else _own(sw), none if kb is None else _own(kb),
                             none if dtau is None else _own(dtau), out)
        return out

    def sensed(self, x: np.ndarray, state: np.ndarray, ft) -> np.ndarray:
        """The F/T sensor's J_s^T F [N m] the monitor subtracts at this tick (its sensor's
        wrench ``ft`` and the monitor's flag in the held state ``x``), else empty."""
        if self._mon is not None and ft is not None and x[self._mon_sl[0]][self._mon._k + 5]:
            s = self._mon.sensed_torque(state[:self.n], np.asarray(ft, dtype=float))
            if s is not None:
                return _own(s)
        return self._none

    def _initialize(self, context: Context, discrete_state: DiscreteValues) -> None:
        start, seat = self.initial_state(context.get_time(), self._x.Eval(context),
                                         self._r.Eval(context), **self._inputs(context))
        discrete_state.set_value(self._start, np.concatenate(([context.get_time()], start)))
        if seat is not None:
            discrete_state.set_value(self._seat, seat)

    def initial_state(self, t: float, state: np.ndarray, ref: np.ndarray, f=None, ft=None,
                      sw=None, kb=None):
        """(x0, seat) at the first tick: the held state with the ISMC's z(0) = -e_z(0)
        seated (IntegralSlidingMode's form) and the energy tank's K_-1, and the
        SlidingModeLaw's seat c = -e_z(0) (None in the other form, or without an ISMC).
        ``state`` = [q; v], ``ref`` the reference (3m) at t, the optional inputs as
        ``compute`` takes them."""
        x = self.x0.copy()
        if self._tank is not None:                  # K_-1: the stiffness asked for at t0
            x[self._tank[1]][1:] = kb[:self.m]
        if self._ismc is None:
            return x, None
        d = self._task.evaluate(np.asarray(state, float), ref, TaskDynamics(),
                                copy_state=True)
        stack = np.concatenate((d.task_state, ref))
        w = None
        if self._known_ismc:
            lam = self._lambda_inv_f(d, f)
            w = lam * (1.0 if sw[2] > 0.5 else 0.0) if self._live else self._ismc_w(d, f)
        if not self._zmode:
            seat = -self._E.dot(stack)
            if w is not None:                    # W(0) = 0: -T w(0)
                seat = np.concatenate([seat, -self.T * w])
            return x, seat
        z_sl, w_sl, _ = self._zsl            # IntegralSlidingMode: z(0) = -e_z(0),
        x[z_sl] = -self._E.dot(stack)       # W_prev = -T w(0)
        if w is not None:
            x[w_sl] = -self.T * w
        return x, None

    def reseat(self, context: Context, memory: Optional[np.ndarray], s2: np.ndarray) -> None:
        """s2 = 0 at this context's inputs (RobustImpedanceController.reseat_sliding_surface):
        the SlidingModeLaw's seat, or IntegralSlidingMode's z in ``memory`` (the hold's
        state, changed in place), less ``s2`` in the velocity rows."""
        seat = None if self._zmode else \
            context.get_mutable_discrete_state(self._seat).get_mutable_value()
        self.reseat_arrays(seat, memory, s2)

    def reseat_arrays(self, seat: Optional[np.ndarray], memory: Optional[np.ndarray],
                      s2: np.ndarray) -> None:
        """``reseat`` on the arrays themselves (in place): the seat (SlidingModeLaw's form)
        or the held state ``memory`` (IntegralSlidingMode's)."""
        m, s2 = self.m, np.asarray(s2, dtype=float)
        if not self._zmode:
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
        x = self.x0
        if self._mem is not None:          # the held state, or x0 before the first sample
            start = context.get_discrete_state(self._start).get_value()
            x = start[1:] if context.get_time() == start[0] else self._mem.Eval(context)
        output.SetFromVector(self.compute(
            x, self._x.Eval(context), self._r.Eval(context), context.get_time(),
            context.get_discrete_state(self._seat).get_value(), **self._inputs(context)))


_WARM: List[bool] = []


def _warm_up(fused: "FusedController") -> None:
    """Compile (or load from the cache) the tick once per process, before a first tick
    (jit.warm_up: a first compile is said in one line, a failure turns to Python): a tick
    at q = 0 with the inputs zero."""
    if _WARM:
        return
    _WARM.append(True)
    n, m = fused.n, fused.m
    kb = np.concatenate([fused._K, fused._B]) if fused._variable else None

    def calls() -> None:
        fused.compute(fused.x0, np.zeros(2 * n), np.zeros(3 * m), 0.0,
                      f=np.zeros(m) if fused._f is not None else None,
                      ft=np.zeros(6) if getattr(fused, "_ft", None) is not None else None,
                      sw=np.ones(3) if fused._live else None, kb=kb)
    jit.warm_up(calls)


def _own(a) -> np.ndarray:
    """``a`` as a writable float array (a port's value is read-only; the compiled tick takes
    one type of array)."""
    a = np.asarray(a, dtype=float)
    return a if a.flags.writeable else a.copy()


class FusedLoop:
    """The fused controller ticked without a Simulator (the robot loop's form): the held
    state and the ISMC's seat are this object's arrays, each tick one ``compute``, each
    update ``commit``. The same arithmetic as the diagram (FusedController's output, the
    C++ hold sampling ``next``), without the Simulator's step, the port Evals and their
    caches around it.

    ``controller``: a RobustImpedanceController built with implementation="fused" (its
    FusedController is called, never simulated)."""

    def __init__(self, controller):
        self.fused: FusedController = controller.blocks["fused_controller"]
        f = self.fused
        self.memory = f.x0.copy()                   # the held state (nx)
        self.seat = np.zeros(3 * f.m if f._known_ismc else 2 * f.m)
        offsets = np.cumsum([0] + list(f.layout.values()))
        #: {segment: slice} of a tick (FusedController.layout).
        self.slices = {k: slice(int(offsets[i]), int(offsets[i + 1]))
                       for i, k in enumerate(f.layout)}
        self._next = self.slices.get("next")
        self.out: Optional[np.ndarray] = None        # the last tick computed
        self.previous = self.memory                 # the held state before the last update
        self.inputs: dict = {}                      # the optional inputs (compute's)
        self._direct = None                         # tick_row's configuration (direct)

    def start(self, t: float, state: np.ndarray, ref: np.ndarray) -> None:
        """The initialization event at the first tick: z(0) or the seat, s(0) = 0."""
        self.memory, seat = self.fused.initial_state(t, state, ref, **self.inputs)
        if seat is not None:
            self.seat = seat

    def tick(self, t: float, state: np.ndarray, ref: np.ndarray,
             checked: bool = False) -> np.ndarray:
        """The tick at t (``slices`` name its segments); kept as ``out``. ``checked``: the
        state is a finite float array of the caller's own (compute's)."""
        self.out = self.fused.compute(self.memory, state, ref, t, self.seat, checked=checked,
                                      **self.inputs)
        return self.out

    def direct(self, reference=None, log=None) -> None:
        """Ticks as one compiled call from pydrake's values (``tick_row``,
        stages.loop_tick): ``reference`` (amplitude, angular frequency, phase, centre,
        ramp [s]) of a Lissajous source computed in that call (else tick_row's ``ref`` is
        the reference); ``log`` (the state's first column, row positions, positions in the
        tick) of the row it fills."""
        f = self.fused
        tk = f._task
        v = dict(f._values, bias_mode=bias_mode(tk._scratch, tk._gravity,
                                                f.robot_torque_space))
        #: model_calls' arguments before the state, and after it
        self._model = ((tk._plant, tk._ctx, tk._frame),
                       (tk.orientation is not None, tk._scratch, tk._gravity,
                        f.robot_torque_space, v["bias_mode"]))
        if tk._damping is not None and v["bias_mode"] != BIAS_GIVEN:
            v["damping"] = tk._damping
        if reference is not None:
            amplitude, omega, phase, center, ramp = reference
            v.update(ref_source=1, ref_A=amplitude, ref_w=omega, ref_phase=phase,
                     ref_c=center, ref_ramp=ramp, ref_offset=np.zeros(3 * f.m))
        width = 1 + 2 * f.n
        if log is not None:
            v.update(log_state=log[0], log_positions=log[1], log_gather=log[2])
            width = max(log[0] + 2 * f.n, 1 + int(np.max(log[1], initial=0)))
        self._direct = tick.pack(v)
        self._ref = np.zeros(3 * f.m)               # the reference the call computes
        jit.warm_up(lambda: self._warm(width))

    def _warm(self, width: int) -> None:
        """One tick_row at q = 0 (compiles loop_tick, or loads it), forgotten."""
        out = self.out
        self.tick_row(0.0, np.zeros(2 * self.fused.n), np.zeros(width),
                      np.zeros(3 * self.fused.m))
        self.out = out

    def set_offset(self, offset: np.ndarray) -> None:
        """The anchor's offset added to a Lissajous source's reference (``direct``)."""
        ints, _, fl = self._direct
        start, rows, cols = ints[len(tick.INTS) + 3 * tick.A.ref_offset:][:3]
        if rows * cols != len(offset):
            raise ValueError("FusedLoop.set_offset: direct() was given no reference to offset")
        fl[start:start + rows * cols] = offset
        ints[tick.I.anchored] = 1

    def tick_row(self, t: float, state: np.ndarray, row: np.ndarray,
                 ref: Optional[np.ndarray] = None) -> bool:
        """The tick at t (as ``tick``: kept as ``out``) in one compiled call, its log
        written into ``row`` (``direct``'s configuration); ``ref``: the reference where
        ``direct`` computes none. ``state``: a finite float array of the caller's own.
        Whether the command is finite."""
        f = self.fused
        before, after = self._model
        M, bias, tau_g, X, Jf, Jdvf = model_calls(*before, state, *after)
        inputs = self.inputs
        sensed = f.sensed(self.memory, state, inputs.get("ft")) if f._mon is not None \
            else f._none
        dtau = inputs.get("dtau")
        self.out = out = np.empty(f._size)
        ints, sc, fl = self._direct
        return tick.loop_tick(ints, sc, fl, self.memory, self.seat, float(t), state,
                              self._ref if ref is None else ref, M, bias, tau_g, X.T, Jf,
                              Jdvf, sensed, f._none if dtau is None else dtau, out, row)

    def commit(self) -> None:
        """The update of the last tick: the held state becomes its ``next`` (the one before
        is kept as ``previous``)."""
        self.inputs.pop("dtau", None)           # the robot's report of one period only
        if self._next is not None:      # a view: each tick's out is a new array
            self.previous = self.memory
            self.memory = self.out[self._next]

    def measured(self, controller, measured, sent) -> None:
        """controller.driver_model.measured at the start of a tick that follows the last
        without a gap: the torque that acted over the last period, as the robot reports it
        (``measured``, tau_J_d), against the replica's prediction of it gives the tick's
        ``dtau`` (stages.measured_correction), and the replica is recomputed from it
        (RobustImpedanceController.synced_replica)."""
        f, n = self.fused, self.fused.n
        delay = f._driver[1][0]
        before = self.previous[f._replica]              # the held state of the last tick
        predicted = before[(1 + delay) * n:(2 + delay) * n]
        self.inputs["dtau"] = np.asarray(measured, dtype=float) - predicted
        self.memory[f._replica] = controller.synced_replica(self.memory[f._replica],
                                                            measured, sent)

    def segment(self, name: str) -> np.ndarray:
        """A segment of the last tick (a view)."""
        return self.out[self.slices[name]]

    def reseat(self) -> None:
        """s2 = 0 at the last tick's inputs (then tick again)."""
        self.fused.reseat_arrays(self.seat, self.memory, self.segment("sliding_variable"))
