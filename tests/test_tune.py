"""drake-imp tune: a grid on the studies engine, judged by the driver's rate limit and the
torque limits, the least deviation from the baseline chosen, and a tuned.yaml that `run`
accepts as it is."""
import csv
import json
import subprocess
import sys

import pytest
from conftest import REPO

from drake_imp.sim.robot import example_robot_data_root
from drake_imp.sim.scenario import load_experiment


def cli(*args, cwd=REPO, timeout=900):
    return subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=timeout)


@pytest.mark.slow
def test_tune_chooses_the_best_feasible_candidate_and_writes_a_runnable_case(tmp_path):
    """The paper's arm behind a 1-period delay, the 100 Hz filter and a 20,000 N m/s rate
    limit, 0.3 s: the naive controller with phi = 0.1 cycles and exceeds the limit
    (infeasible; measured 3.9e8 N m/s); with phi = 0.3 it stays within it (12,284 N m/s) and
    is the best (1.05 mm; the driver-aware ones with limit_command 1.18 and 1.40 mm)."""
    text = (REPO / "scenarios" / "paper_fig2_3.yaml").read_text().replace(
        "robot:\n", "robot:\n  driver: {command_delay: 1, torque_filter_hz: 100.0, "
        "torque_rate_limit: 20000.0}\n", 1)
    scenario = tmp_path / "paper_driver.yaml"
    scenario.write_text(text)
    aware = ('{command_delay: 1, torque_filter_hz: 100.0, torque_rate_limit: [20000.0], '
             'limit_command: true}')
    out = cli("tune", scenario, "--case", "proposed_bl", "--duration", 0.3, "--workers", 1,
              "--out", tmp_path / "t", "--quiet",
              "--param", "controller.ismc.boundary_layer=[0.1, 0.3]",
              "--param", f"controller.driver_model=[null, {aware}]")
    assert out.returncode == 0, out.stderr
    rows = list(csv.DictReader((tmp_path / "t" / "candidates.csv").open()))
    assert len(rows) == 4
    cycling = next(r for r in rows if r["controller.driver_model"] == "null"
                   and r["controller.ismc.boundary_layer"] == "0.1")
    assert cycling["feasible"] == "0" and "torque rate above the driver's limit" in \
        cycling["why"] and float(cycling["peak_torque_rate_Nm_per_s"]) > 20000.0
    chosen = [r for r in rows if r["chosen"] == "1"]
    assert len(chosen) == 1 and chosen[0]["feasible"] == "1"
    feasible = [float(r["max_dev_m"]) for r in rows if r["feasible"] == "1"]
    assert float(chosen[0]["max_dev_m"]) == min(feasible)
    assert float(chosen[0]["peak_torque_rate_Nm_per_s"]) <= 20000.0 * (1 + 1e-9)
    assert (tmp_path / "t" / "tradeoff.png").is_file()
    # tuned.yaml: the scenario plus proposed_bl_tuned, which run accepts from elsewhere.
    exp = load_experiment(tmp_path / "t" / "tuned.yaml")
    assert "proposed_bl_tuned" in exp.cases and "proposed_bl" in exp.cases
    tuned = exp.cases["proposed_bl_tuned"].controller
    assert tuned.ismc.boundary_layer == float(chosen[0]["controller.ismc.boundary_layer"])
    assert (tuned.driver_model is None) == (chosen[0]["controller.driver_model"] == "null")
    run = cli("run", tmp_path / "t" / "tuned.yaml", "--case", "proposed_bl_tuned",
              "--duration", 0.3, "--out", tmp_path / "r", "--quiet", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())["proposed_bl_tuned"]
    assert abs(m["max_dev_m"] - float(chosen[0]["max_dev_m"])) <= 1e-9


def test_tune_refuses_the_baseline_and_a_case_with_nothing_to_tune(tmp_path):
    scenario = REPO / "scenarios" / "paper_fig2_3.yaml"
    out = cli("tune", scenario, "--case", "nominal", "--out", tmp_path / "t", "--workers", 1)
    assert out.returncode == 2 and "is the baseline" in out.stderr
    out = cli("tune", scenario, "--case", "impedance", "--out", tmp_path / "t", "--workers", 1)
    assert out.returncode == 2 and "nothing" not in out.stderr and "has no DOB, ISMC or " \
        "driver to tune" in out.stderr
    out = cli("tune", scenario, "--case", "proposed", "--param", "nonsense", "--workers", 1)
    assert out.returncode == 2 and "expected KEY=[V1, V2, ...]" in out.stderr


@pytest.mark.slow
@pytest.mark.skipif(example_robot_data_root() is None, reason="needs example-robot-data")
def test_tune_on_panda_circle_franka_with_the_full_driver_holds_within_a_fifth_of_a_mm(tmp_path):
    """The default search (TPE, 40 trials) on panda_circle_franka behind libfranka's path with
    its sensors
    (1.2e-5 rad encoders, a velocity differentiated through 100 Hz): the chosen case is
    within 0.2 mm of the same-driver nominal, its command never above 1000 N m/s, and run
    as tuned.yaml the robot's limiter never acts. Candidates of 1 s: the largest deviation
    is at the start, 0.16 s in, where the reference's initial speed asks for a torque step
    that 1000 N m/s spreads out (measured: 0.172 mm over 2 s and 10 s alike, DOB 1 ms,
    d_max 2.5, phi 0.3, limit_command; before s(0) = 0 was mended behind the sensors the
    best feasible candidate was 3.86 mm, the boundary layer changing nothing)."""
    import yaml
    raw = yaml.safe_load((REPO / "scenarios" / "panda_circle_franka.yaml").read_text())
    raw["robot"]["driver"].update(encoder_resolution=1.2e-5, velocity={"differentiate": 100.0})
    scenario = tmp_path / "franka_sensors.yaml"
    scenario.write_text(yaml.safe_dump(raw, sort_keys=False))
    out = cli("tune", scenario, "--case", "proposed", "--out", tmp_path / "t", "--quiet",
              "--duration", 1, "--workers", 2)
    assert out.returncode == 0, out.stderr
    rows = list(csv.DictReader((tmp_path / "t" / "candidates.csv").open()))
    chosen = next(r for r in rows if r["chosen"] == "1")
    assert float(chosen["peak_torque_rate_Nm_per_s"]) <= 1000.0 * (1 + 1e-9)
    assert float(chosen["max_dev_m"]) <= 0.2e-3
    assert all(float(r["peak_torque_rate_Nm_per_s"]) <= 1000.0 * (1 + 1e-9)
               for r in rows if r["feasible"] == "1")
    # without a driver model a fast DOB (<= 5 ms) is refused at load (unstable behind the
    # driver) or leaves the rate limit (stopped early); a slow one may pass, less accurate
    naive = [r for r in rows if r["controller.driver_model"] == "null"
             and float(r["controller.dob.time_constant"]) <= 0.005]
    assert naive and all(r["feasible"] == "0" for r in naive)
    run = cli("run", tmp_path / "t" / "tuned.yaml", "--case", "proposed_tuned", "--out",
              tmp_path / "r", "--quiet", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())["proposed_tuned"]
    assert sum(m["rate_limited_ticks"]) == 0 and m["max_dev_m"] <= 0.2e-3
    assert max(m["max_torque_rate"]) <= 1000.0 * (1 + 1e-9)


def _limited_scenario(tmp_path, rate: float = 2000.0):
    """The paper's arm behind a 1-period delay, the 100 Hz filter and a rate limit that binds
    on the nominal itself (its command peaks at 5,442 N m/s in the first 0.3 s)."""
    text = (REPO / "scenarios" / "paper_fig2_3.yaml").read_text().replace(
        "robot:\n", "robot:\n  driver: {command_delay: 1, torque_filter_hz: 100.0, "
        f"torque_rate_limit: {rate}}}\n", 1)
    scenario = tmp_path / "paper_limited.yaml"
    scenario.write_text(text)
    return scenario


def test_tune_measures_against_the_limited_nominal_and_resumes_after_ctrl_c(tmp_path):
    """TPE on two Dask workers, interrupted (SIGINT) once some trials have finished: exit 130,
    one line, no traceback and no line of Dask's log; resumed, the finished trials are kept
    as they were and none runs again. The limit binds on the nominal, so the candidates are
    measured against the nominal under the controller's own limit, which tuned.yaml keeps as
    its baseline."""
    import signal
    import time

    scenario, out = _limited_scenario(tmp_path), tmp_path / "t"
    args = [sys.executable, "-m", "drake_imp.apps.cli", "tune", str(scenario), "--case",
            "proposed_bl", "--duration", "0.3", "--trials", "16", "--out", str(out)]
    p = subprocess.Popen(args + ["--workers", "2"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    journal = out / "trials.jsonl"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and p.poll() is None and (
            not journal.is_file() or len(journal.read_text().splitlines()) < 4):
        time.sleep(0.05)
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=300)
    for noise in ("Traceback", "distributed.", "ERROR"):
        assert noise not in stderr, stderr
    assert "the driver's rate limit binds on 'nominal'" in stderr or p.returncode == 130
    first = journal.read_text().splitlines()
    if p.returncode == 130:                       # interrupted: said in one line
        assert "interrupted; finished trials are kept" in stderr
    else:                                         # it finished before the signal
        assert p.returncode == 0 and len(first) == 16
    again = subprocess.run(args + ["--workers", "1", "--resume"], capture_output=True,
                           text=True, cwd=tmp_path, timeout=600)
    assert again.returncode == 0, again.stderr
    assert "note: the driver's rate limit binds on 'nominal'" in again.stderr
    lines = journal.read_text().splitlines()
    assert len(lines) == 16 and lines[:len(first)] == first
    ran = int(again.stdout.split(" candidates (")[1].split(" run")[0])
    assert ran <= 16 - len(first)
    rows = list(csv.DictReader((out / "candidates.csv").open()))
    assert len(rows) == 16
    assert all(float(r["peak_torque_rate_Nm_per_s"]) <= 2000.0 * (1 + 1e-9)
               for r in rows if r["feasible"] == "1")
    exp = load_experiment(out / "tuned.yaml")
    assert exp.baseline == "nominal_limited"
    assert exp.cases["nominal_limited"].controller.driver_model.limit_command
    assert "proposed_bl_tuned" in exp.cases
    assert json.loads((out / "importance.json").read_text())
