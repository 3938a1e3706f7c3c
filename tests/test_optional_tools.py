"""Optional tools never fail a finished run: a failing or missing graphviz ``dot``, a figure
writer that raises, a Meshcat that cannot start each give one warning line naming what was
skipped, every other output is written, and the exit status stays 0. Meshcat listens on
localhost unless --meshcat-host opens it."""
import json
import os
import socket
import subprocess
import sys

import pytest
from conftest import REPO

from drake_imp.apps.replay import LOCAL_HOST, MeshcatUnavailable, make_meshcat

SCENARIO = REPO / "scenarios" / "paper_fig2_3.yaml"


def run(tmp_path, *extra, env=None):
    return subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "run", str(SCENARIO),
                           "--case", "proposed", "--duration", "0.05", "--out",
                           str(tmp_path / "out"), "--quiet", *extra], capture_output=True,
                          text=True, cwd=REPO, timeout=300, env=env)


def finished(tmp_path) -> None:
    out = tmp_path / "out"
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"nominal", "proposed"}
    assert (out / "nominal.npz").is_file() and (out / "proposed.npz").is_file()
    assert not (out / "INCOMPLETE").exists()


def test_a_failing_dot_skips_only_the_svg(tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    dot = bin_dir / "dot"
    dot.write_text("#!/bin/sh\necho 'Format: \"svg\" not recognized. No formats found.' >&2\n"
                   "exit 1\n")
    dot.chmod(0o755)
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}"}
    out = run(tmp_path, env=env)
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr
    warnings = [line for line in out.stderr.splitlines() if "warning" in line]
    assert len(warnings) == 1, out.stderr
    assert "diagram.svg skipped" in warnings[0] and "graphviz 'dot'" in warnings[0]
    assert "exit status 1" in warnings[0] and "No formats found" in warnings[0]
    finished(tmp_path)
    files = {p.name for p in (tmp_path / "out").iterdir()}
    assert "diagram.dot" in files and "diagram.svg" not in files
    assert any(name.endswith(".png") for name in files)          # the figures are there


def test_a_missing_dot_skips_only_the_svg(tmp_path):
    bin_dir = tmp_path / "bin"          # a PATH with nothing on it
    bin_dir.mkdir()
    out = run(tmp_path, env={**os.environ, "PATH": str(bin_dir)})
    assert out.returncode == 0, out.stderr
    assert "diagram.svg skipped (the graphviz 'dot' program is not installed" in out.stderr
    finished(tmp_path)


def test_a_figure_writer_that_raises_skips_only_the_figures(tmp_path, monkeypatch, capsys):
    import drake_imp.results.figures as figures
    from drake_imp.apps.cli import main

    def broken(*args, **kwargs):
        raise RuntimeError("no display and no Agg either")
    monkeypatch.setattr(figures, "make_figures", broken)
    code = main(["run", str(SCENARIO), "--case", "proposed", "--duration", "0.05", "--out",
                 str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 0
    assert "warning: the figures (PNG) skipped (RuntimeError: no display and no Agg" in err
    finished(tmp_path)
    assert (tmp_path / "out" / "diagram.dot").is_file()


def listening(port: int) -> list:
    """The local addresses this process listens on at ``port`` (from /proc/net/tcp{,6})."""
    out = []
    for name, size in (("tcp", 8), ("tcp6", 32)):
        path = f"/proc/net/{name}"
        if not os.path.exists(path):
            continue
        for line in open(path).read().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, hexport = local.split(":")
            if state == "0A" and int(hexport, 16) == port and len(addr) == size:  # LISTEN
                out.append(addr)
    return out


def test_meshcat_listens_on_localhost_only_by_default():
    meshcat = make_meshcat()
    port = meshcat.port()
    addrs = listening(port)
    assert addrs and all(a in ("0100007F", "00000000000000000000000001000000") for a in addrs), \
        addrs                                   # 127.0.0.1 (or ::1), never 0.0.0.0 / ::
    with socket.create_connection(("127.0.0.1", port), timeout=2):
        pass
    # Another address of this machine (127.0.0.2 is in the loopback range: it is this host,
    # and no packet leaves it) is refused: a socket bound to * would accept it.
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.2", port), timeout=2).close()
    assert meshcat.web_url().startswith(f"http://{LOCAL_HOST}:")


def test_meshcat_host_opens_it_and_says_so():
    said = []
    meshcat = make_meshcat("*", say=said.append)
    port = meshcat.port()
    assert any(a in ("00000000", "00000000000000000000000000000000")
               for a in listening(port)), listening(port)
    with socket.create_connection(("127.0.0.2", port), timeout=2):
        pass
    assert len(said) == 1 and "open to the network" in said[0] and f":{port}" in said[0]


def test_a_busy_meshcat_skips_the_replays_not_the_run(tmp_path, monkeypatch, capsys):
    import drake_imp.apps.replay as replay
    from drake_imp.apps.cli import main

    def busy(*args, **kwargs):
        raise MeshcatUnavailable("every port 7000-7099 is in use")
    monkeypatch.setattr(replay, "make_meshcat", busy)
    code = main(["run", str(SCENARIO), "--case", "proposed", "--duration", "0.05", "--out",
                 str(tmp_path / "out"), "--quiet", "--meshcat"])
    err = capsys.readouterr().err
    assert code == 0
    assert "warning: Meshcat could not start (every port 7000-7099 is in use): the 3-D " \
           "replays (<case>.html) are skipped" in err
    finished(tmp_path)
    assert not list((tmp_path / "out").glob("*.html"))


def test_live_without_meshcat_is_one_line(tmp_path, monkeypatch, capsys):
    import drake_imp.apps.replay as replay
    from drake_imp.apps.cli import main

    def busy(*args, **kwargs):
        raise MeshcatUnavailable("every port 7000-7099 is in use")
    monkeypatch.setattr(replay, "make_meshcat", busy)
    code = main(["live", str(REPO / "scenarios" / "panda_circle.yaml"), "--duration", "0.1",
                 "--case", "proposed", "--out", str(tmp_path / "live")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and err == ["drake-imp: error: a live session needs Meshcat, which could "
                                 "not start: every port 7000-7099 is in use"]


@pytest.mark.slow
@pytest.mark.parametrize("host", [None, "*"], ids=["default", "opened"])
def test_the_live_command_binds_meshcat_where_it_says(tmp_path, host):
    """`drake-imp live` as a user runs it: while the session runs, its Meshcat port listens
    on 127.0.0.1 only (127.0.0.2, another address of this machine, is refused), unless
    --meshcat-host '*' opens it, which the session says."""
    extra = [] if host is None else ["--meshcat-host", host]
    proc = subprocess.Popen([sys.executable, "-m", "drake_imp.apps.cli", "live",
                             str(REPO / "scenarios" / "paper_fig2_3.yaml"), "--case",
                             "proposed_bl", "--duration", "4", "--out", str(tmp_path / "live"),
                             *extra], cwd=REPO, stderr=subprocess.PIPE, text=True)
    try:
        lines = []
        for line in proc.stderr:                 # up to the line that gives the URL
            lines.append(line)
            if "live session of" in line:
                break
        url = lines[-1].split("open ")[1].split()[0]
        port = int(url.rsplit(":", 1)[1].rstrip("/"))
        addrs = listening(port)
        if host is None:
            assert addrs and set(addrs) <= {"0100007F", "00000000000000000000000001000000"}
            with pytest.raises(OSError):
                socket.create_connection(("127.0.0.2", port), timeout=2).close()
        else:
            assert any(a.strip("0") == "" for a in addrs), addrs          # 0.0.0.0 or ::
            with socket.create_connection(("127.0.0.2", port), timeout=2):
                pass
            assert any("open to the network" in line for line in lines), lines
        with socket.create_connection(("127.0.0.1", port), timeout=2):
            pass
        rest = proc.stderr.read()
        assert proc.wait(timeout=120) == 0, rest
    finally:
        proc.kill()
