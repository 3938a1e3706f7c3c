"""The driver's sensors, one option at a time and all together, on the Panda and the paper's
arm: max deviation of the driver-aware DOB and proposed cases from the same-driver nominal
(docs/driver.md's table). Usage: python tools/sensor_table.py [panda_circle_franka |
paper_driver] [--duration 3]."""
from __future__ import annotations

import argparse
import copy
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parent.parent
ALL = {"position_noise": [1e-5], "encoder_resolution": 1.2e-5,
       "velocity": {"differentiate": 100.0}, "measurement_delay": 1}
SENSORS = {
    "noise": {"position_noise": [1e-5], "velocity": {"noise": [1e-3]}},
    "encoders": {"encoder_resolution": 1.2e-5},
    "differentiate": {"velocity": {"differentiate": 100.0}},
    "measurement_delay": {"measurement_delay": 1},
    "all": ALL,
}


def with_sensors(name: str, sensors: dict, duration: float, cases=None):
    """The experiment scenarios/<name>.yaml with ``sensors`` added to its robot.driver and a
    ``dob_aware`` case (the DOBs told the driver, no ISMC) where it has none.

    On the paper's arm a sensor's lag adds to the driver's: its posture loop is stable
    behind one period and 100 Hz with the true velocity only (the loader refuses the rest),
    so there a measurement delay replaces the command delay, and a differentiated velocity
    takes the posture gains the loader proposes for it."""
    from drake_imp.sim.scenario import load_experiment
    raw = yaml.safe_load((REPO / "scenarios" / f"{name}.yaml").read_text())
    driver = raw["robot"]["driver"]
    driver.update(copy.deepcopy(sensors))
    if name == "paper_driver":
        if driver.get("measurement_delay"):
            driver["command_delay"] = 0
        if "differentiate" in driver.get("velocity", {}):
            raw["controller"]["nullspace"].update(stiffness=16.78, damping=8.192)
    raw["cases"].setdefault("dob_aware", {"controller": {
        "ismc": None, "driver_model": {"mirror": True}}})
    if cases is not None:
        raw["cases"] = {k: v for k, v in raw["cases"].items() if k in cases}
    return load_experiment(text=yaml.safe_dump(raw, sort_keys=False),
                           base_dir=REPO / "scenarios", duration=duration)


def main() -> None:
    from drake_imp.sim.simulate import run_study_case
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("arm", nargs="?", default="panda_circle_franka")
    ap.add_argument("--duration", type=float, default=3.0)
    a = ap.parse_args()
    p = 2 if a.arm == "paper_driver" else 3
    for name, sensors in SENSORS.items():
        exp = with_sensors(a.arm, sensors, a.duration,
                           cases=["nominal", "dob_aware", "proposed_aware"])
        r = {c: run_study_case(s, c) for c, s in exp.cases.items()}
        cells = []
        for c in ("dob_aware", "proposed_aware"):
            dev = np.abs(r[c]["x"][:, :p] - r["nominal"]["x"][:, :p]).max() * 1e3
            chatter = np.abs(np.diff(r[c]["tau"], axis=0)).mean()
            cells.append(f"{c} {dev:.3f} mm (chatter {chatter:.3g} N m/step)")
        print(f"{name:18s}", " | ".join(cells), flush=True)


if __name__ == "__main__":
    main()
