"""Real-time scheduling of the robot interface loops (drake_imp.apps.realtime): what the
system refuses is one line; what it grants holds inside the block and is undone after it."""
import os
import subprocess
import sys

import pytest
from conftest import REPO

from drake_imp.apps.realtime import RealtimeError, realtime
from drake_imp.apps.realtime import available as realtime_available


def test_an_out_of_range_priority_is_one_line_naming_the_range():
    with pytest.raises(RealtimeError) as e:
        with realtime(100, None):
            pass
    assert "--rt-priority 100" in str(e.value) and "1-99" in str(e.value)
    assert "\n" not in str(e.value)
    assert os.sched_getscheduler(0) != os.SCHED_FIFO


def test_a_cpu_the_process_may_not_use_is_refused_and_nothing_changes():
    before = os.sched_getaffinity(0)
    with pytest.raises(RealtimeError, match="--cpu 4096"):
        with realtime(None, 4096):
            pass
    assert os.sched_getaffinity(0) == before


def test_cpu_pinning_holds_inside_and_is_undone_after():
    before = os.sched_getaffinity(0)
    cpu = max(before)
    with realtime(None, cpu) as how:
        assert os.sched_getaffinity(0) == {cpu}
        assert how == f"normal scheduling, CPU {cpu}"
    assert os.sched_getaffinity(0) == before


@pytest.mark.skipif(not realtime_available(), reason="SCHED_FIFO is not permitted here")
def test_fifo_holds_inside_and_the_previous_policy_returns_after():
    policy, priority = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    with realtime(7, None) as how:
        assert os.sched_getscheduler(0) == os.SCHED_FIFO
        assert os.sched_getparam(0).sched_priority == 7
        assert how.startswith("SCHED_FIFO 7, memory locked")
    assert os.sched_getscheduler(0) == policy
    assert os.sched_getparam(0).sched_priority == priority


def test_the_cli_refuses_a_bad_priority_with_one_line_and_exit_2():
    p = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "control",
                        str(REPO / "scenarios/paper_fig2_3.yaml"), "--lcm", "memq://",
                        "--realtime", "--rt-priority", "0", "--duration", "0.01"],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "SCHED_FIFO priorities are 1-99" in lines[0], p.stderr
