"""Drive a robot over LCM with Drake's own driver messages: a simulated robot station and the
controller, each behind Drake's Panda (``lcmt_panda_status`` / ``lcmt_panda_command``, torque
mode, 1 kHz) or IIWA (``lcmt_iiwa_status`` / ``lcmt_iiwa_command``, torque-only, status every
``kIiwaLcmStatusPeriod`` = 5 ms) protocol, as drake-franka-driver and drake-iiwa-driver
speak it.

- ``RobotStation``: the scenario's true plant (disturbances, payload, friction, contact,
  effort limits, and the robot's own gravity compensation) as a robot: status on the status
  channel, torque commands from the command channel. Lockstep (one plant step per received
  command: deterministic; the status is published again after 20 ms without an answer, and
  the control re-sends the command of a repeated status, so that a displaced message costs
  time, not determinism) or real time. A missing command (none for 2 periods) is held for at
  most ``hold`` = 10 ms of robot time, then the robot applies zero torque plus joint damping,
  and says so, as a real arm's communication reflex would.
- ``RobotControl``: the scenario's controller against whatever answers on the channels: each
  status gives the state (time is the robot's ``utime``), the command is computed and
  published at once. A watchdog stops it (zero torque sent, one line) after 3 missed periods,
  on a non-finite state or a joint speed above the URDF limit; a message with the wrong
  ``num_joints`` or control mode is refused naming the field.
- Bad packets never kill either loop: bytes that are not a message of the channel's type
  (random bytes, another type's fingerprint, a truncated message, arrays that disagree with
  their counts) are dropped, counted (``bad_packets``) and said once per kind, naming the
  channel; the loop goes on with the last valid message (the watchdog still counts periods
  without a valid status).

The watchdog is not a safety controller: the robot's own limits stay on.
Per-joint vectors in the messages are in the model's velocity order (the Panda's and the
IIWA's joint order). Network hygiene: the default URL is Drake's (UDP multicast, ttl=0: no
packet leaves the host); ``memq://`` serves one process.
"""
from __future__ import annotations

import gc
import math
import re
import struct
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Dict, List, Optional

import numpy as np

from drake_imp.control import jit
from drake_imp.control import stages as st
from drake_imp.sim.systems.reflexes import brake_damping

#: Drake's default LCM URL: UDP multicast with ttl=0 (packets never leave this host).
DEFAULT_URL = "udpm://239.255.76.67:7667?ttl=0"


@contextmanager
def _no_gc():
    """No garbage-collector pause in a 1 kHz loop (a gen-2 collection takes milliseconds);
    a collection runs after it."""
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


class ProtocolError(ValueError):
    """A message does not fit the driver's protocol; the message names the field."""


class BadPacket(ValueError):
    """A packet that is not a message of the channel's type (random bytes, another type's
    fingerprint, a truncated message, arrays that disagree with their counts): dropped and
    counted, never fatal. ``kind`` names the error for the one line that says so."""

    def __init__(self, kind: str, detail: str = ""):
        super().__init__(f"{kind}{': ' + detail if detail else ''}")
        self.kind = kind


class TickLog:
    """The robot loop's log: one row of ``width`` floats per tick, written in place into
    preallocated blocks of ``block`` rows, a new block when one is full. The rows written
    are never copied on a tick: growing one array by doubling had copied them all, a stall
    of 8 ms at 4,096 rows and 30-370 ms from 8,192 to 131,072 (measured), which at a
    robot's 1 kHz is that many cycles unanswered."""

    def __init__(self, width: int, block: int = 4096):
        self._width, self._block = int(width), int(block)
        self._blocks: List[np.ndarray] = [np.zeros((self._block, self._width))]
        self.rows = 0

    def pending(self) -> np.ndarray:
        """The next row (a view, to fill), not yet the log's (``count``)."""
        b, i = divmod(self.rows, self._block)
        if b == len(self._blocks):          # np.zeros: pages mapped as the rows are written
            self._blocks.append(np.zeros((self._block, self._width)))
        return self._blocks[b][i]

    def count(self) -> None:
        """The pending row is the log's."""
        self.rows += 1

    def next_row(self) -> np.ndarray:
        """The next row (a view, to fill), the log's."""
        row = self.pending()
        self.rows += 1
        return row

    def written(self) -> np.ndarray:
        """The rows written, in order (a view while they fit in one block, else a copy)."""
        if self.rows <= self._block:
            return self._blocks[0][:self.rows]
        full, rest = divmod(self.rows, self._block)
        return np.concatenate(self._blocks[:full] + [self._blocks[full][:rest]])

    def array(self) -> np.ndarray:
        """The rows written (a copy)."""
        return np.array(self.written())

    def last(self) -> Optional[np.ndarray]:
        """The newest row (None before the first)."""
        if not self.rows:
            return None
        b, i = divmod(self.rows - 1, self._block)
        return self._blocks[b][i]


class PacketCounter:
    """Counts the bad packets of one process and says each kind of error once, naming the
    channel (``say``: one line, stderr)."""

    def __init__(self, who: str, say):
        self.who, self.say = who, say
        self.count = 0
        self.kinds: Dict[str, int] = {}

    def drop(self, channel: str, error: BadPacket) -> None:
        self.count += 1
        key = f"{channel}: {error.kind}"
        if key not in self.kinds:
            self.say(f"{self.who}: dropped a bad packet on {channel} ({error}); the loop goes "
                     f"on with the last valid message, and further bad packets of this kind "
                     f"are counted (bad_packets)")
        self.kinds[key] = self.kinds.get(key, 0) + 1


def _decode(cls, data: bytes, arrays: Dict[str, str]):
    """``cls.decode(data)`` or BadPacket naming what is wrong; ``arrays``: array field ->
    its count field, checked to agree."""
    name = cls.__name__
    if len(data) < 8 or data[:8] != cls._get_packed_fingerprint():
        raise BadPacket(f"not an {name}", "its fingerprint is another type's, or none")
    try:
        msg = cls.decode(data)
    except Exception as e:  # noqa: BLE001 - struct.error, ValueError, ...: bad bytes
        raise BadPacket(f"a truncated or malformed {name}", " ".join(str(e).split())[:120]
                        ) from None
    for array, count in arrays.items():
        if len(getattr(msg, array)) != getattr(msg, count):
            raise BadPacket(f"an {name} whose arrays disagree with {count}")
    return msg


def _say_stderr(msg: str) -> None:
    import sys
    print(msg, file=sys.stderr, flush=True)


class RobotStopped(RuntimeError):
    """The controller stopped on its watchdog (zero torque was sent); one line says why."""


@dataclass(frozen=True)
class Driver:
    name: str
    status_channel: str
    command_channel: str
    status_period: float            # s


def drivers() -> Dict[str, Driver]:
    from pydrake.manipulation import kIiwaLcmStatusPeriod
    return {"panda": Driver("panda", "PANDA_STATUS", "PANDA_COMMAND", 0.001),
            "iiwa": Driver("iiwa", "IIWA_STATUS", "IIWA_COMMAND", float(kIiwaLcmStatusPeriod)),
            # libfranka through franky (apps/franka_io.py): no channels, 1 kHz torque mode.
            "franka": Driver("franka", "", "", 0.001)}


# --------------------------------------------------------------------------- messages
def _floats(x) -> List[float]:
    """A message's double array from a vector."""
    return np.asarray(x, dtype=float).tolist()


def encode_status(driver: str, utime: int, q, v, tau, tau_desired=None) -> bytes:
    """A status message; ``tau_desired``: the torque the robot was commanded after its
    driver over the last period (a Franka's tau_J_d; Panda: joint_torque_desired, IIWA:
    joint_torque_commanded), zeros when None (not reported)."""
    from drake import lcmt_iiwa_status, lcmt_panda_status
    n = len(q)
    desired = [0.0] * n if tau_desired is None else _floats(tau_desired)
    if driver == "panda":
        msg = lcmt_panda_status()
        msg.utime = msg.robot_utime = int(utime)
        msg.num_joints = n
        msg.joint_position = _floats(q)
        msg.joint_velocity = _floats(v)
        msg.joint_torque = _floats(tau)
        for name in ("joint_position_desired", "joint_velocity_desired",
                     "joint_acceleration_desired", "joint_torque_external"):
            setattr(msg, name, [0.0] * n)
        msg.joint_torque_desired = desired
        msg.control_mode = lcmt_panda_status.CONTROL_MODE_TORQUE
        msg.robot_mode = lcmt_panda_status.kMove
        msg.control_command_success_rate = 1.0
        return msg.encode()
    msg = lcmt_iiwa_status()
    msg.utime = int(utime)
    msg.num_joints = n
    msg.joint_position_measured = _floats(q)
    msg.joint_velocity_estimated = _floats(v)
    msg.joint_torque_measured = _floats(tau)
    for name in ("joint_position_commanded", "joint_position_ipo", "joint_torque_external"):
        setattr(msg, name, [0.0] * n)
    msg.joint_torque_commanded = desired
    return msg.encode()


_PANDA_STATUS_ARRAYS = ("joint_position", "joint_velocity", "joint_torque",
                        "joint_torque_desired")
_IIWA_STATUS_ARRAYS = ("joint_position_measured", "joint_velocity_estimated",
                       "joint_torque_measured", "joint_torque_commanded")


def decode_status(driver: str, data: bytes, n: int, desired: bool = False):
    """(utime, q, v) of a status message for an n-joint robot (with ``desired`` also the
    torque commanded after the driver, encode_status's ``tau_desired``); BadPacket when the
    bytes are not such a message, ProtocolError when it is one that does not fit the
    robot."""
    from drake import lcmt_iiwa_status, lcmt_panda_status
    if driver == "panda":
        msg = _decode(lcmt_panda_status, data, {a: "num_joints" for a in _PANDA_STATUS_ARRAYS})
        if msg.num_joints != n:
            raise ProtocolError(f"lcmt_panda_status.num_joints: expected {n}, got "
                                f"{msg.num_joints}")
        if msg.control_mode != lcmt_panda_status.CONTROL_MODE_TORQUE:
            raise ProtocolError(f"lcmt_panda_status.control_mode: expected torque mode "
                                f"({lcmt_panda_status.CONTROL_MODE_TORQUE}), got "
                                f"{msg.control_mode}")
        out = msg.utime, np.array(msg.joint_position), np.array(msg.joint_velocity)
        return out + (np.array(msg.joint_torque_desired),) if desired else out
    msg = _decode(lcmt_iiwa_status, data, {a: "num_joints" for a in _IIWA_STATUS_ARRAYS})
    if msg.num_joints != n:
        raise ProtocolError(f"lcmt_iiwa_status.num_joints: expected {n}, got {msg.num_joints}")
    out = (msg.utime, np.array(msg.joint_position_measured),
           np.array(msg.joint_velocity_estimated))
    return out + (np.array(msg.joint_torque_commanded),) if desired else out


def encode_command(driver: str, utime: int, tau, q=None) -> bytes:
    """A torque command (Panda: torque mode; IIWA: torque-only, no positions), the bytes
    ``lcmt_*_command.encode()`` gives, packed in one struct call (on the control's critical
    path: ~5x cheaper than the generated encoder)."""
    n = len(tau)
    packer = _COMMAND_STRUCTS.get((driver, n))
    if packer is None:
        from drake import lcmt_iiwa_command, lcmt_panda_command, lcmt_panda_status
        if driver == "panda":     # fingerprint, utime, 0 positions, 0 velocities, n torques, mode
            packer = (struct.Struct(f">8sqiii{n}db").pack,
                      lcmt_panda_command._get_packed_fingerprint(), (0, 0, n),
                      (lcmt_panda_status.CONTROL_MODE_TORQUE,))
        else:                     # fingerprint, utime, 0 positions, n torques
            packer = (struct.Struct(f">8sqii{n}d").pack,
                      lcmt_iiwa_command._get_packed_fingerprint(), (0, n), ())
        _COMMAND_STRUCTS[(driver, n)] = packer
    pack, head, counts, tail = packer
    return pack(head, int(utime), *counts, *_floats(tau), *tail)


_COMMAND_STRUCTS: Dict[tuple, tuple] = {}


def decode_command(driver: str, data: bytes, n: int):
    """(utime, tau) of a torque command for an n-joint robot; BadPacket when the bytes are
    not such a message, ProtocolError when it is one that does not fit the robot."""
    from drake import lcmt_iiwa_command, lcmt_panda_command, lcmt_panda_status
    if driver == "panda":
        msg = _decode(lcmt_panda_command, data, {"joint_position": "num_joint_position",
                                                 "joint_velocity": "num_joint_velocity",
                                                 "joint_torque": "num_joint_torque"})
        if msg.control_mode_expected != lcmt_panda_status.CONTROL_MODE_TORQUE:
            raise ProtocolError(f"lcmt_panda_command.control_mode_expected: expected torque "
                                f"mode, got {msg.control_mode_expected}")
        if msg.num_joint_torque != n:
            raise ProtocolError(f"lcmt_panda_command.num_joint_torque: expected {n}, got "
                                f"{msg.num_joint_torque}")
        return msg.utime, np.array(msg.joint_torque)
    msg = _decode(lcmt_iiwa_command, data, {"joint_position": "num_joints",
                                            "joint_torque": "num_torques"})
    if msg.num_torques != n:
        raise ProtocolError(f"lcmt_iiwa_command.num_torques: expected {n}, got "
                            f"{msg.num_torques}")
    return msg.utime, np.array(msg.joint_torque)


def check_period(s, driver: Driver) -> None:
    if abs(s.controller.period - driver.status_period) > 1e-12:
        raise ProtocolError(f"controller.period: the {driver.name} driver runs at "
                            f"{driver.status_period * 1e3:g} ms, the scenario at "
                            f"{s.controller.period * 1e3:g} ms")


# --------------------------------------------------------------------------- the station
@dataclass
class StationLog:
    t: List[float] = field(default_factory=list)
    q: List[np.ndarray] = field(default_factory=list)
    v: List[np.ndarray] = field(default_factory=list)
    tau: List[np.ndarray] = field(default_factory=list)
    mode: List[int] = field(default_factory=list)       # 0 command, 1 hold, 2 damp


class RobotStation:
    """The scenario's plant as a robot behind a driver's messages (module docstring)."""

    HOLD, DAMP = 1, 2
    #: Lockstep: the status is published again when no command came within this [s] (a
    #: DrakeLcm subscription keeps only the newest message between two handle calls, so a
    #: status or command can be displaced by another packet on its channel).
    RESEND = 0.020
    #: Real time: a step this many periods late re-bases the schedule (robot time pauses).
    SLIP = 1.0

    def __init__(self, s, driver: str, lcm, hold: float = 0.010,
                 status_channel: Optional[str] = None,
                 command_channel: Optional[str] = None, say=print, warn=_say_stderr,
                 gap: str = "command"):
        """``gap``: what the robot's driver (robot.driver's filter, rate limit, delay) does
        while it holds: "command", it keeps filtering the last command it got (a driver on
        the robot); "torque", it holds the filtered torque (libfranka filters on the client,
        once per callback, so over a gap its filter does not step)."""
        if gap not in ("command", "torque"):
            raise ValueError(f"gap must be 'command' or 'torque', not {gap!r}")
        self.gap = gap
        from pydrake.systems.analysis import Simulator

        from drake_imp.sim.diagram import build_plant_side
        from drake_imp.sim.simulate import MAX_JOINT_SPEED
        self.max_speed = MAX_JOINT_SPEED       # imported here: not in the first period
        self.s, self.driver = s, drivers()[driver]
        self.lcm, self.hold, self.say = lcm, float(hold), say
        self.status_channel = status_channel or self.driver.status_channel
        self.command_channel = command_channel or self.driver.command_channel
        check_period(s, self.driver)
        self.T = s.controller.period
        side = build_plant_side(s)
        self.plant, self.n = side.plant, side.n
        self.simulator = Simulator(side.diagram)
        self.context = self.simulator.get_mutable_context()
        self.plant_context = self.plant.GetMyMutableContextFromRoot(self.context)
        self.plant.SetPositions(self.plant_context, np.asarray(s.robot.initial_positions))
        if s.robot.initial_velocities is not None:
            self.plant.SetVelocities(self.plant_context, np.asarray(s.robot.initial_velocities))
        self._input = side.diagram.get_input_port(0)
        self._input.FixValue(self.context, np.zeros(self.n))
        self._driver = side.diagram.GetSubsystemByName("driver_torque") if \
            side.diagram.HasSubsystemNamed("driver_torque") else None
        self._measured = side.diagram.GetOutputPort("measured_state")
        self._applied = side.diagram.GetOutputPort("applied_torque")
        # robot.driver.reflexes: the robot's own checks (sim/systems/reflexes.py).
        self._reflex = side.diagram.GetOutputPort("reflex") if \
            side.diagram.HasOutputPort("reflex") else None
        self.reflex: Optional[dict] = None
        self.simulator.Initialize()
        # The communication reflex's joint damping [N m s/rad], D = k diag(A(q0)), as the
        # brakes after a reflex (sim/systems/reflexes.py).
        self.damping = brake_damping(self.plant.CalcMassMatrix(self.plant_context), self.T)
        self.commands: List[tuple] = []          # (utime, tau) received, oldest first
        self.last_command: Optional[np.ndarray] = None
        self.last_command_time = 0.0             # robot time of the last command's tick
        self.applied = np.zeros(self.n)
        self.acted = np.zeros(self.n)        # the torque that acted over the last step
        self.mode = 0
        self.steps = 0
        self.slips, self.slipped = 0, 0.0        # station stalls: count, wall time [s]
        self.log = StationLog()
        self.error: Optional[str] = None
        self.bad = PacketCounter("station", warn)
        lcm.Subscribe(self.command_channel, self._on_command)

    @property
    def time(self) -> float:
        return self.context.get_time()

    def state(self):
        x = self.plant.GetPositionsAndVelocities(self.plant_context)
        return x[:self.n].copy(), x[self.n:].copy()

    def _on_command(self, data: bytes) -> None:
        try:
            self.commands.append(decode_command(self.driver.name, data, self.n))
        except BadPacket as e:
            self.bad.drop(self.command_channel, e)
        except ProtocolError as e:
            self.error = str(e)

    def publish_status(self) -> None:
        """What the robot's driver reports: its measured q and estimated v (the true state
        without sensors), the torque that acts, and the torque that acted over the last
        period after the driver (as a Franka's tau_J_d; zeros before the first step)."""
        m = self._measured.Eval(self.context)
        self.lcm.Publish(self.status_channel, encode_status(
            self.driver.name, int(round(self.time * 1e6)), m[:self.n], m[self.n:],
            self._applied.Eval(self.context), self.acted))

    def step(self) -> None:
        """Apply the newest command (or the watchdog's torque) over one period. Raises
        RobotStopped when the simulated robot has blown up (as ``run`` calls divergence)."""
        q, v = self.state()
        if not (np.isfinite(q).all() and np.isfinite(v).all()) or \
                np.abs(v).max() > self.max_speed:
            raise RobotStopped(f"the simulated robot diverged at t = {self.time:.3f} s "
                               f"(max |q'| = {np.nanmax(np.abs(v)):.3g} rad/s)")
        if self.commands:
            _, tau = self.commands[-1]
            self.commands.clear()
            self.last_command, self.last_command_time = tau, self.time
            mode = 0
        elif self.last_command is not None and \
                self.time - self.last_command_time <= self.hold + 1e-12:
            tau, mode = self.last_command, self.HOLD
            if self.gap == "torque" and self._driver is not None:      # the filtered torque
                tau = self._driver.GetMyContextFromRoot(self.context).get_discrete_state(
                    0).get_value()[:self.n].copy()
        else:
            tau, mode = -self.damping * v, self.DAMP
        if mode != self.mode and mode == self.DAMP and self.last_command is not None:
            self.say(f"station: no command for {(self.time - self.last_command_time) * 1e3:.0f}"
                     f" ms: zero torque plus joint damping")
        self.mode = mode
        self.applied = np.asarray(tau, dtype=float)
        self._input.FixValue(self.context, self.applied)
        self.acted = np.array(self._applied.Eval(self.context))    # over this step
        self.log.t.append(self.time)
        self.log.q.append(q)
        self.log.v.append(v)
        self.log.tau.append(self.applied.copy())
        self.log.mode.append(mode)
        self.steps += 1
        self.simulator.AdvanceTo(self.steps * self.T)     # on the period grid, no drift
        if self._reflex is not None and self.reflex is None:
            state = self._reflex.Eval(self.context)
            if state[0] > 0.5:
                from drake_imp.control.controller import joint_name
                from drake_imp.results.reflexes import reflex_line, reflex_report
                self.reflex = reflex_report(np.asarray(state)[None, :], [
                    joint_name(self.plant, i) for i in range(self.n)], self.T)
                self.say(f"station: {reflex_line(self.reflex)}")

    def run(self, duration: float, lockstep: bool = False, timeout: float = 1.0) -> None:
        """Until robot time ``duration``. Lockstep: wait (up to ``timeout`` s of wall time)
        for a command before each step; real time: one step per period of wall time."""
        with _no_gc():
            self._run(duration, lockstep, timeout)

    def _run(self, duration: float, lockstep: bool, timeout: float) -> None:
        steps = int(round(duration / self.T))
        # At rest (brakes on) until a controller answers: the first status again every
        # 20 ms, for up to 30 s; robot time starts with the first command.
        deadline = time.perf_counter() + max(timeout, 30.0)
        while not self.commands and self.error is None and time.perf_counter() < deadline:
            self.publish_status()
            self.lcm.HandleSubscriptions(20)
        start = time.perf_counter()
        for k in range(steps):
            if lockstep:            # the command that answers this step's status
                now = int(round(self.time * 1e6))
                begin = time.perf_counter()
                deadline, resend = begin + timeout, begin + self.RESEND
                while self.error is None and time.perf_counter() < deadline:
                    self.commands = [c for c in self.commands if c[0] >= now]
                    if self.commands:
                        break
                    if time.perf_counter() >= resend:    # a datagram lost: ask again
                        self.publish_status()
                        resend = time.perf_counter() + self.RESEND
                    self.lcm.HandleSubscriptions(5)
            else:                   # commands as they come, until this period's deadline
                deadline = start + k * self.T
                behind = time.perf_counter() - deadline
                if behind > self.SLIP * self.T:
                    # The station itself stalled (a real robot's clock does not): robot time
                    # pauses instead of catching up in a burst of steps that no command
                    # could answer in time (held, then damped, commands).
                    start += behind
                    deadline += behind
                    self.slips += 1
                    self.slipped += behind
                while True:
                    left = deadline - time.perf_counter()
                    if left <= 0:
                        break
                    self.lcm.HandleSubscriptions(max(0, int(left * 1e3)))
                    if left < 1e-3:
                        time.sleep(max(0.0, deadline - time.perf_counter()))
                self.lcm.HandleSubscriptions(0)
            if self.error is not None:
                raise ProtocolError(self.error)
            self.step()
            self.publish_status()

    def result(self):
        from drake_imp.results.result import Result
        log = self.log
        return Result(case="station", t=np.array(log.t),
                      signals={"q": np.array(log.q), "v": np.array(log.v),
                               "tau": np.array(log.tau),
                               "station_mode": np.array(log.mode, dtype=float)[:, None]},
                      meta={"n": self.n, "driver": self.driver.name,
                            "bad_packets": self.bad.count, "reflex": self.reflex})


@dataclass(frozen=True)
class LateAnswers:
    """Answers handed to the robot late on purpose (tests, benchmarks: what a loaded machine
    does): each answer ``delay`` [s] after its state arrived (FrankaControl; in the station's
    lockstep loop, lockstep_in_process, a late answer reaches the robot after its cycle: the
    robot holds its torque for that cycle and applies the late command from the next), in
    stretches (``every`` > 0:
    for ``stretch`` s of every ``every`` s of robot time, from ``every`` on) or at random
    (``fraction`` of the cycles, drawn from ``seed``)."""
    delay: float
    stretch: float = 0.0
    every: float = 0.0
    fraction: float = 0.0
    seed: int = 0

    SPEC = re.compile(r"^(?P<ms>[0-9.]+)(?::(?P<stretch>[0-9.]+)/(?P<every>[0-9.]+)|"
                      r"@(?P<fraction>[0-9.]+))$")

    @classmethod
    def parse(cls, spec: str) -> "LateAnswers":
        """``MS:STRETCH/EVERY`` (stretches: ``1.2:0.2/2``) or ``MS@FRACTION`` (scattered:
        ``1.5@0.05``), MS in milliseconds, STRETCH and EVERY in seconds."""
        m = cls.SPEC.match(spec.strip())
        if m is None:
            raise ValueError(f"--late {spec!r}: expected MS:STRETCH/EVERY (e.g. 1.2:0.2/2) or "
                             f"MS@FRACTION (e.g. 1.5@0.05)")
        try:
            delay = float(m["ms"]) * 1e-3
            if m["fraction"] is not None:
                late = cls(delay, fraction=float(m["fraction"]))
            else:
                late = cls(delay, stretch=float(m["stretch"]), every=float(m["every"]))
        except ValueError:
            raise ValueError(f"--late {spec!r}: not a number") from None
        if not (0.0 < late.delay <= 0.1 and 0.0 <= late.fraction <= 1.0
                and 0.0 <= late.stretch <= late.every):
            raise ValueError(f"--late {spec!r}: needs 0 < MS <= 100, 0 <= FRACTION <= 1 and "
                             f"STRETCH <= EVERY")
        return late

    def late_at(self, t: float, rng: np.random.Generator) -> bool:
        """Whether the answer to the state at robot time ``t`` [s] is late."""
        if self.every > 0.0:            # in whole microseconds (robot time's resolution)
            us, every = round(t * 1e6), round(self.every * 1e6)
            return us >= every and us % every < round(self.stretch * 1e6)
        return bool(rng.random() < self.fraction)



# --------------------------------------------------------------------------- the control
class RobotControl:
    """The scenario's controller against a robot behind a driver's messages."""

    MISSED_LIMIT = 3
    #: A gap of this many periods or more between two answered statuses re-seats the ISMC
    #: (s = 0 at the new state): over a gap the controller integrates a stale state while
    #: the robot holds its last torque. 10 periods: the station's hold before it damps.
    #: Measured in the station's loop (fr3_circle, proposed, the robot holding its last
    #: torque): stalls of 25, 16, 10, 6 and 3 ms (a lost franky-sim run's) lose it, 8.1 mm,
    #: and re-seated after the first three it holds 0.29 mm (0.076 mm with the driver replica
    #: held over the gap, hold_driver_model); shorter gaps are left as they
    #: were (a re-seat at every gap of 3 or more moved a real-time run's start 1.4 mm from
    #: run's; at each single miss, 106 of them in 5 s, 0.064 mm instead of 0.033).
    RESEAT_GAP = 10
    #: What the robot's driver did over a gap, which the controller's driver replica is
    #: stepped on (hold_driver_model) instead of the commands computed over the gap and
    #: never sent: "command", it filtered the last command it got, held (a driver on the
    #: robot: the station's); "torque", it held the filtered torque (libfranka filters on
    #: the client, once per callback: FrankaControl); "computed", the commands never sent
    #: (the old behaviour, only to measure what the hold does).
    GAP_DRIVER = "command"
    #: Whether the transport reports the torque the robot was commanded after its driver
    #: (controller.driver_model.measured): the LCM statuses carry it in
    #: joint_torque_desired (Panda) / joint_torque_commanded (IIWA), which RobotStation fills
    #: with the torque that acted over the last period (a driver that leaves them zero
    #: reports none: said once, the replica alone predicts it).
    REPORTS_TORQUE = True

    @jit.one_line()                         # the controller's and the loop's compiles
    def __init__(self, s, driver: str, lcm, max_start_error: float = 0.1,
                 status_channel: Optional[str] = None,
                 command_channel: Optional[str] = None, warn=_say_stderr,
                 stop_on_collision: bool = False, implementation: Optional[str] = None,
                 simulator: bool = False):
        """``simulator``: tick the fused form through a Simulator of the controller's
        diagram even where it can be called directly (FusedLoop): to compare the two."""
        from pydrake.systems.analysis import Simulator
        from pydrake.systems.framework import DiagramBuilder

        from drake_imp.sim.parts import make_controller, make_gain_source, make_reference
        self.s, self.driver, self.lcm = s, drivers()[driver], lcm
        self.status_channel = status_channel or self.driver.status_channel
        self.command_channel = command_channel or self.driver.command_channel
        check_period(s, self.driver)
        self.T = s.controller.period
        self.max_start_error = float(max_start_error)
        from pydrake.systems.primitives import Adder, ConstantVectorSource
        b = DiagramBuilder()
        from drake_imp.control.fused import choose_implementation
        # The fused form by default: one Python callback per tick (the scenario's
        # controller.implementation or ``implementation`` choose otherwise).
        self.implementation = choose_implementation(s.controller, implementation, "fused")
        self.controller = b.AddSystem(make_controller(s, self.implementation))
        dm = s.controller.driver_model
        if dm is not None and dm.measured:
            if not self.REPORTS_TORQUE:
                warn(f"controller.driver_model.measured: the {driver} driver's status reports "
                     "no torque the robot was commanded; the replica alone predicts it")
            elif not self.controller.measured_driver_model():
                warn("controller.driver_model.measured: tau_J_d fits franky's form with one "
                     "cycle of delay (rate_limiter: franky, command_delay: 1, no measurement "
                     "delay); the replica alone predicts the torque here")
        m = self.controller.m
        self.anchor = bool(s.reference.anchor)
        reference = b.AddSystem(make_reference(s))
        #: The reference's own system (its value at t without a Simulator where it has one).
        self.reference_source = reference
        #: The anchor's offset added to the reference (3m), set at the first status.
        self.reference_offset = np.zeros(3 * self.controller.m)
        if self.anchor:         # x_d + [offset; 0; 0], the offset set at the first status
            self._offset = b.AddSystem(ConstantVectorSource(np.zeros(3 * m)))
            shifted = b.AddSystem(Adder(2, 3 * m))
            b.Connect(reference.get_output_port(), shifted.get_input_port(0))
            b.Connect(self._offset.get_output_port(), shifted.get_input_port(1))
            reference = shifted
        b.Connect(reference.get_output_port(), self.controller.GetInputPort("reference"))
        gains = make_gain_source(s)             # a variable impedance's schedule
        if gains is not None:
            b.AddSystem(gains)
            b.Connect(gains.get_output_port(), self.controller.GetInputPort("impedance_gains"))
        b.ExportInput(self.controller.GetInputPort("estimated_state"), "estimated_state")
        names = ("generalized_force", "task_state", "disturbance_estimate", "sliding_variable",
                 "collision_state", "collision_residual")
        if self.controller.HasOutputPort("limit_hold"):     # the joint-limit guard's hold
            names += ("limit_hold",)
        if self.controller.HasInputPort("ft_wrench"):       # the driver's messages carry none
            b.ExportInput(self.controller.GetInputPort("ft_wrench"), "ft_wrench")
        from drake_imp.sim.diagram import add_command_fault
        for name in names[1:]:
            b.ExportOutput(self.controller.GetOutputPort(name), name)
        # What is sent: the controller's torque, plus the scenario's planted command_fault.
        b.ExportOutput(add_command_fault(b, self.controller.GetOutputPort(names[0]), s,
                                         self.controller.n), names[0])
        b.ExportOutput(reference.get_output_port(), "reference")
        self.diagram = b.Build()
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self._state_in = self.diagram.GetInputPort("estimated_state")
        if self.diagram.HasInputPort("ft_wrench"):
            self.diagram.GetInputPort("ft_wrench").FixValue(self.context, np.zeros(6))
            warn("control: the driver's messages carry no F/T wrench; the collision monitor "
                 "subtracts none")
        self.warn = warn
        self.stop_on_collision = bool(stop_on_collision)
        self.collisions: List[dict] = []           # each detection: t, joints, reaction
        self._detections = 0
        self._out = {name: self.diagram.GetOutputPort(name) for name in names + ("reference",)}
        self.n, self.m = self.controller.n, self.controller.m
        #: How the controller ticks: "direct" (the fused form called on arrays, FusedLoop:
        #: no Simulator step, no port Eval), else "simulator" (the diagram in a Simulator:
        #: the blocks, or a case with a command fault or a gain source in the loop).
        direct = self.implementation == "fused" and not simulator and gains is None and \
            not s.command_fault
        self.ticks = _DirectTicks(self) if direct else _SimulatorTicks(self)
        from drake_imp.control.controller import joint_name
        self.joint_names = [joint_name(self.controller.model_plant, i) for i in range(self.n)]
        from drake_imp.sim.robot import load_model_info
        from drake_imp.sim.schema import robot_description
        self.velocity_limits = np.array(load_model_info(robot_description(s.robot)
                                                        ).robot.velocity_limits, dtype=float)
        self.statuses: List[tuple] = []
        self.error: Optional[str] = None
        self.bad = PacketCounter("control", warn)
        self._last_command: Optional[bytes] = None      # re-sent on a repeated status
        self._last_tau: Optional[np.ndarray] = None     # the command the robot holds over
        #                                                 a gap (the one the replica took)
        n, m = self.n, self.m
        #: The log: one row per tick, [t, q, v, tau, x, x_d, d_hat, s, collision, latency,
        #: missed] (one concatenation a tick; split by result()).
        self.log_layout = {k: w for k, w in (("t", 1), ("q", n), ("v", n), ("tau", n),
                                              ("x", m), ("xd", m), ("d_hat", m), ("s", m),
                                              ("collision", 1), ("latency", 1),
                                              ("missed", 1))}
        if "limit_hold" in self._out:       # the hold's joints and yield (metrics: limit_hold)
            self.log_layout.update({"held": n, "yielded": m, "yields": 1})
        self.log = TickLog(sum(self.log_layout.values()))
        ends = np.cumsum(list(self.log_layout.values()))
        #: {column: slice} of a log row
        self.log_at = {key: slice(int(e - w), int(e))
                       for (key, w), e in zip(self.log_layout.items(), ends)}
        self._columns = tuple(self.log_at[k].start for k in ("collision", "latency", "missed"))
        self._monitored = s.controller.collision is not None    # collision_state is zeros
        #: The ticks after a gap (statuses missed) at which the ISMC was re-seated (s = 0).
        self.reseats = 0
        self.k = 0
        self.t0: Optional[int] = None
        #: controller.driver_model.measured over LCM: the statuses' torque after the driver
        self._measured_lcm = lcm is not None and self.controller.measured_driver_model()
        self._reported = None                       # (utime, torque) of the newest status
        self.ticks.prepare()
        if lcm is not None:         # None: another transport calls handle() and sends
            lcm.Subscribe(self.status_channel, self._on_status)

    def _on_status(self, data: bytes) -> None:
        received = time.perf_counter()
        try:
            status = decode_status(self.driver.name, data, self.n, desired=self._measured_lcm)
            if self._measured_lcm:          # the torque the robot reports, by its utime
                self._reported = (status[0], status[3])
                status = status[:3]
            self.statuses.append((received, status))
        except BadPacket as e:
            self.bad.drop(self.status_channel, e)
        except ProtocolError as e:
            self.error = str(e)

    def last_sent(self) -> np.ndarray:
        """The last command sent to the robot [N m]."""
        return self._last_tau

    def send(self, utime: int, tau) -> None:
        self._last_command = encode_command(self.driver.name, utime, tau)
        self.lcm.Publish(self.command_channel, self._last_command)

    def stop(self, utime: int, why: str):
        self.send(utime, np.zeros(self.n))
        raise RobotStopped(why)

    def handle(self, received: float, utime: int, q, v, missed: int = 0,
               measured=None) -> None:
        """One status (``missed``: the periods skipped before it): check it, compute and
        publish the command, log. ``measured``: the torque the robot reports it was
        commanded after its driver (a Franka's tau_J_d), for controller.driver_model.measured
        (RobustImpedanceController.sync_driver_model)."""
        if self.t0 is None:
            self.t0 = utime
            if self.anchor:
                self._anchor(q, v)
            error = np.abs(q - np.asarray(self.s.robot.initial_positions)).max()
            if error > self.max_start_error and not self.anchor:
                self.send(utime, np.zeros(self.n))
                raise ProtocolError(f"joint_position: the robot is {error:.3g} rad from the "
                                    f"scenario's initial positions (limit "
                                    f"{self.max_start_error:g} rad, --max-start-error)")
        # Robot time on the controller's period grid (utime is in microseconds).
        tick = round((utime - self.t0) * 1e-6 / self.T)
        t = tick * self.T
        state = np.concatenate((q, v))
        bad = st.status_check(state, self.velocity_limits)
        if bad == -2:
            self.stop(utime, f"non-finite state at t = {t:.3f} s: zero torque sent")
        if bad >= 0:
            j = bad
            self.stop(utime, f"joint {j} at {v[j]:.3g} rad/s exceeds its URDF velocity limit "
                      f"{self.velocity_limits[j]:g} at t = {t:.3f} s: zero torque sent")
        # Periods since the last answered status (after it the controller stands one period
        # on, at its next tick): more than 1 after a missed status.
        ticks = self.ticks
        periods = round((t - ticks.now()) / self.T) + 1 if self.k > 0 else 1
        if periods > 1:                                     # catch up after a missed status:
            before = ticks.driver_snapshot()
            ticks.advance_to(t)
            if before is not None and self.GAP_DRIVER != "computed" and \
                    self._last_tau is not None:                     # what the driver did
                ticks.hold_driver(before, self._last_tau if self.GAP_DRIVER == "command"
                                  else None, periods - 1)
        if measured is None and self._reported is not None and self._reported[0] == utime:
            measured = self._reported[1]
            if self.k >= 10 and not measured.any():     # a driver that does not fill it
                #                                         (zero is right in the first cycles)
                self._measured_lcm, measured = False, None
                self.warn(f"control: the {self.driver.name} status's torque after the driver "
                          f"is zero: it reports none; the replica alone predicts it")
        if measured is not None and periods == 1 and self.k > 0 and \
                self._last_tau is not None:         # the replica from what the robot did
            ticks.sync_driver(measured, self.last_sent())
        ticks.set_state(t, state)
        if self.k == 0:
            ticks.initialize()                              # the ISMC seats s(0) = 0
        elif periods >= self.RESEAT_GAP and ticks.reseat():
            self.reseats += 1               # and again after a gap: s = 0 at this state
        row = self.log.pending()
        tau = ticks.command(row)      # the direct form logs t, the state and the tick in row
        if tau is None:
            self.stop(utime, f"non-finite torque at t = {t:.3f} s: zero torque sent")
        collision = ticks.output("collision_state") if self._monitored else None
        if collision is not None and collision[1] > self._detections:
            self._on_collision(utime, t, collision)
        self.send(utime, tau)
        self._last_tau = np.array(tau)      # here, not in send: a transport overrides send
        latency = time.perf_counter() - received
        self.log.count()
        if not ticks.LOGS_IN_TICK:
            at = self.log_at
            row[0] = t
            row[at["q"].start:at["v"].stop] = state
            ticks.log_outputs(row, at)          # tau, x, x_d, d_hat, s (and the hold)
        c_collision, c_latency, c_missed = self._columns
        row[c_collision] = 0.0 if collision is None else collision[0]
        row[c_latency] = latency
        row[c_missed] = missed
        self.k += 1
        # The DOB / ISMC update of this tick (it needs this status only), done now, in the
        # idle time before the next status, instead of on its critical path.
        ticks.advance_to((tick + 1) * self.T)

    def driver_replica_state(self) -> Optional[np.ndarray]:
        """The controller's driver replica state now [N m] (None without driver_model)."""
        before = self.ticks.driver_snapshot()
        if before is None:
            return None
        return before["driver_model"][0] if isinstance(before, dict) else before[1]

    def sync_driver_model(self, measured, sent) -> None:
        """RobustImpedanceController.sync_driver_model on this loop's controller state."""
        self.ticks.sync_driver(measured, sent)

    def _on_collision(self, utime: int, t: float, collision) -> None:
        """A new detection: one line, logged; with stop_on_collision a watchdog stop."""
        from drake_imp.control.controller import joint_name
        from drake_imp.results.metrics import isolate
        self._detections = int(collision[1])
        cc = self.s.controller.collision
        e = self.ticks.output("collision_residual")
        joints = [joint_name(self.controller.model_plant, i) for i in isolate(
            e, np.broadcast_to(np.asarray(cc.thresholds, dtype=float), (self.n,)))]
        self.collisions.append({"t": t, "joints": joints, "reaction": cc.reaction,
                                "residual": [float(v) for v in e]})
        if self.stop_on_collision:
            self.stop(utime, f"collision at t = {t:.3f} s on joints {', '.join(joints)} "
                      f"(--stop-on-collision): zero torque sent")
        self.warn(f"control: collision at t = {t:.3f} s on joints {', '.join(joints)}; "
                  f"reaction {cc.reaction}")

    def _anchor(self, q, v) -> None:
        """Shift the position reference so that x_d(0) is the hand's position at the first
        status (rotation axes keep the scenario's reference)."""
        x, xd = self.ticks.first_task_position(np.concatenate([q, v]))
        offset = np.zeros(3 * self.m)
        for i, axis in enumerate(self.s.controller.task_axes):
            if axis in ("x", "y", "z"):
                offset[i] = x[i] - xd[i]
        self._offset.get_mutable_source_value(
            self._offset.GetMyMutableContextFromRoot(self.context)).SetFromVector(offset)
        self.reference_offset = offset

    def run(self, duration: Optional[float] = None, first_timeout: float = 30.0,
            lockstep: bool = False) -> None:
        """Serve statuses until robot time ``duration`` (None: until stopped). Raises
        RobotStopped (watchdog) or ProtocolError (a wrong message). ``lockstep``: the robot
        steps only on commands (a station with --lockstep), so a status counts as missed
        after 1 s of wall time instead of 2 periods."""
        with _no_gc():
            self._run(duration, first_timeout, lockstep)

    def _run(self, duration, first_timeout, lockstep) -> None:
        missed, last_utime = 0, None
        wait = 1.0 if lockstep else 2 * self.T
        while True:
            timeout = first_timeout if self.t0 is None else wait
            deadline = time.perf_counter() + timeout
            while not self.statuses and self.error is None and time.perf_counter() < deadline:
                self.lcm.HandleSubscriptions(max(1, int(math.ceil(
                    (deadline - time.perf_counter()) * 1e3))) if self.t0 is None else 1)
            if self.error is not None:
                if last_utime is not None:
                    self.send(last_utime, np.zeros(self.n))
                raise ProtocolError(self.error)
            if not self.statuses:
                if self.t0 is None:
                    raise RobotStopped(f"no status on {self.status_channel} within "
                                       f"{first_timeout:g} s")
                missed += 1
                if missed >= self.MISSED_LIMIT:
                    self.stop(last_utime, f"{missed} periods without a status on "
                              f"{self.status_channel} (the robot is gone?): zero torque sent")
                continue
            received, (utime, q, v) = self.statuses.pop(0)
            if self.statuses and not lockstep:      # behind: the newest counts
                received, (utime, q, v) = self.statuses.pop()
                self.statuses.clear()
            if last_utime is not None and utime <= last_utime:
                if utime == last_utime and self._last_command is not None:
                    self.lcm.Publish(self.command_channel, self._last_command)  # was lost
                continue                            # a repeat of a status already answered
            # Periods whose status never came (robot time is on the period grid).
            skipped = 0 if last_utime is None else \
                max(0, round((utime - last_utime) * 1e-6 / self.T) - 1)
            missed = 0
            last_utime = utime
            self.handle(received, utime, q, v, missed=skipped)
            if duration is not None and (utime - self.t0) * 1e-6 >= duration - 1e-9:
                return

    def result(self):
        from drake_imp.results.result import Result
        log = self.log.written()
        signals = {key: log[:, sl].copy() for key, sl in self.log_at.items()}     # copies
        t = signals.pop("t")[:, 0]
        return Result(case="control", t=t, signals=signals,
                      meta={"n": self.n, "m": self.m, "driver": self.driver.name,
                            "period": self.s.controller.period,
                            "task_axes": list(self.s.controller.task_axes),
                            "bad_packets": self.bad.count, "collisions": self.collisions,
                            "implementation": self.implementation,
                            "ismc_reseats": self.reseats, "joint_names": self.joint_names})


#: The log's columns that are the tick's outputs, and their ports (the column's width of
#: the port's first entries: x and x_d of the task state and the reference).
LOGGED_OUTPUTS = (("tau", "generalized_force"), ("x", "task_state"), ("xd", "reference"),
                  ("d_hat", "disturbance_estimate"), ("s", "sliding_variable"),
                  ("held", "limit_hold"))


def logged_outputs(at: Dict[str, slice]):
    """[(row positions, port, positions in the port's value)] of LOGGED_OUTPUTS in a log row
    of columns ``at`` (the hold's port fills its three columns, held, yielded and yields)."""
    parts = []
    for column, port in LOGGED_OUTPUTS:
        if column in at:
            stop = at["yields"].stop if column == "held" else at[column].stop
            row = np.arange(at[column].start, stop)
            parts.append((row, port, row - row[0]))
    return parts


def rehearse_checks(control: RobotControl) -> None:
    """The status and command checks' compiled stages called once (loaded before the first
    status, _DirectTicks._rehearse)."""
    st.status_check(np.zeros(2 * control.n), control.velocity_limits)
    st.all_finite(np.zeros(control.n))


class _SimulatorTicks:
    """RobotControl's controller in a Simulator of its diagram (the block form, or a fused
    case with systems around it): the state a fixed input, each tick port Evals, each
    update an AdvanceTo."""

    #: Whether ``command`` writes the log row (else log_outputs does).
    LOGS_IN_TICK = False

    def __init__(self, control: RobotControl):
        self.c, self.ctl = control, control.controller
        self.sim, self.ctx = control.simulator, control.context
        self._fixed = None

    def now(self) -> float:
        return self.ctx.get_time()

    def advance_to(self, t: float) -> None:
        self.sim.AdvanceTo(t)

    def set_state(self, t: float, state: np.ndarray) -> None:
        if self._fixed is None:
            self._fixed = self.c._state_in.FixValue(self.ctx, state)
        else:           # in place (GetMutableData notifies the dependents): no new value
            self._fixed.GetMutableData().get_mutable_value().SetFromVector(state)

    def prepare(self) -> None:
        """Before the first status, every compiled stage the loop calls loaded
        (``_rehearse``; _DirectTicks._rehearse says why), or compiled and said."""
        jit.warm_up(self._rehearse)

    def _rehearse(self) -> None:
        """The status checks, and one tick and update of the diagram in a Simulator and a
        context of their own (the blocks' stages: 32 ms of loads at the first status of
        fr3_circle proposed before), the driver replica held and synced there."""
        from pydrake.systems.analysis import Simulator
        c, ctl = self.c, self.ctl
        rehearse_checks(c)
        sim = Simulator(c.diagram)
        ctx = sim.get_mutable_context()
        c._state_in.FixValue(ctx, np.concatenate((
            np.asarray(c.s.robot.initial_positions, dtype=float), np.zeros(c.n))))
        if c.diagram.HasInputPort("ft_wrench"):
            c.diagram.GetInputPort("ft_wrench").FixValue(ctx, np.zeros(6))
        sim.Initialize()
        for port in c._out.values():
            port.Eval(ctx)
        sim.AdvanceTo(2 * c.T)
        if ctl.config.driver_model is not None:
            for command in (None, np.zeros(c.n)):
                ctl.hold_driver_model(ctx, ctl.driver_model_snapshot(ctx), command, 2)
            if ctl.measured_driver_model():
                ctl.sync_driver_model(ctx, np.zeros(c.n), np.zeros(c.n))

    def initialize(self) -> None:
        self.sim.Initialize()

    def reseat(self) -> bool:
        return self.ctl.reseat_sliding_surface(self.ctx)

    def output(self, name: str) -> np.ndarray:
        return self.c._out[name].Eval(self.ctx)

    def command(self, row: np.ndarray) -> Optional[np.ndarray]:
        """The tick's command [N m], None where it is not finite."""
        tau = self.output("generalized_force")
        return tau if st.all_finite(tau) else None

    def log_outputs(self, row: np.ndarray, at: Dict[str, slice]) -> None:
        """The tick's outputs into a log row (LOGGED_OUTPUTS)."""
        for positions, port, entries in logged_outputs(at):
            row[positions] = self.output(port)[entries]

    def first_task_position(self, state: np.ndarray):
        """(x, x_d) at the first status, before the ISMC is seated (the anchor)."""
        self.set_state(0.0, state)
        return self.output("task_state")[:self.c.m], self.output("reference")[:self.c.m]

    def driver_snapshot(self):
        return self.ctl.driver_model_snapshot(self.ctx)

    def hold_driver(self, before, command, ticks: int) -> None:
        self.ctl.hold_driver_model(self.ctx, before, command, ticks)

    def sync_driver(self, measured, sent) -> None:
        self.ctl.sync_driver_model(self.ctx, measured, sent)


class _DirectTicks:
    """RobotControl's fused controller called on arrays (FusedLoop): each tick one compiled
    call from pydrake's model values (FusedLoop.tick_row: the reference of a Lissajous
    source at the tick's time, the tick, its log row), each update the held state replaced
    by the tick's next. The same arithmetic as _SimulatorTicks, without the Simulator."""

    LOGS_IN_TICK = True

    def __init__(self, control: RobotControl):
        from drake_imp.control.fused import FusedLoop
        self.c, self.ctl = control, control.controller
        self.loop = FusedLoop(control.controller)
        if getattr(self.loop.fused, "_ft", None) is not None:
            self.loop.inputs["ft"] = np.zeros(6)        # the driver's messages carry none
        self.ctx = control.context                  # the reference's source is read here
        self._ref = control._out["reference"]
        self._at = getattr(control.reference_source, "at", None)
        self._slices = dict(self.loop.slices, generalized_force=self.loop.slices["command"])
        self.T = control.T
        self._k = 0                                 # the controller's next tick, k T
        self._state = None
        self._fresh = False                         # whether out is of the state now
        self._scratch: Optional[np.ndarray] = None  # the row of a tick not logged (prepare)
        self._finite = True                         # whether the last tick's command is
        self._offset = None                         # the anchor's offset in the loop's

    @property
    def _t(self) -> float:
        return self._k * self.T

    def now(self) -> float:
        return self._t

    def _reference(self, t: float) -> np.ndarray:
        """The reference at t: the source's own value (ReferenceTrajectory.at) plus the
        anchor's offset, as the diagram's Adder sums them; else the diagram's port."""
        if self._at is not None:
            r = self._at(t)
            return r + self.c.reference_offset if self.c.anchor else r
        self.ctx.SetTime(t)
        return np.array(self._ref.Eval(self.ctx))

    def prepare(self) -> None:
        """Before the first status: FusedLoop.direct (the loop's reference, a Lissajous
        source's curve computed in the tick, and the log's columns), and every compiled
        stage the loop calls loaded (``_rehearse``), or compiled and said."""
        c = self.c
        at = c.log_at
        self.loop.direct(getattr(c.reference_source, "curve", None) if self._at else None,
                         (at["q"].start, *self._log_indices(at)))
        self._scratch = np.zeros(c.log.pending().shape)
        jit.warm_up(self._rehearse)

    def _rehearse(self) -> None:
        """Each compiled stage the loop calls from Python, once, on throwaway arrays: numba
        loads a stage from its cache at its first call, 5-7 ms each here, which at a
        robot's first cycles is that many cycles unanswered (franka-sim stopped a run for
        it). The status checks, the reference, the ISMC's seat, the driver replica's hold
        over a gap and its sync to the measured torque."""
        c, f, ctl = self.c, self.loop.fused, self.ctl
        rehearse_checks(c)
        state = np.concatenate((np.asarray(c.s.robot.initial_positions, dtype=float),
                                np.zeros(c.n)))
        f.initial_state(0.0, state, self._reference(0.0), **self.loop.inputs)
        if ctl.config.driver_model is not None:
            memory = f.x0.copy()
            for command in (None, np.zeros(c.n)):
                f.hold_driver(memory, f.driver_snapshot(memory), command, 2)
            if ctl.measured_driver_model():
                ctl.synced_replica(memory[f._replica], np.zeros(c.n), np.zeros(c.n))

    def _tick(self, row: Optional[np.ndarray] = None) -> np.ndarray:
        if not self._fresh:
            c = self.c
            if self._at and c.anchor and self._offset is not c.reference_offset:
                self._offset = c.reference_offset
                self.loop.set_offset(c.reference_offset)
            self._finite = self.loop.tick_row(
                self._t, self._state, self._scratch if row is None else row,
                None if self._at else self._reference(self._t))
            self._fresh = True
        return self.loop.out

    def command(self, row: np.ndarray) -> Optional[np.ndarray]:
        """The tick (its log written into ``row``): its command [N m], None where it is not
        finite."""
        self._fresh = False
        self._tick(row)
        return self.loop.out[self._slices["command"]] if self._finite else None

    def advance_to(self, t: float) -> None:
        """The updates of the ticks from now to t (the state held over those after the
        first, as the Simulator holds its fixed input)."""
        last = round(t / self.T)
        while self._k < last:
            self._tick()
            self.loop.commit()
            self._k += 1
            self._fresh = False

    def set_state(self, t: float, state: np.ndarray) -> None:
        self._state, self._k, self._fresh = state, round(t / self.T), False

    def initialize(self) -> None:
        self.loop.start(self._t, self._state, self._reference(self._t))
        self._fresh = False

    def reseat(self) -> bool:
        if self.ctl.config.ismc is None:
            return False
        self._tick()
        self.loop.reseat()
        self._fresh = False
        return True

    def output(self, name: str) -> np.ndarray:
        sl = self._slices.get(name)
        if sl is None:                              # an absent part's (collision) zeros
            sl = self._slices[name] = np.array(self.c._out[name].Eval(self.ctx))
        if isinstance(sl, np.ndarray):
            return sl
        if not self._fresh:
            self._tick()
        return self.loop.out[sl]

    def _log_indices(self, at: Dict[str, slice]):
        """(row positions, positions in the tick) of LOGGED_OUTPUTS."""
        parts = logged_outputs(at)
        return (np.concatenate([p for p, _, _ in parts]), np.concatenate(
            [self._slices[port].start + entries for _, port, entries in parts]))

    def first_task_position(self, state: np.ndarray):
        x = self.loop.fused.compute(self.loop.memory, state, self._reference(0.0), 0.0,
                                    self.loop.seat, **self.loop.inputs)
        sl = self.loop.slices
        return x[sl["task_state"]][:self.c.m], x[sl["reference"]][:self.c.m]

    def driver_snapshot(self):
        if self.ctl.config.driver_model is None:
            return None
        return self.loop.fused.driver_snapshot(self.loop.memory)

    def hold_driver(self, before, command, ticks: int) -> None:
        if command is not None:
            command = np.asarray(command, dtype=float)
        self.loop.fused.hold_driver(self.loop.memory, before, command, ticks)
        self._fresh = False

    def sync_driver(self, measured, sent) -> None:
        if not self.ctl.measured_driver_model():
            return
        self.loop.measured(self.ctl, measured, sent)
        self._fresh = False


def latency_metrics(result) -> Dict[str, float]:
    """The loop's timing: latency percentiles (status in to command out) [s], ``late`` (the
    answers that took longer than the period: sent after their cycle), ``held`` (the periods
    whose status never came or was passed over, over which the robot held a command; also
    ``missed_periods``), ticks and ISMC re-seats."""
    lat = result["latency"][:, 0] if len(result.t) else np.zeros(1)
    period = float(result.meta["period"])
    missed = int(result["missed"].sum()) if len(result.t) else 0
    return {"latency_p50_s": float(np.percentile(lat, 50)),
            "latency_p99_s": float(np.percentile(lat, 99)), "latency_max_s": float(lat.max()),
            "missed_periods": missed, "held": missed,
            "late": int((lat > period).sum()) if len(result.t) else 0,
            "ticks": int(len(result.t)), "ismc_reseats": int(result.meta.get("ismc_reseats", 0))}


def lockstep_in_process(s, driver: str = "panda", duration: Optional[float] = None,
                        url: str = "memq://", station_say=lambda *_: None,
                        late: Optional[LateAnswers] = None, **control_options):
    """Station and control in one process over one LCM (``memq://``), in lockstep: each
    status is answered before the plant steps. Returns (control Result, station Result).
    ``late``: answers planted late (LateAnswers' times): a late answer reaches the station
    after its step, which holds the robot's filtered torque as a Franka does (gap
    "torque"), and is applied at the next step unless an answer on time replaces it; the
    count is ``late_answers`` in the control's meta."""
    from pydrake.lcm import DrakeLcm
    lcm = DrakeLcm(url)
    station = RobotStation(s, driver, lcm, say=station_say,
                           gap="torque" if late is not None else "command")
    control = RobotControl(s, driver, lcm, **control_options)
    rng = np.random.default_rng(late.seed if late is not None else 0)
    steps = int(round((s.duration if duration is None else duration) / station.T))
    pending, count = [], 0
    for _ in range(steps):
        station.publish_status()
        lcm.HandleSubscriptions(0)
        received, (utime, q, v) = control.statuses.pop()
        control.handle(received, utime, q, v)
        lcm.HandleSubscriptions(0)
        if pending:                             # the late answer of the last step arrives
            station.commands[:0] = pending
            pending = []
        if late is not None and late.late_at((utime - control.t0) * 1e-6, rng):
            pending, station.commands = station.commands[-1:], station.commands[:-1]
            count += 1
        station.step()
    result = control.result()
    result.meta["late_answers"] = count
    return result, station.result()
