"""Can this machine hold a 1 kHz loop at all? A cyclictest-style loop with nothing to compute,
scheduled as ``drake-imp control --realtime --cpu N`` is (SCHED_FIFO, one CPU): each period it
sleeps until the next 1 ms deadline and records how late it woke. A wake-up more than a
period late is a missed status for any controller, however fast. The steal time /proc/stat
reports over the run says whether the hypervisor took CPUs away (10 ms accounting ticks).
(A busy loop would measure Linux's real-time throttling instead: sched_rt_runtime_us lets
SCHED_FIFO tasks take 95 % of each second, so a spinning one stops for ~50 ms a second.)

    .venv/bin/python benchmarks/bench_machine_gaps.py [--seconds 20] [--cpu 1] [--normal]
"""
import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drake_imp.apps.realtime import DEFAULT_PRIORITY, RealtimeError, realtime  # noqa: E402


def steal_jiffies() -> int:
    """The machine's total steal time (all CPUs) in clock ticks, from /proc/stat."""
    fields = Path("/proc/stat").read_text().splitlines()[0].split()
    return int(fields[8]) if len(fields) > 8 else 0


def lateness(seconds: float, period: float = 1e-3) -> list:
    """How late [s] each wake-up at the next multiple of ``period`` came, for ``seconds``."""
    out = []
    deadline = time.perf_counter() + period
    for _ in range(int(seconds / period)):
        delay = deadline - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        now = time.perf_counter()
        out.append(now - deadline)
        deadline = max(deadline + period, now)      # after a stall, restart the grid
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--cpu", type=int, default=max(os.sched_getaffinity(0)))
    ap.add_argument("--normal", action="store_true", help="normal scheduling (no SCHED_FIFO)")
    args = ap.parse_args()
    tick = os.sysconf("SC_CLK_TCK")
    s0 = steal_jiffies()
    try:
        with realtime(priority=None if args.normal else DEFAULT_PRIORITY,
                      cpu=args.cpu) as how:
            found = lateness(args.seconds)
    except RealtimeError as e:
        print(f"bench_machine_gaps: {e}", file=sys.stderr)
        return 2
    steal = (steal_jiffies() - s0) / tick
    late = sorted(found)
    print(f"{how}, {args.seconds:g} s of 1 kHz wake-ups with nothing to compute: late by > "
          f"0.2 ms {sum(x > 2e-4 for x in late)}, > 0.5 ms {sum(x > 5e-4 for x in late)}, "
          f"> 1 ms {sum(x > 1e-3 for x in late)} (a missed period however fast the "
          f"controller), p99 {late[int(0.99 * (len(late) - 1))] * 1e3:.3f} ms, max "
          f"{late[-1] * 1e3:.2f} ms; steal time {steal:.2f} s (all CPUs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
