"""The controller's compiled stages: numba's ``njit`` (nopython, its cache on disk) where it
works, the same source run as Python where it does not.

    DRAKE_IMP_JIT=0        the stages as Python (debugging, coverage); so does
    NUMBA_DISABLE_JIT=1    numba's own switch

Without numba (no wheel for the machine), or where a stage fails to compile, one line says
so and the run goes on in the Python form; never a traceback. The first compile on a machine
says so in one line (``warm_up``); later processes load the compiled code from the cache.
Every stage is a function of arrays and scalars only (no None: absent parts are flags and
empty arrays), so that it is the same function compiled and as Python.
"""
from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager
from typing import Callable, Dict, List

_STAGES: Dict[str, Dict[str, Callable]] = {}    # module -> {name: python function}
_said: List[str] = []

try:                                            # the package's dependency; still optional
    import numba as _numba  # at run time (a machine without a wheel)
except Exception as e:  # noqa: BLE001 - ImportError, or a broken llvmlite
    _numba = None
    _IMPORT_ERROR = f"{type(e).__name__}: {e}"
else:
    _IMPORT_ERROR = ""

#: Whether the stages are compiled (False: run as Python, by choice or by necessity).
ENABLED = (_numba is not None and os.environ.get("DRAKE_IMP_JIT", "1").strip().lower()
           not in ("0", "off", "false", "no")
           and os.environ.get("NUMBA_DISABLE_JIT", "0").strip() in ("", "0"))


def say(message: str) -> None:
    """One line on stderr, once per message."""
    if message not in _said:
        _said.append(message)
        print(f"drake-imp: {message}", file=sys.stderr, flush=True)


def stage(fn: Callable = None, *, inline: bool = False) -> Callable:
    """The decorator of a stage: ``njit(cache=True)`` when ENABLED, else ``fn`` itself. The
    Python function stays registered, so that ``fall_back`` can put it back. ``inline``: a
    small helper (a view, a product, a concatenation) compiled into each stage that calls
    it (numba's inline="always"), so that the reference counts of the arrays it takes and
    returns are pruned there: the fr3_circle tick 9.8 -> 8.3 us, for 26 s more of a first
    compile (measured)."""
    if fn is None:
        return lambda f: stage(f, inline=inline)
    _STAGES.setdefault(fn.__module__, {})[fn.__name__] = fn
    if not ENABLED:
        return fn
    if inline:
        return _numba.njit(cache=True, error_model="numpy", inline="always")(fn)
    return _numba.njit(cache=True, error_model="numpy")(fn)


def fall_back(why: str) -> None:
    """Every stage back to its Python form (in the modules' namespaces, where the stages
    call each other and the callers look them up), with one line naming ``why``."""
    global ENABLED
    if ENABLED:
        say(f"the controller's compiled stages are off ({why}); they run as Python")
    ENABLED = False
    for module, fns in _STAGES.items():
        ns = vars(sys.modules[module])
        for name, fn in fns.items():
            ns[name] = fn


def warm_up(calls: Callable[[], None]) -> None:
    """Run ``calls`` (each stage once, at the shapes of a case) before the first tick: a
    first compile is said in one line with its time, a failure to compile turns the stages
    to Python (``fall_back``)."""
    if not ENABLED:
        if _numba is None and os.environ.get("DRAKE_IMP_JIT", "1") != "0":
            say(f"numba is not importable ({_IMPORT_ERROR}); the controller's stages run as "
                f"Python")
        return
    t0 = time.perf_counter()
    before = _misses()
    try:
        calls()
    except Exception as e:  # noqa: BLE001 - numba's TypingError, LoweringError, ...
        fall_back(f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
        calls()
        return
    after = _misses()
    compiled = {name for name, k in after.items() if k > before.get(name, 0)}
    if _report is not None:                     # inside one_line: said at its end
        _report[0].update(compiled)
        _report[1] += time.perf_counter() - t0 if compiled else 0.0
    elif compiled:
        _say_compiled(len(compiled), time.perf_counter() - t0)


def _say_compiled(count: int, seconds: float) -> None:
    say(f"compiled {count} controller stage{'s' if count > 1 else ''} in {seconds:.1f} s "
        f"(cached: the next run loads them)")


_report = None                                  # one_line's [stages compiled, seconds]


@contextmanager
def one_line():
    """The first compiles of every warm_up inside said in one line at its end (a tool that
    warms several forms, a robot loop that warms its controller and then its own call)."""
    global _report
    if _report is not None:                     # nested: the outer one says it
        yield
        return
    _report = [set(), 0.0]
    try:
        yield
    finally:
        compiled, seconds = _report
        _report = None
        if compiled:
            _say_compiled(len(compiled), seconds)


def _in_numbas_boxing(frame) -> bool:
    """Whether ``frame`` is numba's ``_numba_unpickle``: the Python function its C code calls
    while it boxes an array a compiled stage returns. An exception raised there (Ctrl-C's
    KeyboardInterrupt) is lost by that C code and surfaces as a SystemError."""
    code = getattr(frame, "f_code", None)
    return code is not None and code.co_name == "_numba_unpickle" and \
        code.co_filename.replace("\\", "/").endswith("numba/core/serialize.py")


def on_interrupt(signum, frame) -> None:
    """SIGINT's handler (install_interrupt_guard): KeyboardInterrupt, as Python's own, but
    not inside numba's boxing of a returned array (_in_numbas_boxing): there the interrupt
    is put off by 2 ms (a timer thread raises the signal again, ``_thread.interrupt_main``),
    so that it lands in Python outside numba's C code."""
    if _in_numbas_boxing(frame):
        import _thread
        import threading
        timer = threading.Timer(0.002, _thread.interrupt_main)
        timer.daemon = True
        timer.start()
        return
    raise KeyboardInterrupt


def install_interrupt_guard() -> bool:
    """Ctrl-C during a compiled stage's return is a KeyboardInterrupt, not numba's
    SystemError with a traceback (found in an interrupted ``run`` of the blocks: 2 of 8
    interrupts at random times, under load). Installs on_interrupt as SIGINT's handler where
    Python's own is (the main thread, SIGINT neither ignored nor taken by the caller);
    whether it did."""
    import signal
    import threading
    if threading.current_thread() is not threading.main_thread():
        return False
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        return signal.getsignal(signal.SIGINT) is on_interrupt
    signal.signal(signal.SIGINT, on_interrupt)
    return True


def loads() -> Dict[str, int]:
    """{stage: its compiles and loads from the cache in this process}: a compiled stage's
    first call at a signature is one or the other."""
    out = {}
    for module, fns in _STAGES.items():
        for name in fns:
            stats = getattr(vars(sys.modules[module]).get(name), "stats", None)
            if stats is not None:
                out[f"{module}.{name}"] = sum(stats.cache_misses.values()) + \
                    sum(stats.cache_hits.values())
    return out


def _misses() -> Dict[str, int]:
    """{stage: its compiles in this process (cache misses)}."""
    out = {}
    for module, fns in _STAGES.items():
        for name in fns:
            stats = getattr(vars(sys.modules[module]).get(name), "stats", None)
            if stats is not None:
                out[f"{module}.{name}"] = sum(stats.cache_misses.values())
    return out
