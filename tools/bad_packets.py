"""Bad LCM packets for the robot loop's tests and benchmarks/bad_packets_real_time.py: each
kind a peer might send on a driver's channel, and a publisher that sends them while a loop
runs (UDP multicast with ttl=0: they never leave this host)."""
from __future__ import annotations

import time

import numpy as np

CHANNELS = ("PANDA_STATUS", "PANDA_COMMAND")


def bad_packets(channel: str, n: int = 8) -> list:
    """Each kind of bad packet for a status or a command channel: random bytes, a valid
    message cut in half, another type's message, a message whose byte layout claims more
    joints than it carries (arrays that disagree with num_joints), an empty and a 3-byte
    packet."""
    from drake_imp.apps.robot_io import encode_command, encode_status
    rng = np.random.default_rng(3)
    status = encode_status("panda", 7, np.zeros(n), np.zeros(n), np.zeros(n))
    command = encode_command("panda", 7, np.zeros(n))
    mine, other = (status, command) if channel == "PANDA_STATUS" else (command, status)
    # num_joints (status) or num_joint_position (command) is the int32 after the 8-byte
    # fingerprint and the int64 utime: claim 50 joints.
    claim = bytearray(mine)
    at = 8 + 8
    claim[at:at + 4] = (50).to_bytes(4, "big")
    return [rng.bytes(64), mine[:len(mine) // 2], other, bytes(claim), b"", rng.bytes(3)]


def publish_bad_packets_during(lcm_url: str, processes, per_channel: int = 20,
                               spacing: float = 0.010) -> dict:
    """Wait for the loop to run (a command on PANDA_COMMAND), then publish ``per_channel``
    bad packets ``spacing`` [s] apart on each channel, cycling through the kinds. Returns
    the number sent per channel."""
    from pydrake.lcm import DrakeLcm
    lcm = DrakeLcm(lcm_url)
    seen = []
    lcm.Subscribe("PANDA_COMMAND", seen.append)
    deadline = time.time() + 120
    while not seen and time.time() < deadline and all(p.poll() is None for p in processes):
        lcm.HandleSubscriptions(50)
    if not seen:
        raise RuntimeError("the loop never ran")
    kinds = {c: bad_packets(c) for c in CHANNELS}
    start = time.perf_counter()
    for i in range(per_channel):
        for channel, packets in kinds.items():
            lcm.Publish(channel, packets[i % len(packets)])
        time.sleep(max(0.0, start + (i + 1) * spacing - time.perf_counter()))
    return {c: per_channel for c in kinds}
