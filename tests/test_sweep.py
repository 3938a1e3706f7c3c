"""Studies at scale: sweeps and Monte Carlo on Dask (LocalCluster, an external cluster)."""
import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import REPO

from drake_imp.apps.cli import main
from drake_imp.studies.engine import DaskEngine, SerialEngine
from drake_imp.studies.sweep import FINISHED, draw_random, load_study, run_study

PAPER = REPO / "scenarios/paper_fig2_3.yaml"
VOLATILE = {"wall_s", "realtime_factor", "message"}


def study_file(tmp_path: Path, body: str, name: str = "s.yaml") -> Path:
    f = tmp_path / name
    f.write_text(f"name: test_study\nscenario: {PAPER}\n" + body)
    return f


GRID = ("cases: [impedance, proposed]\nduration: 0.3\ngrid:\n"
        "  controller.ismc.d_max: [25.0, 92.0]\n  disturbance.amplitude: [100.0, 500.0]\n")


def read_rows(out: Path):
    with open(out / "points.csv") as f:
        return list(csv.DictReader(f))


def comparable(rows):
    return {(r["point"], r["case"]): {k: v for k, v in r.items() if k not in VOLATILE}
            for r in rows}


@pytest.mark.slow
def test_grid_on_two_workers_equals_serial_runs_bitwise(tmp_path, capsys):
    f = study_file(tmp_path, GRID)
    assert main(["sweep", str(f), "--workers", "2", "--out", str(tmp_path / "par"),
                 "--quiet"]) == 0
    assert main(["sweep", str(f), "--workers", "1", "--out", str(tmp_path / "ser"),
                 "--quiet"]) == 0
    par, ser = read_rows(tmp_path / "par"), read_rows(tmp_path / "ser")
    assert len(par) == 12 and all(r["status"] == "ok" for r in par)   # 4 points x 3 cases
    assert comparable(par) == comparable(ser)
    # ... and each point equals a plain `drake-imp run` of that scenario (metrics.json), in
    # the form a study runs (the fused controller; run's default is the blocks).
    for d_max in ("25.0", "92.0"):
        for amp in ("100.0", "500.0"):
            scen = tmp_path / f"point_{d_max}_{amp}.yaml"
            scen.write_text(PAPER.read_text().replace("amplitude: 500.0", f"amplitude: {amp}")
                            .replace("d_max: 92.0", f"d_max: {d_max}"))
            out = tmp_path / f"run_{d_max}_{amp}"
            assert main(["run", str(scen), "--duration", "0.3", "--case", "impedance",
                         "--case", "proposed", "--implementation", "fused",
                         "--out", str(out), "--quiet"]) == 0
            metrics = json.loads((out / "metrics.json").read_text())
            for case in ("impedance", "proposed"):
                row = next(r for r in par if r["case"] == case and r["disturbance.amplitude"]
                           == amp and r["controller.ismc.d_max"] in (d_max, ""))
                for k, v in metrics[case].items():
                    if k not in VOLATILE:           # per-joint metrics: JSON lists
                        got = json.loads(row[k]) if isinstance(v, list) else float(row[k])
                        assert got == v, (d_max, amp, case, k)
    assert (tmp_path / "par/heatmap_proposed.png").stat().st_size > 10_000
    assert not (tmp_path / "par/INCOMPLETE").exists()
    info = json.loads((tmp_path / "par/study.json").read_text())
    assert info["complete"] and info["versions"]["drake"] != "not installed"


def test_disabled_parts_are_left_alone_and_identical_runs_run_once(tmp_path):
    study = load_study(study_file(tmp_path, GRID))
    assert any("case 'nominal' disables controller.ismc" in n for n in study.notices)
    nominal = {t.key for t in study.tasks if t.case == "nominal"}
    assert len(nominal) == 1                        # the baseline is the same at every point
    imp = {t.key for t in study.tasks if t.case == "impedance"}
    assert len(imp) == 2                            # only the amplitude reaches it


@pytest.mark.parametrize("body, key", [
    ("grid:\n  controller.ismc.dmax: [1, 2]\n", "grid.controller.ismc.dmax: not a key path"),
    ("grid:\n  controller.bogus: [1]\n", "grid.controller.bogus"),
    ("grid:\n  duration.x: [1]\n", "grid.duration.x: not a key path"),
    ("grid:\n  robot.gravity.x: [1]\n", "grid.robot.gravity.x: not a key path"),
    ("random: {samples: 3, parameters: {controller.model.mass_scale: {uniform: [1.2, 0.8]}}}\n",
     "random.parameters.controller.model.mass_scale.uniform: needs lo < hi"),
    ("random: {samples: 3, parameters: {disturbance.amplitude: {gauss: [1, 2]}}}\n",
     "unknown distribution 'gauss'"),
    ("random: {samples: 0, parameters: {disturbance.amplitude: {normal: [1, 2]}}}\n",
     "random.samples: must be a positive integer"),
    ("grid:\n  controller.ismc.d_max: [abc]\n", "controller.ismc.d_max: expected a number"),
    ("cases: [proposd]\n", "cases: no case named 'proposd'"),
])
def test_bad_study_exits_2_before_any_run(tmp_path, capsys, body, key):
    out = tmp_path / "out"
    assert main(["sweep", str(study_file(tmp_path, body)), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert key in err and "Traceback" not in err and err.count("\n") == 1
    assert not out.exists()


def test_random_draws_are_reproducible():
    spec = {"controller.model.mass_scale": {"uniform": [0.8, 1.2]},
            "disturbance.amplitude": {"normal": [300.0, 50.0]},
            "controller.dob.time_constant": {"loguniform": [0.002, 0.01]}}
    a, b, c = draw_random(spec, 20, 1), draw_random(spec, 20, 1), draw_random(spec, 20, 2)
    assert a == b and a != c
    scale = [p["controller.model.mass_scale"] for p in a]
    assert 0.8 <= min(scale) and max(scale) <= 1.2
    tc = [p["controller.dob.time_constant"] for p in a]
    assert 0.002 <= min(tc) and max(tc) <= 0.01


@pytest.mark.slow
def test_interrupted_study_resumes_only_the_missing_runs(tmp_path):
    study = load_study(study_file(tmp_path, GRID))
    out = tmp_path / "out"
    calls = []

    def stop_after_three(done, total, wall):
        calls.append(done)
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(study, out, SerialEngine(), progress=stop_after_three)
    assert (out / "INCOMPLETE").exists()
    rows = read_rows(out)
    assert sum(r["status"] == "ok" for r in rows) >= 3
    assert any(r["status"] == "missing" for r in rows)
    assert not list(out.glob("**/.*.tmp"))
    again = run_study(load_study(study_file(tmp_path, GRID)), out, SerialEngine(), resume=True)
    distinct = len({t.key for t in study.tasks})
    assert again.reused == 3 and again.ran == distinct - 3 and again.complete
    assert not (out / "INCOMPLETE").exists()
    assert all(r["status"] == "ok" for r in read_rows(out))
    # A changed study reruns only what changed.
    changed = study_file(tmp_path, GRID.replace("[25.0, 92.0]", "[25.0, 50.0]"))
    third = run_study(load_study(changed), out, SerialEngine(), resume=True)
    assert third.ran == 2 and third.reused == distinct - 2      # proposed at d_max 50 x 2


@pytest.mark.slow
def test_a_killed_worker_is_survived_or_reported(tmp_path):
    study = load_study(study_file(tmp_path, GRID))
    out = tmp_path / "out"
    with DaskEngine(2) as engine:
        killed = []

        def kill_one(done, total, wall):
            if not killed:
                addr = next(iter(engine.client.scheduler_info()["workers"]))
                killed.append(addr)
                try:
                    engine.client.run(os._exit, 1, workers=[addr], wait=False)
                except Exception:  # noqa: BLE001 - the worker dies while answering
                    pass
        result = run_study(study, out, engine, progress=kill_one)
    assert killed
    rows = read_rows(out)
    bad = [r for r in rows if r["status"] not in FINISHED]
    # Either Dask rescheduled everything, or exactly the lost runs are reported as such.
    assert result.complete == (not bad)
    assert all(r["status"] in ("lost", "error") and r["message"] for r in bad)
    assert result.failed == len({r["hash"] for r in bad})


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_local_clusters_at_once_listen_on_localhost_without_a_warning():
    """A LocalCluster's scheduler always serves HTTP (its health routes); with no port of
    its own it took 8787, and a second study at once warned that the port was in use. Now:
    no dashboard, and the HTTP server on a free port of localhost, as the scheduler."""
    import warnings
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with DaskEngine(1) as a, DaskEngine(1) as b:
            for engine in (a, b):
                scheduler = engine._cluster.scheduler
                assert scheduler.address.startswith("tcp://127.0.0.1:")
                for server in scheduler.services.values():
                    hosts = {s.getsockname()[0] for s in server._sockets.values()}
                    assert hosts == {"127.0.0.1"} and server.port != 8787, hosts
    assert not [w for w in caught if "already in use" in str(w.message)], \
        [str(w.message) for w in caught]


def test_sweep_on_an_external_dask_cluster(tmp_path, capsys):
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    bin_dir = Path(sys.executable).parent
    env = dict(os.environ, PYTHONPATH=str(REPO))
    procs = [subprocess.Popen([str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1",
                               "--port", str(port), "--no-dashboard"], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)]
    try:
        time.sleep(2.0)
        for _ in range(2):
            procs.append(subprocess.Popen(
                [str(bin_dir / "dask"), "worker", address, "--nthreads", "1", "--nworkers",
                 "1", "--no-dashboard"], env=env, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL, start_new_session=True))
        from distributed import Client
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        f = study_file(tmp_path, GRID)
        assert main(["sweep", str(f), "--scheduler", address, "--out", str(tmp_path / "ext"),
                     "--quiet"]) == 0
        assert main(["sweep", str(f), "--workers", "1", "--out", str(tmp_path / "ser"),
                     "--quiet"]) == 0
        assert comparable(read_rows(tmp_path / "ext")) == comparable(read_rows(tmp_path / "ser"))
        info = json.loads((tmp_path / "ext/study.json").read_text())
        assert info["complete"]
    finally:
        for p in reversed(procs):
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


@pytest.mark.slow
def test_run_jobs_equals_serial_and_an_interrupted_run_says_so(tmp_path):
    assert main(["run", str(PAPER), "--duration", "0.3", "--workers", "2", "--out",
                 str(tmp_path / "par"), "--quiet"]) == 0
    assert main(["run", str(PAPER), "--duration", "0.3", "--out", str(tmp_path / "ser"),
                 "--quiet"]) == 0
    a = json.loads((tmp_path / "par/metrics.json").read_text())
    b = json.loads((tmp_path / "ser/metrics.json").read_text())
    assert list(a) == list(b)
    for case in a:
        for k in a[case]:
            if k not in VOLATILE:
                assert a[case][k] == b[case][k], (case, k)
    # Ctrl-C in the middle of a run: no temp files, no metrics.json, an INCOMPLETE note.
    out = tmp_path / "cut"
    # SIGINT back to its default in the child: a shell that runs us in the background (as CI
    # may) ignores it, and Python would then inherit the ignoring and never see Ctrl-C.
    proc = subprocess.Popen([str(Path(sys.executable).parent / "drake-imp"), "run", str(PAPER),
                             "--duration", "20", "--out", str(out), "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    while not (out / "nominal.npz").exists() and time.time() < deadline:
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err
    assert (out / "INCOMPLETE").exists() and not (out / "metrics.json").exists()
    assert "nominal" in (out / "INCOMPLETE").read_text()
    assert not list(out.glob(".*tmp*"))


@pytest.mark.slow
def test_refused_points_are_reported_quietly_and_the_study_finishes(tmp_path):
    """A study with points the loader refuses (a posture loop unstable behind the driver's
    3-period delay; a DOB time constant drawn negative) runs the rest on Dask, says how many
    were refused and why in one line, writes each reason into points.csv, prints no line of
    Dask's log and no traceback, and leaves no INCOMPLETE marker."""
    study = tmp_path / "quiet.yaml"
    study.write_text(f"name: quiet\nscenario: {REPO / 'scenarios/paper_driver.yaml'}\n"
                     "cases: [dob]\nduration: 0.05\n"
                     "grid: {robot.driver.command_delay: [0, 3]}\n"
                     "random: {samples: 3, seed: 3, parameters: "
                     "{controller.dob.time_constant: {normal: [0.002, 0.004]}}}\n")
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "sweep", str(study),
                        "--workers", "2", "--out", str(out)], capture_output=True, text=True,
                       cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    for noise in ("Traceback", "distributed.", "ERROR", "Compute Failed"):
        assert noise not in r.stderr + r.stdout, r.stderr
    # draws 0.0102, -0.0082, 0.0037 s at delays 0 (points 0-2) and 3 (points 3-5, unstable)
    assert "5 feasible, 5 refused at load: unstable behind the driver, 2 refused at load: " \
        "controller.dob.time_constant" in r.stdout
    assert not (out / "INCOMPLETE").exists()
    rows = {(row["point"], row["case"]): row for row in read_rows(out)}
    assert rows[("1", "dob")]["status"] == "refused" and "must be positive" in \
        rows[("1", "dob")]["message"]
    assert rows[("3", "nominal")]["why"] == "refused at load: unstable behind the driver"
    assert rows[("0", "dob")]["status"] == "ok" and rows[("0", "dob")]["why"] == "" and \
        float(rows[("0", "dob")]["max_dev_m"]) >= 0.0
    # resumed: nothing runs again, the same summary
    again = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "sweep", str(study),
                            "--workers", "1", "--out", str(out), "--resume"],
                           capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert again.returncode == 0 and "ran 0," in again.stdout and "5 feasible" in again.stdout


def test_a_grid_value_refused_wherever_it_applies_is_a_bad_study(tmp_path, capsys):
    f = study_file(tmp_path, "cases: [proposed]\ngrid:\n  controller.dob.time_constant: "
                   "[0.005, -0.001]\n")
    assert main(["sweep", str(f), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "grid.controller.dob.time_constant: -0.001 is refused wherever it applies: " \
        "controller.dob.time_constant: must be positive" in err and err.count("\n") == 1
