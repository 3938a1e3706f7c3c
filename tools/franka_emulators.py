"""The two FR3 emulators as subprocesses on 127.x addresses, for the tests and
benchmarks/franka_emulators.py: ``with Emulator("franky-sim") as emu: ... emu.host``.

- ``franky-sim``: tools/run_franky_sim.py in this interpreter (franky-sim installed);
- ``franka-sim``: tools/run_franka_sim.py --reflexes in .venv-franka-sim (``make
  franka-sim``), on franky-sim's FR3 MJCF (prepare_mjcf), the robot's reflexes on.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FSIM_PYTHON = REPO / ".venv-franka-sim/bin/python"


def prepare_mjcf(folder: Path) -> Path:
    """franky-sim's fr3.xml beside a folder ``assets`` holding its meshes (its meshdir), its
    fingers welded to the hand: franka-sim without its gripper leaves the model's finger
    joints free (actuation is off model-wide), and two sliding fingers of 0.195 kg armature
    banging on their stops are a disturbance no robot has."""
    import re

    import franky_sim
    assets = Path(franky_sim.__file__).parent / "assets"
    folder.mkdir(parents=True, exist_ok=True)
    xml = (assets / "fr3.xml").read_text()
    xml = re.sub(r'\s*<joint name="finger_joint[12]" class="finger"/>', "", xml)
    xml = re.sub(r"\s*<general [^>]*tendon=\"split\"[^>]*/>", "", xml, flags=re.S)
    xml = re.sub(r"\s*<tendon>.*?</tendon>", "", xml, flags=re.S)
    xml = re.sub(r"\s*<equality>.*?</equality>", "", xml, flags=re.S)
    # The keyframe's finger positions and hand control go with them.
    xml = xml.replace(' 0.04 0.04" ctrl=', '" ctrl=').replace(' -0.7853 255"/>', ' -0.7853"/>')
    (folder / "fr3.xml").write_text(xml)
    link = folder / "assets"
    if not link.exists():
        link.symlink_to(assets / "meshes")
    return folder / "fr3.xml"


class Emulator:
    """One emulator in a subprocess (its own session, killed with it); ``host`` once it
    listens."""

    def __init__(self, which: str = "franky-sim", reflexes: bool = True,
                 cpu: "int | None" = None):
        """``cpu``: run the emulator on that CPU only. franka-sim steps its physics on the
        wall clock in one thread and serves the state in another: on 2 cores shared with a
        busy control loop, measured, 13 % of the states it sent repeated the one before and
        its clock skipped ahead of its physics (DOB 3.1 mm instead of 0.21); with the
        emulator on CPU 0 and the loop on CPU 1 (``drake-imp control --cpu 1``), 1 state
        in 5000."""
        self.which, self._tmp, self.cpu = which, None, cpu
        if which == "franky-sim":
            self.cmd = [sys.executable, str(REPO / "tools/run_franky_sim.py")]
        elif which == "franka-sim":
            self._tmp = tempfile.TemporaryDirectory()
            self.cmd = [str(FSIM_PYTHON), str(REPO / "tools/run_franka_sim.py"), "--mjcf",
                        str(prepare_mjcf(Path(self._tmp.name)))]
            if reflexes:
                self.cmd.append("--reflexes")
        else:
            raise ValueError(f"no emulator {which!r}")

    def __enter__(self):
        cpu = self.cpu
        pin = None if cpu is None else (lambda: os.sched_setaffinity(0, {cpu}))
        self.p = subprocess.Popen(self.cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                  text=True, start_new_session=True, preexec_fn=pin)
        line = self.p.stdout.readline()
        if not line.startswith("HOST "):
            self.kill()
            raise RuntimeError(f"{self.which} did not start: {line!r}")
        self.host = line.split()[1]
        return self

    def kill(self) -> None:
        if self.p.poll() is None:
            os.killpg(self.p.pid, signal.SIGKILL)
            self.p.wait(timeout=10)

    def __exit__(self, *exc):
        self.kill()
        if self._tmp is not None:
            self._tmp.cleanup()
