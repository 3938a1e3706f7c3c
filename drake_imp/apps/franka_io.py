"""Drive a Franka (FR3, Panda) through its own client library, libfranka, with franky-control
(``pip install 'drake-imp[franka]'``) as the transport: the robot loop of ``robot_io``
(RobotControl: the watchdog, anchored reference, log, collision monitor) fed by libfranka's
1 kHz torque-control callback instead of LCM messages.

The command path is the robot's: each cycle's state reaches the callback, the torque computed
from it is handed to franky's SimpleTorqueMotion (``set_torque``; its per-cycle step limit
``max_delta_tau`` and 50 ms signal watchdog), sent by libfranka through its low-pass
(``cutoff_frequency``) and, when asked, its rate limiter; the robot adds its own gravity
compensation. The scenario's ``robot.driver`` names that path (``torque_filter_hz`` the
cutoff, ``torque_rate_limit`` x period franky's ``max_delta_tau``, ``command_delay`` the cycles
between a state and the torque that answers it), so ``controller.driver_model: {mirror:
true}`` is the controller's model of it; ``identify_command_path`` measures it from a log.

Stops: a reflex or a libfranka error is a FrankaStopped naming it (libfranka's error names,
e.g. ``joint_velocity_violation``); a robot that cannot be reached, answers with another
protocol version, or a missing franky is a FrankaUnavailable. Neither is a traceback.
"""
from __future__ import annotations

import re
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

import numpy as np

from drake_imp.apps.robot_io import (  # noqa: F401 - LateAnswers: re-exported
    LateAnswers,
    ProtocolError,
    RobotControl,
    RobotStopped,
    _say_stderr,
)

FRANKY_MISSING = ("the franka driver needs franky-control (libfranka's Python client): "
                  "pip install 'drake-imp[franka]'")

#: libfranka's ``kMaxCutoffFrequency``: the low-pass off.
MAX_CUTOFF_FREQUENCY = 1000.0


class FrankaUnavailable(RuntimeError):
    """The robot cannot be driven: franky missing, host unreachable, another server version."""


class FrankaStopped(RobotStopped):
    """The robot stopped the motion (a reflex, a libfranka error) or the connection broke;
    ``errors``: libfranka's error names, when it gave them."""

    def __init__(self, message: str, errors: Optional[List[str]] = None,
                 t: Optional[float] = None):
        super().__init__(message)
        self.errors = list(errors or [])
        self.t = t                          # robot time of the last cycle answered [s]


def import_franky():
    try:
        import franky
    except ImportError:
        raise FrankaUnavailable(FRANKY_MISSING) from None
    return franky


def error_names(message: str) -> List[str]:
    """libfranka's error names (franky.Errors' fields, which franky lowercases) mentioned in
    an exception's text, spelt as libfranka spells them (``tau_J_range_violation``)."""
    try:
        known = {n for n in dir(import_franky().Errors) if not n.startswith("_")}
    except FrankaUnavailable:
        known = set()
    words = re.findall(r"[A-Za-z]+(?:_[A-Za-z]+)+", message)
    found = []
    for w in words:
        if w.lower() in known and w not in found:
            found.append(w)
    return found


@dataclass(frozen=True)
class CommandPath:
    """What libfranka and franky do to the torque between the callback and the joints."""
    cutoff_frequency: float = 100.0          # Hz, libfranka's first-order low-pass
    limit_rate: bool = False                 # libfranka's own rate limiter (franky: off)
    max_delta_tau: float = 1.0               # N m per cycle, franky's step limit

    @classmethod
    def from_driver(cls, driver, period: float) -> "CommandPath":
        """From a scenario's ``robot.driver``: its low-pass is libfranka's cutoff (none: off),
        its rate limit times the period franky's step limit (none: 1000 N m, off). Measured on
        franky-sim: the step limit acts on the *filtered* torque the robot was last sent, so a
        step it clips reaches the joints at a x max_delta_tau a cycle (a the filter's gain,
        0.386 at 100 Hz); docs/franka.md."""
        rate = driver.torque_rate_limit
        step = 1000.0 if rate is None else float(np.min(np.asarray(rate, dtype=float))) * period
        return cls(cutoff_frequency=MAX_CUTOFF_FREQUENCY if driver.torque_filter_hz is None
                   else float(driver.torque_filter_hz), max_delta_tau=step)


#: A Franka's command path through franky, as ``robot.driver`` models it: libfranka's
#: low-pass at its default cutoff, franky's step limit (SimpleTorqueMotion's max_delta_tau,
#: before the low-pass) at kMaxTorqueRate, one cycle between the callback and the joints.
FRANKA_DRIVER = {"command_delay": 1, "torque_filter_hz": 100.0, "torque_rate_limit": 1000.0,
                 "rate_limiter": "franky"}
#: What a robust controller needs to know of it: the replica, and its own command kept within
#: the step limit at every cycle.
FRANKA_DRIVER_MODEL = {"mirror": True, "limit_command": True, "measured": True}


def _flow(d: Dict) -> str:
    return "{" + ", ".join(f"{k}: {str(v).lower() if isinstance(v, bool) else v}"
                           for k, v in d.items()) + "}"


def franka_defaults(s, measured_given: bool = False) -> Tuple[Dict, List[str]]:
    """What ``--driver franka`` adds to a case that leaves it out: (a scenario override,
    the keys it sets as one phrase each). A robot.driver that is a perfect robot gets the
    Franka's command path (FRANKA_DRIVER; its sensor keys stay); a DOB or ISMC with no
    controller.driver_model gets the mirror with limit_command, corrected by the robot's
    tau_J_d (FRANKA_DRIVER_MODEL); a driver model that does not say ``measured``
    (``measured_given``) gets ``measured: true``. The scenario's own keys take precedence;
    ``refuse_for_franka`` refuses one that contradicts the Franka's."""
    d, c = s.robot.driver, s.controller
    override: Dict = {}
    said: List[str] = []
    if not d.torque_path():         # a perfect robot
        override["robot"] = {"driver": dict(FRANKA_DRIVER)}
        said.append(f"robot.driver: {_flow(FRANKA_DRIVER)}")
    if (c.dob is not None or c.ismc is not None) and c.driver_model is None:
        override["controller"] = {"driver_model": dict(FRANKA_DRIVER_MODEL)}
        said.append(f"controller.driver_model: {_flow(FRANKA_DRIVER_MODEL)}")
    elif c.driver_model is not None and not measured_given and not c.driver_model.measured:
        override["controller"] = {"driver_model": {"measured": True}}
        said.append("controller.driver_model.measured: true (the robot's tau_J_d)")
    return override, said


def refuse_for_franka(s) -> Optional[str]:
    """Why a case must not reach a Franka (None: it may), naming every key of the fix. What
    ``franka_defaults`` adds is not refused: a robot.driver that contradicts the Franka's
    (a perfect robot, or a rate limit in libfranka's form: through franky it is the step
    limit before the low-pass; measured on franky-sim, a proposed case that models it as
    libfranka's was lost within 0.2 s), or a DOB / ISMC that does not model it."""
    d = s.robot.driver
    fix = f"robot.driver: {_flow(FRANKA_DRIVER)}"
    if not d.torque_path():         # a perfect robot
        return f"robot.driver is a perfect robot; a Franka's command path is {fix}"
    if d.torque_rate_limit is not None and d.rate_limiter != "franky":
        return ("robot.driver.rate_limiter is libfranka's limitRate, but through franky the "
                "rate limit is SimpleTorqueMotion's step limit before the low-pass; a "
                f"Franka's command path is {fix}")
    robust = s.controller.dob is not None or s.controller.ismc is not None
    if robust and s.controller.driver_model is None:
        return ("its DOB / ISMC do not model the robot's command path; give "
                f"controller.driver_model: {_flow(FRANKA_DRIVER_MODEL)}")
    return None


def _revolute_joints(urdf_text: str) -> Dict[str, Dict[str, float]]:
    root = ET.fromstring(urdf_text)
    joints = {}
    for j in root.iter("joint"):
        if j.get("type") not in ("revolute", "continuous", "prismatic"):
            continue
        lim = j.find("limit")
        joints[j.get("name")] = {} if lim is None else {
            k: float(lim.get(k)) for k in ("lower", "upper", "velocity", "effort")
            if lim.get(k) is not None}
    return joints


def compare_models(served: str, scenario: str, tolerance: float = 1e-6) -> List[str]:
    """Where the scenario's URDF disagrees with the one the robot serves (joint names and
    limits), one phrase each; empty when they agree."""
    a, b = _revolute_joints(served), _revolute_joints(scenario)
    if list(a) != list(b):
        return [f"joints {list(b)} in the scenario's URDF, {list(a)} on the robot"]
    out = []
    for name in a:
        for k, v in a[name].items():
            w = b[name].get(k)
            if w is None or abs(w - v) > tolerance * max(1.0, abs(v)):
                out.append(f"{name} {k} {w} in the scenario's URDF, {v:g} on the robot")
    return out


def connect(host: str):
    """franky.Robot(host) without real-time enforcement checks of its own (the loop's
    scheduling is --realtime's), or FrankaUnavailable in one line."""
    franky = import_franky()
    try:
        return franky.Robot(host, realtime_config=franky.RealtimeConfig.Ignore)
    except franky.IncompatibleVersionException as e:
        raise FrankaUnavailable(f"the robot at {host} speaks another protocol version than "
                                f"this libfranka: {' '.join(str(e).split())}") from None
    except Exception as e:  # noqa: BLE001 - NetworkException and libfranka's others
        raise FrankaUnavailable(f"cannot reach a Franka at {host}: "
                                f"{' '.join(str(e).split())}") from None


class FrankaControl(RobotControl):
    """The scenario's controller on a Franka through libfranka (module docstring). Build it
    with the robot's first state as q0 (``for_robot``)."""

    #: libfranka's low-pass and rate limit (and franky's step limit) run on the client, once
    #: per callback, against the robot's last commanded torque tau_J_d: over a gap of late
    #: callbacks nothing steps and the robot holds the filtered torque it last got.
    GAP_DRIVER = "torque"
    #: The robot reports tau_J_d (controller.driver_model.measured).
    REPORTS_TORQUE = True

    def __init__(self, s, robot, path: Optional[CommandPath] = None, warn=_say_stderr,
                 excitation: float = 0.0, late: Optional[LateAnswers] = None, **options):
        """``excitation`` [N m] > 0: a small dither added to every command (each joint's sign
        drawn every 10 cycles), so that the command path can be identified from tau_J_d
        (identify_command_path needs a command that changes; a smooth one leaves the delay
        and the cutoff unresolved). ``late``: answers handed back late on purpose."""
        super().__init__(s, "franka", None, warn=warn, **options)
        #: controller.driver_model.measured: the replica corrected by tau_J_d every tick
        self._measured = self.controller.measured_driver_model()
        self.late = late
        self._late_rng = np.random.default_rng(late.seed if late is not None else 0)
        self.late_answers = 0
        self.excitation = float(excitation)
        self._rng = np.random.default_rng(0)
        self._dither = np.zeros(self.n)
        self.robot = robot
        self.path = path or CommandPath.from_driver(s.robot.driver, self.T)
        self.motion = None
        self.failure: Optional[BaseException] = None
        self.done = False
        self.duration: Optional[float] = None
        #: Per tick, what the robot reports: tau_J_d (the torque it was commanded, after
        #: libfranka's filter), tau_J (measured), control_command_success_rate.
        self.robot_rows: List[np.ndarray] = []
        self._zero = np.zeros(self.n)
        self._sent = np.zeros(self.n)

    @classmethod
    def for_robot(cls, s, robot, **kw) -> "FrankaControl":
        """q0 (the controller's posture and the stability check's) from the robot's state."""
        q = np.array(robot.state.q, dtype=float)
        if len(q) != len(s.robot.initial_positions):
            raise ProtocolError(f"the robot has {len(q)} joints, the scenario's "
                                f"robot.initial_positions {len(s.robot.initial_positions)}")
        s.robot.initial_positions = q.tolist()
        s.robot.initial_velocities = None
        return cls(s, robot, max_start_error=np.inf, **kw)

    def last_sent(self) -> np.ndarray:
        """What the robot got last: the command with the excitation's dither."""
        return self._sent

    def send(self, utime: int, tau) -> None:
        tau = np.asarray(tau, dtype=float)
        if self.excitation > 0.0 and self.failure is None and not self.done:
            if self.k % 10 == 0:
                self._dither = self.excitation * self._rng.choice((-1.0, 1.0), self.n)
            tau = tau + self._dither
        self._sent = tau
        if self.motion is not None:
            self.motion.set_torque(tau)

    def _callback(self, state, time_step, rel_time, abs_time, signal) -> None:
        """libfranka's control thread, once a cycle: never raises (an exception here would
        end the process); a stop sends zero torque and is reported by run()."""
        received = time.perf_counter()
        if self.failure is not None or self.done:
            self.send(0, self._zero)
            return
        try:
            utime = int(round(state.time.to_sec() * 1e6))
            self.handle(received, utime, np.array(state.q), np.array(state.dq),
                        measured=np.array(state.tau_J_d) if self._measured else None)
            self.robot_rows.append(np.concatenate((
                state.tau_J_d, state.tau_J, (state.control_command_success_rate,),
                self._sent)))
            if self.duration is not None and \
                    (utime - self.t0) * 1e-6 >= self.duration - 1e-9:
                self.done = True
            if self.late is not None and self.late.late_at((utime - self.t0) * 1e-6,
                                                           self._late_rng):
                self.late_answers += 1
                while time.perf_counter() - received < self.late.delay:
                    pass                                # the answer leaves late
        except BaseException as e:  # noqa: BLE001 - RobotStopped, ProtocolError, bugs
            self.failure = e
            try:
                self.send(0, self._zero)
            except Exception:  # noqa: BLE001
                pass

    def run(self, duration: Optional[float] = None, poll: float = 0.02) -> None:
        """Until robot time ``duration`` (None: until Ctrl-C). Then franky's TorqueStopMotion
        ramps the torque to a damping law and the arm comes to rest. Raises FrankaStopped (a
        reflex, a libfranka error, the connection lost), RobotStopped / ProtocolError (the
        watchdog, as over LCM)."""
        franky = import_franky()
        self.duration = duration
        motion = franky.SimpleTorqueMotion(max_delta_tau=self.path.max_delta_tau)
        motion.register_callback(self._callback)
        self.motion = motion
        stopping = False
        try:
            self.robot.move(motion, asynchronous=True, limit_rate=self.path.limit_rate,
                            cutoff_frequency=self.path.cutoff_frequency)
            while not self.robot.join_motion(timeout=poll):     # True once it has ended
                if (self.done or self.failure is not None) and not stopping:
                    self.robot.move(franky.TorqueStopMotion(), asynchronous=True)
                    stopping = True
        except KeyboardInterrupt:
            self.failure = self.failure or KeyboardInterrupt()
            self._stop_now(franky)
            raise
        except Exception as e:  # noqa: BLE001 - franky.ControlException, NetworkException..
            text = " ".join(str(e).split())
            names = error_names(text)
            what = ("the robot stopped the motion: " + ", ".join(names)) if names else \
                f"libfranka: {text[:300]}"
            last = self.log.last()
            t = float(last[0]) if last is not None else 0.0     # robot time
            raise FrankaStopped(f"{what} at t = {t:.3f} s (libfranka: {text[:200]})",
                                names, t) from None
        if self.failure is not None:
            raise self.failure

    def _stop_now(self, franky) -> None:
        try:
            self.robot.move(franky.TorqueStopMotion(), asynchronous=True)
            self.robot.join_motion(timeout=3.0)
        except Exception:  # noqa: BLE001 - the robot's own stop is what is left
            try:
                self.robot.stop()
            except Exception:  # noqa: BLE001
                pass

    def result(self):
        r = super().result()
        k = len(r.t)
        n = self.n
        rows = np.array(self.robot_rows[:k], dtype=float).reshape(-1, 3 * n + 1)
        if len(rows) == k:
            r.signals["tau_J_d"] = rows[:, :n]
            r.signals["tau_J"] = rows[:, n:2 * n]
            r.signals["success_rate"] = rows[:, 2 * n:2 * n + 1]
            r.signals["tau_sent"] = rows[:, 2 * n + 1:]      # tau plus the excitation
        r.meta.update({"excitation": self.excitation, "late_answers": self.late_answers,
                       "cutoff_frequency": self.path.cutoff_frequency,
                       "max_delta_tau": self.path.max_delta_tau,
                       "limit_rate": self.path.limit_rate})
        return r


def identify_command_path(tau_command: np.ndarray, tau_seen: np.ndarray, period: float,
                          max_delay: int = 5, max_delta_tau: Optional[float] = None) -> dict:
    """The delay d [cycles] and first-order cutoff f [Hz] that best explain what the robot
    reports (``tau_seen``: its tau_J_d, a row per tick) from the torques the loop computed
    (``tau_command``, the same ticks), by one-step prediction:

        tau_seen_k = a c_k + (1 - a) tau_seen_{k-1},  c_k = clip(tau_command_{k-d},
                     tau_seen_{k-1} +- max_delta_tau),  a = 2 pi T f / (2 pi T f + 1)

    (libfranka's low-pass after franky's step limit, which acts on the filtered torque the
    robot was last sent; None: no step limit). Each tick's best d; the most common one is
    the path's delay, and a is fitted by least squares on its ticks alone. Returns delay
    (the cycles by which tau_J_d lags the command), share (the ticks at that delay),
    command_delay (the scenario key: delay - 1, since tau_J_d at tick k
    is the torque that acted over the step ending at k), cutoff_hz, the rms residual [N m]
    and the rms of the signal's change per cycle (what the prediction had to explain)."""
    u, y = np.asarray(tau_command, dtype=float), np.asarray(tau_seen, dtype=float)
    prev, now = y[max_delay:-1], y[max_delay + 1:]
    z = now - prev
    xs, per_tick = [], []
    for d in range(max_delay + 1):
        c = u[max_delay + 1 - d:len(u) - d]
        if max_delta_tau is not None:
            c = np.clip(c, prev - max_delta_tau, prev + max_delta_tau)
        x = c - prev                     # now - prev = a (c - prev)
        a = float(np.clip((x * z).sum() / max((x * x).sum(), 1e-300), 1e-6, 1.0))
        xs.append(x)
        per_tick.append(np.abs(a * x - z).max(axis=1))
    # Each tick's best delay; the most common is the path's. A tick the robot answered
    # late (an older command held: on a busy machine, 2-40 % of them) would bias a fit over
    # all ticks, so the cutoff is fitted on the ticks of that delay alone.
    best = np.argmin(np.array(per_tick), axis=0)
    d = int(np.bincount(best, minlength=max_delay + 1).argmax())
    keep = best == d
    x, zk = xs[d][keep].ravel(), z[keep].ravel()
    a = float(np.clip(x.dot(zk) / max(x.dot(x), 1e-300), 1e-6, 1.0))
    res = float(np.sqrt(np.mean((a * x - zk) ** 2)))
    f = MAX_CUTOFF_FREQUENCY if a >= 1.0 - 1e-9 else a / ((1 - a) * 2 * np.pi * period)
    return {"delay": d, "cutoff_hz": float(f), "rms_residual": res,
            "rms_change": float(np.sqrt(np.mean(z ** 2))),
            "share": float(keep.mean()),     # of the ticks, those at this delay
            # tau_J_d in the state of tick k is the torque that acted over the step that
            # ended there: a robot without delay shows the answer to state k at k + 1.
            "command_delay": max(d - 1, 0)}


def session_metrics(result, period: float) -> dict:
    """What a Franka session shows: the hand's error to the reference after the first
    second [m] (position axes), the command's peak rate [N m/s, between consecutive
    commands over the time between them], the lowest
    control_command_success_rate after the first 0.1 s, and the command path identified
    from tau_J_d."""
    t = result.t
    out = {"max_error_after_1s_m": None, "max_command_rate": 0.0, "min_success_rate": None,
           "identified_path": None, "late_answers": int(result.meta.get("late_answers", 0))}
    if len(t) == 0:
        return out
    axes = [i for i, a in enumerate(result.meta.get("task_axes", [])) if a in ("x", "y", "z")]
    if axes and (t >= 1.0).any():
        e = np.linalg.norm(result["x"][:, axes] - result["xd"][:, axes], axis=1)
        out["max_error_after_1s_m"] = float(e[t >= 1.0].max())
    if len(t) > 1:          # what was sent (with --identify's dither), else what was computed
        sent = result["tau_sent"] if "tau_sent" in result.signals else result["tau"]
        # Over the time between the commands: a cycle libfranka skipped (the loop answered
        # late) is 2 ms, over which the controller's own rate limit allows two steps.
        dt = np.maximum(np.diff(t), period)[:, None]
        out["max_command_rate"] = float((np.abs(np.diff(sent, axis=0)) / dt).max())
    if "success_rate" in result.signals:
        # libfranka's rate counts the commands of the last cycles: over the first 0.1 s it
        # starts from nothing answered yet (measured on franka-sim: 0 at the first state,
        # 1/3 at the third).
        rate = result["success_rate"][t >= 0.1] if (t >= 0.1).any() else result["success_rate"]
        out["min_success_rate"] = float(rate.min())
        if len(t) > 50:
            out["identified_path"] = identify_command_path(
                result["tau_sent"], result["tau_J_d"], period,
                max_delta_tau=result.meta.get("max_delta_tau"))
    return out
