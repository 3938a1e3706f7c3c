"""Scenario files: every listed bad input gives a one-line error naming file and key path."""
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

from drake_imp.apps.cli import main
from drake_imp.sim.scenario import ScenarioError, load_experiment

BAD = [
    ("controller: {bogus: 1}", "controller.bogus: unknown key"),
    ("controller: {ismc: {d_max: abc}}", "controller.ismc.d_max: expected a number"),
    ("duration: [1, 2]", "duration: expected a number"),
    ("robot: {urdf: no/such.urdf}", "robot.urdf: file not found"),
    ("robot: {urdf: BROKEN}", "robot.urdf: cannot parse"),
    ("robot: {end_effector_frame: tip}", "robot.end_effector_frame: no frame 'tip'"),
    ("robot: {initial_positions: [0.1, 0.2]}", "robot.initial_positions: needs 8"),
    ("controller: {impedance: {stiffness: .nan}}", "controller.impedance.stiffness: must be "
                                                  "finite"),
    ("controller: {impedance: {damping: -40}}", "controller.impedance.damping: must not be "
                                               "negative"),
    ("controller: {ismc: {d_max: -1}}", "controller.ismc.d_max: must not be negative, got -1.0"),
    ("controller: {nullspace: {stiffness: .inf}}", "controller.nullspace.stiffness"),
    ("controller: {period: 0}", "controller.period: must be positive"),
    ("controller: {period: -0.001}", "controller.period: must be positive"),
    ("duration: 0", "duration: must be positive, got 0.0"),
    ("duration: -3", "duration: must be positive, got -3.0"),
    ("baseline: nope\ncases: {a: {}}", "baseline: no case named 'nope'"),
    ("cases: {a: {controller: {dob: {order: 1}}}}", "cases.a.controller.dob.order: must be >= 2"),
    ("cases: {a: {reference: {type: circle}}}", "cases.a.reference.type: unknown 'circle'"),
    ("disturbance: {amplitude: [1, 2, 3]}", "disturbance.amplitude: needs 1 or 8"),
    ("controller: {task_axes: [x, q]}", "controller.task_axes"),
    ("reference: {amplitude: [1, 2, 3]}", "reference.amplitude: needs 1 or 2"),
    ("controller: {task_axes: [x, y, rz]}\nreference: {type: minimum_jerk, start: [0, 0], "
     "goal: [0.1, 0]}", "reference.type: minimum_jerk moves position axes only"),
    ("name: [", "not valid YAML"),
    ("disturbance: {type: wrench, stop: true}", "disturbance.stop: expected a number, got True"),
    ("disturbance: {type: wrench, stop: .nan}", "disturbance.stop: must be a number or .inf"),
    ("robot: {tool: {contact: {model: point}, friction: 0.5}}",
     "robot.tool.friction: does not apply when contact is given"),
    ("controller: {task_axes: []}", "controller.task_axes: needs at least 1 value, got 0"),
    # docs/paper.md: joint damping with Kd T / A_min >= 2 is unstable at 1 kHz (A_min = 0.036 here)
    ("controller: {nullspace: {damping: 100.0}}",
     "controller.nullspace.damping: max eig(A(q0)^-1 Kd) T"),
]


@pytest.fixture
def broken_urdf(tmp_path):
    p = tmp_path / "broken.urdf"
    p.write_text("<robot name='x'><link name='a'></robot>")
    return p


@pytest.mark.parametrize("text,expected", BAD)
def test_bad_input_names_the_key(tmp_path, broken_urdf, text, expected):
    f = tmp_path / "exp.yaml"
    f.write_text(text.replace("BROKEN", str(broken_urdf)))
    with pytest.raises(ScenarioError) as info:
        load_experiment(f)
    msg = str(info.value)
    assert msg.startswith(f"{f}: ")
    assert expected in msg
    assert "\n" not in msg


def test_case_override_errors_name_the_case(tmp_path):
    f = tmp_path / "exp.yaml"
    f.write_text("cases:\n  good: {}\n  bad: {controller: {ismc: {d_max: .nan}}}\n")
    with pytest.raises(ScenarioError, match=r"cases\.bad\.controller\.ismc\.d_max"):
        load_experiment(f)


def test_cases_merge_key_by_key_and_null_disables(tmp_path):
    f = tmp_path / "exp.yaml"
    f.write_text("controller: {dob: {time_constant: 0.004}, ismc: {d_max: 50}}\n"
                 "disturbance: {amplitude: 100}\n"
                 "cases:\n  a: {}\n  b: {controller: {dob: {order: 3}, ismc: null}}\n"
                 "  c: {disturbance: null}\n")
    exp = load_experiment(f)
    a, b, c = exp.cases["a"], exp.cases["b"], exp.cases["c"]
    assert a.controller.dob.time_constant == 0.004 and a.controller.ismc.d_max == 50
    assert b.controller.dob.time_constant == 0.004 and b.controller.dob.order == 3
    assert b.controller.ismc is None
    assert c.disturbance is None and a.disturbance[0].amplitude == [100.0]
    assert exp.baseline == "a"
    # Drake's own config dataclasses, with our default of unsampled plant outputs.
    assert a.plant_config.time_step == 0.001 and not a.plant_config.use_sampled_output_ports


def _cli(args, capsys):
    code = main(args)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize("text,expected", [
    ("controller: {bogus: 1}", "controller.bogus: unknown key"),
    ("robot: {initial_positions: [0.1]}", "robot.initial_positions"),
    ("baseline: nope", "baseline: no case named"),
])
def test_cli_reports_bad_scenarios_with_status_2(tmp_path, capsys, text, expected):
    f = tmp_path / "exp.yaml"
    f.write_text(text)
    code, out, err = _cli(["run", str(f), "--out", str(tmp_path / "out"), "--quiet"], capsys)
    assert code == 2
    assert expected in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out" / "metrics.json").exists()


def test_cli_unknown_case_and_bad_duration(tmp_path, capsys):
    f = tmp_path / "exp.yaml"
    f.write_text("duration: 0.01\ncases: {a: {}}\n")
    code, _, err = _cli(["run", str(f), "--case", "zz", "--quiet"], capsys)
    assert code == 2 and "no case named 'zz'" in err
    code, _, err = _cli(["run", str(f), "--duration", "-1", "--quiet"], capsys)
    assert code == 2 and "--duration" in err


def test_cli_missing_file_through_the_console_script(tmp_path):
    exe = Path(sys.executable).with_name("drake-imp")
    proc = subprocess.run([str(exe), "run", str(tmp_path / "missing.yaml")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "missing.yaml: no such file" in proc.stderr
    assert "Traceback" not in proc.stderr


def _run_text(tmp_path, text, capsys):
    """Write an experiment file, ``drake-imp run`` it; (status, stdout, stderr, out dir)."""
    f = tmp_path / "exp.yaml"
    f.write_text(text)
    out = tmp_path / "out"
    code, stdout, err = _cli(["run", str(f), "--out", str(out), "--quiet"], capsys)
    return code, stdout, err, out


def test_diverging_run_exits_1_and_leaves_no_metrics(tmp_path, capsys):
    """A controller whose gains are far beyond what 1 kHz sampling can hold blows up: the run
    stops with a message naming the case and the time and writes no metrics.json."""
    code, _, err, _ = _run_text(tmp_path, "duration: 5.0\ncontroller: {impedance: {stiffness: "
                                "1e9, damping: 0}}\ncases: {wild: {}}\n", capsys)
    assert code == 1
    assert "case 'wild'" in err and "t = " in err and "Traceback" not in err
    assert not (tmp_path / "out" / "metrics.json").exists()


def test_one_diverging_case_does_not_hide_the_others(tmp_path, capsys):
    code, stdout, err, out = _run_text(
        tmp_path, "duration: 0.3\nbaseline: fine\ncases:\n  fine: {}\n"
        "  wild: {controller: {impedance: {stiffness: 1e9, damping: 0}}}\n", capsys)
    assert code == 1 and "case 'wild'" in err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["wild"]["diverged"] is True
    assert "rms_error_m" not in metrics["wild"]        # no numbers that look valid
    assert np.isfinite(metrics["fine"]["rms_error_m"])
    assert (out / "fine.npz").exists() and not (out / "wild.npz").exists()
    assert "DIVERGED" in stdout


def test_cli_run_writes_the_results_contract(tmp_path, capsys):
    code, stdout, _, out = _run_text(
        tmp_path, "name: tiny\nduration: 0.2\ndisturbance: {amplitude: 50}\n"
        "baseline: nominal\ncases:\n  nominal: {disturbance: null}\n  pd: {}\n", capsys)
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"nominal", "pd"}
    for key in ("rms_error_m", "max_error_m", "rms_dev_m", "max_dev_m", "peak_torque_Nm",
                "chatter_Nm_per_step", "wall_s"):
        assert np.isfinite(metrics["pd"][key])
    assert metrics["nominal"]["max_dev_m"] == 0.0
    assert metrics["pd"]["max_dev_m"] > 0.0
    data = np.load(out / "pd.npz")
    n_samples = len(data["t"])
    assert n_samples == 201                     # t = 0, 1 ms, ..., 0.2 s
    for key, width in (("x", 2), ("xd", 2), ("q", 8), ("v", 8), ("tau", 8), ("tau_dist", 8),
                       ("u_nom", 2), ("u", 2)):
        assert data[key].shape == (n_samples, width)
    np.testing.assert_allclose(data["tau_dist"][:, 0], 50 * np.sin(data["t"]), atol=1e-9)
    assert (out / "axis_x.png").stat().st_size > 0 and (out / "axis_y.png").stat().st_size > 0
    assert (out / "scenario.yaml").exists() and (out / "diagram.dot").exists()
    assert "pd" in stdout and "nominal" in stdout


def test_run_says_what_it_writes_after_the_cases(tmp_path, capsys):
    """The steps after the simulation that take a while (figures, the diagram drawing) each
    say what they write, before they write it."""
    f = tmp_path / "exp.yaml"
    f.write_text("name: tiny\nduration: 0.05\n")
    code, _, err = _cli(["run", str(f), "--out", str(tmp_path / "o")], capsys)
    assert code == 0
    assert err.index("writing the figures (PNG)") < err.index("writing the diagram drawing") \
        < err.index("wrote "), err


@pytest.mark.slow
def test_every_scenario_file_smoke_runs(tmp_path):
    """Every shipped scenario runs 0.05 s of each case through the console script (two at a
    time: the machine has two cores and the runs are independent)."""
    from concurrent.futures import ThreadPoolExecutor
    files = sorted((REPO / "scenarios").glob("*.yaml"))
    assert files
    exe = Path(sys.executable).with_name("drake-imp")

    def run(f):
        return subprocess.run([str(exe), "run", str(f), "--duration", "0.05", "--out",
                               str(tmp_path / f.stem), "--quiet"], capture_output=True,
                              text=True, cwd=REPO)
    with ThreadPoolExecutor(max_workers=2) as pool:
        done = list(pool.map(run, files))
    from drake_imp.apps.cli import table_columns
    for f, proc in zip(files, done):
        assert proc.returncode == 0, (f.name, proc.stderr)
        metrics = json.loads((tmp_path / f.stem / "metrics.json").read_text())
        assert set(metrics) == set(load_experiment(f).cases)
        # The run table: no two titles touch (two spaces at least between any two).
        header = next(line for line in proc.stdout.splitlines() if line.startswith("case "))
        titles = [h for _, h, _ in table_columns(metrics)]
        assert re.split(r"\s{2,}", header.strip()) == ["case", *titles], (f.name, header)


def test_libyamls_parser_reads_every_shipped_file_as_pythons_does():
    """The loader takes libyaml's parser where PyYAML has it (7x faster); every scenario,
    sweep and test-data file reads the same through PyYAML's Python parser with the same
    resolvers (the YAML 1.2 floats: 1e9 is a number)."""
    import yaml

    from drake_imp.sim.scenario import _Loader

    class Python(yaml.SafeLoader):
        yaml_implicit_resolvers = _Loader.yaml_implicit_resolvers
    files = [*REPO.glob("scenarios/*.yaml"), *REPO.glob("studies/*.yaml"),
             *REPO.glob("tests/data/*.yaml")]
    assert len(files) > 25
    for f in files:
        text = f.read_text()
        assert yaml.load(text, Loader=_Loader) == yaml.load(text, Loader=Python), f.name
    assert yaml.load("k: 1e9", Loader=_Loader) == {"k": 1e9}
