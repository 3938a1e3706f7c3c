"""The robot loop's LCM: every message kept, in arrival order.

Over UDP, a DrakeLcm subscription holds one message between two ``HandleSubscriptions``
calls (lcm's queue of capacity 1: a message that comes while one waits is dropped), so a bad
packet just before a status displaces the status, and the robot gets no answer for that
cycle. ``open_lcm(url)`` gives the station and the control an LCM that keeps every message:

- ``udpm://...``: the lcm package's ``LCM`` with a queue of ``QUEUE`` messages per
  subscription, behind DrakeLcm's calls (``Publish``, ``Subscribe``, ``HandleSubscriptions``,
  ``get_lcm_url``); the handlers see every message in the order it came;
- ``memq://`` (one process): DrakeLcm, whose in-process queue keeps every message already;
- without the lcm package: DrakeLcm, said once.
"""
from __future__ import annotations

from typing import Callable, List

#: Messages a subscription keeps between two handle calls (1 kHz for a second).
QUEUE = 1000


class QueuedLcm:
    """lcm.LCM behind DrakeLcm's interface, each subscription's queue ``QUEUE`` deep."""

    def __init__(self, url: str):
        import lcm
        self._lc = lcm.LCM(url)
        self._url = url
        self._subscriptions: List[object] = []

    def get_lcm_url(self) -> str:
        return self._url

    def Publish(self, channel: str, buffer: bytes, time_sec=None) -> None:  # noqa: N802
        self._lc.publish(channel, buffer)

    def Subscribe(self, channel: str, handler: Callable[[bytes], None]) -> None:  # noqa: N802
        sub = self._lc.subscribe(channel, lambda _channel, data: handler(data))
        sub.set_queue_capacity(QUEUE)
        self._subscriptions.append(sub)

    def HandleSubscriptions(self, timeout_millis: int) -> int:  # noqa: N802
        """Wait up to ``timeout_millis`` for a message, then handle every one queued; the
        number handled (DrakeLcm's contract)."""
        if self._lc.handle_timeout(max(0, int(timeout_millis))) <= 0:
            return 0
        handled = 1
        while self._lc.handle_timeout(0) > 0:
            handled += 1
        return handled


def open_lcm(url: str, warn: Callable[[str], None] = lambda _msg: None):
    """The LCM for a robot loop at ``url`` (module docstring)."""
    from pydrake.lcm import DrakeLcm
    if not url.startswith("udpm://"):
        return DrakeLcm(url)
    try:
        return QueuedLcm(url)
    except ImportError:
        warn("the lcm package is not installed (pip install lcm): DrakeLcm keeps one message "
             "per channel between two handle calls over UDP, so a packet may displace "
             "another")
        return DrakeLcm(url)
