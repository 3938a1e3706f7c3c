"""The controller's compiled stages (drake_imp/control/stages.py) against independent
references (numpy's linear algebra, the textbook formulas), compiled and as Python (the same
source: ``test_the_stages_pass_as_python`` runs this file again with DRAKE_IMP_JIT=0), and
the compiling itself: one line for a first compile, one line and the Python form where it
cannot compile."""
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO

from drake_imp.control import jit
from drake_imp.control import stages as st

RNG = np.random.default_rng(7)


def spd(n: int, cond: float = 10.0) -> np.ndarray:
    Q, _ = np.linalg.qr(RNG.normal(size=(n, n)))
    return (Q * np.geomspace(1.0, cond, n)) @ Q.T


def test_products_equal_numpys_to_round_off():
    A, x, B = RNG.normal(size=(6, 7)), RNG.normal(size=7), RNG.normal(size=(7, 5))
    np.testing.assert_allclose(st.mat_vec(A, x), A @ x, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(st.mat_t_vec(A, x[:6]), A.T @ x[:6], rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(st.mat_mul(A, B, False), A @ B, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(st.mat_mul(A, A, True), A @ A.T, rtol=1e-13, atol=1e-13)
    F = np.asfortranarray(A)                        # pydrake's matrices are column-major
    assert np.array_equal(st.mat_vec(F, x), st.mat_vec(A, x))


def test_cholesky_inverse_and_its_refusal():
    G = spd(7, 1e3)
    inv, ok = st.spd_inverse_cholesky(G)
    assert ok and np.array_equal(inv, inv.T)
    np.testing.assert_allclose(inv @ G, np.eye(7), atol=1e-10)
    bad = G.copy()
    bad[3, 3] = -1.0                                # not positive definite
    assert not st.spd_inverse_cholesky(bad)[1]
    assert not st.spd_inverse_cholesky(np.full((2, 2), np.nan))[1]


def test_task_inertia_is_khatibs_and_floors_near_a_singularity():
    from drake_imp.control.control_math import task_space_terms_reference
    M, J = spd(7, 50.0), RNG.normal(size=(6, 7))
    Minv, Lam, Jbar, exact = st.task_inertia(M, J, 1e4)
    ref = task_space_terms_reference(M, J)
    assert exact
    np.testing.assert_allclose(Minv, np.linalg.inv(M), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(Lam, np.linalg.inv(J @ np.linalg.inv(M) @ J.T), rtol=1e-9)
    np.testing.assert_allclose(Jbar, ref.Jbar, rtol=1e-9, atol=1e-12)
    # Two rows of J nearly equal: J A^-1 J^T loses rank; exact is refused, the model stage
    # floors the scaled eigenvalues as the reference math does.
    Js = J.copy()
    Js[1] = Js[0] * (1 + 1e-9)
    assert not st.task_inertia(M, Js, 1e4)[3]
    floored = st.floored_inverse(Js @ np.linalg.inv(M) @ Js.T, 1e4)
    np.testing.assert_allclose(floored, task_space_terms_reference(M, Js).Lambda, rtol=1e-6)


def test_symmetric_eigen_against_numpy():
    S = spd(6, 1e5) - 2.0 * np.eye(6)
    w, V = st.symmetric_eigen(S)
    np.testing.assert_allclose(w, np.linalg.eigvalsh(S), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(V @ np.diag(w) @ V.T, S, atol=1e-9)
    np.testing.assert_allclose(V.T @ V, np.eye(6), atol=1e-12)


@pytest.mark.parametrize("w", [[0.3, -0.2, 0.5], [1e-8, 0.0, 0.0], [math.pi - 1e-4, 0.0, 0.0],
                               [0.0, 2.0, -2.0]])
def test_so3_log_inverts_rodrigues(w):
    w = np.array(w)
    angle = np.linalg.norm(w)
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    R = np.eye(3) + (math.sin(angle) / angle) * K + ((1 - math.cos(angle)) / angle ** 2) * K @ K
    np.testing.assert_allclose(st.so3_exp(w), R, atol=1e-14)
    back = st.so3_log(R)
    if angle > math.pi - 1e-3:                      # the axis' sign is free at pi
        back = back * np.sign(back @ w)
    np.testing.assert_allclose(back, w, atol=1e-9)


def test_the_reference_starts_from_rest_on_the_time_warp():
    """x_d(t) = c + A sin(w tau(t) + phi), tau' = 3 s^2 - 2 s^3 (s = t / ramp): at rest at
    0, on the curve ramp / 2 behind from the ramp on; x_d', x_d'' by central differences."""
    A, w, phi, c, ramp = (np.array([0.05, 0.02]), np.array([1.5, 3.0]), np.array([0.0, 1.0]),
                          np.array([0.5, 0.1]), 0.5)
    at = lambda t: st.lissajous_reference(t, A, w, phi, c, ramp)  # noqa: E731
    np.testing.assert_allclose(at(0.0), np.concatenate([c + A * np.sin(phi), [0] * 4]),
                               atol=1e-15)
    np.testing.assert_allclose(at(2.0)[:2], c + A * np.sin(w * 1.75 + phi), atol=1e-15)
    h = 1e-5
    for t in (0.1, 0.3, 0.7):
        np.testing.assert_allclose(at(t)[2:4], (at(t + h)[:2] - at(t - h)[:2]) / (2 * h),
                                   atol=1e-8)
        np.testing.assert_allclose(at(t)[4:], (at(t + h)[2:4] - at(t - h)[2:4]) / (2 * h),
                                   atol=1e-5)


def test_the_driver_stages_by_hand():
    """libfranka's low-pass then rate limit, and franky's step limit before it (1 N m a
    cycle), worked by hand."""
    a, L = 0.4, np.array([1.0, 1.0])
    c, y, r = np.array([5.0, 0.2]), np.array([1.0, 0.0]), np.array([1.0, 0.0])
    yk, rk, lim = st.filter_and_limit(c, y, r, a, L, True, False)
    np.testing.assert_allclose(yk, a * c + (1 - a) * y)
    np.testing.assert_allclose(rk, [2.0, a * 0.2])          # +1 N m, and within the limit
    assert list(lim) == [1.0, 0.0]
    yk, rk, lim = st.filter_and_limit(c, y, r, a, L, True, True)
    np.testing.assert_allclose(yk, a * np.array([2.0, 0.2]) + (1 - a) * y)
    assert np.array_equal(yk, rk) and list(lim) == [1.0, 0.0]
    out, flags = st.own_step_limit(c, y, np.array([1.5, 0.0]), L)
    np.testing.assert_allclose(out, [2.0, 0.2])
    assert list(flags) == [1.0, 0.0]


def test_pack_keeps_each_setting_under_one_name():
    """A setting's name is in one table only (an int flag and a scalar of one name wrote
    over each other once: the monitor's posture scale hid the reaction's flag)."""
    names = [st.INTS, st.SCALARS, st.ARRAYS, st.INT_ARRAYS]
    assert sum(len(set(t)) for t in names) == len(set().union(*map(set, names)))
    with pytest.raises(KeyError, match="unknown"):
        st.pack({"no_such_setting": 1})
    ints, scalars, floats = st.pack({"n": 3, "T": 0.001, "K": [1.0, 2.0],
                                     "rows": [3, 5], "rot_component": [2]})
    assert ints[st.I.n] == 3 and scalars[st.S.T] == 0.001
    assert list(st.vec(ints, floats, st.A.K)) == [1.0, 2.0]
    assert st.mat(ints, floats, st.A.G).shape == (0, 0)
    assert list(st.index(ints, st.IA.rows)) == [3, 5]       # integers, as packed
    assert list(st.index(ints, st.IA.rot_component)) == [2]
    assert len(st.index(ints, st.IA.rot_index)) == 0
    with pytest.raises(KeyError, match="unknown"):     # derived by pack, not given
        st.pack({"Ad_nz": [1.0]})


def test_a_sparse_product_sums_as_the_dense_one():
    """The observers' matrices packed by their nonzeros: A x over them is numpy's row sums
    in column order (mat_vec's), bit for bit with finite x, whatever the pattern (a
    block-diagonal DOB matrix, an empty row, a dense one)."""
    rng = np.random.default_rng(5)
    dob = np.kron(np.eye(3), rng.normal(size=(4, 4)))            # 12 x 12, 3 blocks
    cases = [dob, np.vstack([dob[:5], np.zeros((1, 12)), dob[6:]]), rng.normal(size=(3, 7))]
    for M in cases:
        ints, _, floats = st.pack({"Aj": M})
        x = rng.normal(size=M.shape[1])
        y = st.sparse(ints, floats, st.SP.Aj, x)
        by_rows = np.array([sum_in_order(M[i], x) for i in range(M.shape[0])])
        assert np.array_equal(y, by_rows) and np.array_equal(y, st.mat_vec(M, x))
        nz = st.vec(ints, floats, st.A.Aj_nz)
        assert len(nz) == np.count_nonzero(M)


def sum_in_order(row, x) -> float:
    """sum_j row_j x_j, left to right, from 0.0 (the order mat_vec sums a row in)."""
    acc = 0.0
    for a, b in zip(row, x):
        acc += float(a) * float(b)
    return acc


@pytest.mark.parametrize("path, case, collision, mode", [
    ("fr3_circle", "proposed", False, 2),       # 6-D, the robot's torque space, damping
    ("fr3_circle", "proposed", True, 1),        # + the monitor: C q' - tau_g + D q'
    ("paper_fig2_3", "proposed", False, 0),     # planar (p alone), the bias as given
])
def test_the_robot_loops_one_call_ticks_as_the_fused_form(path, case, collision, mode):
    """FusedLoop.tick_row (the robot loop's tick: pydrake's values as it gives them, the
    bias finished, a Lissajous reference and the anchor's offset computed, the log row
    written, stages.loop_tick) against FusedController.compute at the same held state on
    the reference computed apart (lissajous_reference + offset): the same tick bit for bit,
    at random states and times; the row holds t, the state and the tick's entries asked
    for; a non-finite command is refused."""
    from drake_imp.control.blocks.task_state import bias_mode
    from drake_imp.control.config import CollisionConfig
    from drake_imp.control.fused import FusedLoop
    from drake_imp.sim.parts import make_controller
    from drake_imp.sim.scenario import load_experiment
    s = load_experiment(REPO / f"scenarios/{path}.yaml").cases[case]
    if collision:
        s.controller.collision = CollisionConfig(thresholds=30.0)
    loop = FusedLoop(make_controller(s, "fused"))
    f = loop.fused
    n, m = f.n, f.m
    assert bias_mode(f._task._scratch, f._task._gravity, f.robot_torque_space) == mode
    curve = (RNG.uniform(0.01, 0.1, m), RNG.uniform(1.0, 3.0, m), RNG.uniform(0, 1, m),
             RNG.uniform(-0.2, 0.2, m), 0.3)
    positions, gather = np.array([3 + 2 * n, 5 + 2 * n]), np.array([0, n + 1])
    loop.direct(curve, (2, positions, gather))
    offset = RNG.normal(scale=0.01, size=3 * m)
    loop.set_offset(offset)
    q0 = np.asarray(s.robot.initial_positions, dtype=float)
    for k in range(5):
        state = np.concatenate((q0 + RNG.normal(scale=0.05, size=n), RNG.normal(size=n)))
        memory = f.x0 + RNG.normal(scale=1e-3, size=f.x0.shape)
        loop.memory, t = memory.copy(), float(RNG.uniform(0.0, 0.5))
        row = np.full(7 + 2 * n, -1.0)
        assert loop.tick_row(t, state.copy(), row)
        ref = st.lissajous_reference(t, *curve) + offset
        expected = f.compute(memory, state, ref, t, loop.seat)
        assert np.array_equal(loop.out, expected)
        assert np.array_equal(loop.memory, memory)              # the held state is read
        assert row[0] == t and np.array_equal(row[2:2 + 2 * n], state)
        assert np.array_equal(row[positions], expected[gather]) and row[1] == -1.0
    loop.memory = f.x0.copy()
    loop.memory[:] = np.nan                                     # a broken held state
    assert not loop.tick_row(0.1, state, np.zeros(7 + 2 * n))


def _python(code: str, **env) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=REPO, timeout=900, env=dict(os.environ, **env))


@pytest.mark.skipif(not jit.ENABLED, reason="already the Python form")
def test_the_stages_pass_as_python():
    """This file's tests again, the stages run as Python (DRAKE_IMP_JIT=0)."""
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                          str(REPO / "tests/test_stages.py"),
                          "-k", "not as_python and not compile and not numba"],
                         capture_output=True, text=True, cwd=REPO, timeout=900,
                         env=dict(os.environ, DRAKE_IMP_JIT="0"))
    assert out.returncode == 0, out.stdout[-3000:]
    assert " passed" in out.stdout and "skipped" not in out.stdout


CASE = """
import numpy as np
from drake_imp.sim.scenario import load_experiment
from drake_imp.sim.simulate import run_case
r = run_case(load_experiment("scenarios/panda_circle.yaml", duration=0.2).cases["proposed"],
             "proposed", implementation="fused")
print(repr(float(np.abs(r["x"]).max())), repr(float(r["x"][-1, 0])))
"""


def test_without_numba_one_line_and_the_python_form():
    """numba not importable (no wheel for the machine): one line, and the run goes on in the
    Python form with the same result (to round-off: libm may round sin/cos otherwise)."""
    gone = _python("import sys; sys.modules['numba'] = None\n" + CASE)
    assert gone.returncode == 0, gone.stderr[-2000:]
    said = [line for line in gone.stderr.splitlines() if line.startswith("drake-imp:")]
    assert len(said) == 1 and "numba is not importable" in said[0], gone.stderr
    assert "Traceback" not in gone.stderr
    here = _python(CASE)
    assert here.returncode == 0, here.stderr[-2000:]
    a, b = (np.array([float(v) for v in out.stdout.split()]) for out in (gone, here))
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_a_stage_that_fails_to_compile_turns_every_stage_to_python():
    """A compile error (here: warm_up's calls raise once, as numba's TypingError would) is
    one line; every stage is then its Python function, and the calls run."""
    code = """
from drake_imp.control import jit, stages as st
calls = []
def work():
    calls.append(jit.ENABLED)
    if len(calls) == 1:
        raise TypeError("a kernel numba cannot type")
    st.mat_vec(__import__("numpy").eye(2), __import__("numpy").ones(2))
jit.warm_up(work)
print(calls, type(st.mat_vec).__name__, type(st.controller_tick).__name__)
"""
    out = _python(code)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split("]")[1].split() == ["function", "function"], out.stdout
    said = [line for line in out.stderr.splitlines() if line.startswith("drake-imp:")]
    assert len(said) == 1 and "a kernel numba cannot type" in said[0], out.stderr
    assert "Traceback" not in out.stderr


@pytest.mark.slow
@pytest.mark.skipif(not jit.ENABLED, reason="the stages are not compiled here")
def test_a_first_compile_is_said_once_and_the_next_run_loads_it(tmp_path):
    """With an empty numba cache the first run compiles and says so in one line (with its
    time); the next process loads the cache and says nothing."""
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    first, second = _python(CASE, **env), _python(CASE, **env)
    for out in (first, second):
        assert out.returncode == 0, out.stderr[-2000:]
    said = [line for line in first.stderr.splitlines() if line.startswith("drake-imp:")]
    assert len(said) == 1 and "compiled" in said[0] and " s (cached" in said[0], first.stderr
    assert "drake-imp:" not in second.stderr, second.stderr
    assert first.stdout == second.stdout


@pytest.mark.skipif(not jit.ENABLED, reason="the stages run as Python here")
def test_first_compiles_inside_one_line_are_said_in_one_line(monkeypatch, capsys):
    """jit.one_line (RobotControl, apps.warm): the first compiles of several warm-ups (the
    controller's, then the robot loop's own call) said once, counting each stage once; a
    warm-up that compiles nothing says nothing; without it, each says its own."""
    def misses(*steps):
        it = iter(steps)
        monkeypatch.setattr(jit, "_misses", lambda: next(it))
    monkeypatch.setattr(jit, "_said", [])
    misses({}, {"a": 1}, {"a": 1}, {"a": 2, "b": 1}, {"a": 2, "b": 1}, {"a": 2, "b": 1})
    with jit.one_line():
        jit.warm_up(lambda: None)
        with jit.one_line():                            # nested: the outer one says it
            jit.warm_up(lambda: None)
        jit.warm_up(lambda: None)
    said = [line for line in capsys.readouterr().err.splitlines() if "drake-imp" in line]
    assert len(said) == 1 and "compiled 2 controller stages in" in said[0], said
    misses({}, {"a": 1}, {"a": 1}, {"a": 2, "b": 1, "c": 1})
    jit.warm_up(lambda: None)
    jit.warm_up(lambda: None)
    said = [line for line in capsys.readouterr().err.splitlines() if "drake-imp" in line]
    assert len(said) == 2 and "compiled 1 controller stage in" in said[0] and \
        "compiled 3 controller stages in" in said[1], said


def test_ctrl_c_in_a_stages_return_is_an_interrupt_not_a_system_error():
    """SIGINT landing in numba's boxing of a returned array (its C code calls the Python
    _numba_unpickle) came out as a SystemError with a traceback (an interrupted run, 2 of 8
    times under load). The CLI's handler puts it off by 2 ms there, and raises it anywhere
    else."""
    import signal
    import time
    from types import SimpleNamespace

    from drake_imp.control import jit
    numba = pytest.importorskip("numba")
    unpickle = numba.core.serialize._numba_unpickle.__code__
    assert jit._in_numbas_boxing(SimpleNamespace(f_code=unpickle))   # numba's own name
    with pytest.raises(KeyboardInterrupt):
        jit.on_interrupt(signal.SIGINT, sys._getframe())
    before = signal.getsignal(signal.SIGINT)
    try:
        assert jit.install_interrupt_guard()
        jit.on_interrupt(signal.SIGINT, SimpleNamespace(f_code=unpickle))     # put off
        with pytest.raises(KeyboardInterrupt):                          # ... and then raised
            time.sleep(5.0)
    finally:
        signal.signal(signal.SIGINT, before)
