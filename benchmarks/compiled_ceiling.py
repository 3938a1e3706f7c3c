"""How far a compiled kernel would take the fused tick: an experiment, not the product.

    pip install numba        # not a dependency of drake_imp; this script alone needs it
    python benchmarks/compiled_ceiling.py [--repeats 3]          # the 8-link loop
    python benchmarks/compiled_ceiling.py --robot                # the robot loop's tick

The fused controller's Python math beyond the model quantities (impedance law, task DOB,
unit-vector / boundary-layer ISMC with its integral, joint DOB, posture, actuator, the next
state) rewritten as one numba kernel, for the configuration of the paper's proposed case and
panda_circle's (DOB + ISMC + joint DOB + posture; no limits, driver, monitor or force
awareness), swapped in for FusedController's tick. It computes the same controller to
round-off (it sums in another order; the unit-vector ISMC case amplifies that to 1e-4 m in a
second). The model quantities stay the task model's Python calls into pydrake.

Prints the loop against the floor (benchmarks/floor.py level d) for the fused form with and
without the kernel, in one run; ``--robot``: the robot loop's controller tick
(benchmarks/robot_tick.py, panda_circle) with and without. (No callgrind count: under
valgrind numba's cache misses, so every run compiles the kernel again.)
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

try:
    from numba import njit
except ImportError:                     # the experiment needs it; the product does not
    njit = None

import drake_imp.control.fused as fused  # noqa: E402


def _kernels():
    @njit(cache=True)
    def mv(A, x):
        """A x summed column by column (numba's @ needs scipy's BLAS)."""
        y = np.zeros(A.shape[0])
        for j in range(A.shape[1]):
            xj = x[j]
            for i in range(A.shape[0]):
                y[i] += A[i, j] * xj
        return y

    @njit(cache=True)
    def tick(x, ts, ref, state, M, Minv, Jbar, J, Jdv, bias, g, E, Mi, seat, dmax, phi,
             Ad, Bd, Cd, sd0, sd1, G, off, lo, hi, Aj, Bj, Cj, sj0, sj1, si0, si1, out, n, m):
        stack = np.concatenate((ts, ref))
        u_nom = (g[0] * stack[:m] + g[1] * stack[m:2 * m] + g[2] * stack[2 * m:3 * m]
                 + g[3] * stack[3 * m:4 * m] + stack[4 * m:])
        e_z = mv(E, stack)
        xi = x[si0:si1]
        s2 = e_z[m:] + xi[m:2 * m] + seat[m:2 * m]
        den = max(np.sqrt(np.sum(s2 * s2)), phi)
        u_ismc = np.zeros(m) if den == 0.0 else -dmax * s2 / den
        xd = x[sd0:sd1]
        d_hat = mv(Cd, np.concatenate((xd, ts)))
        u = u_nom + u_ismc - d_hat
        xj = x[sj0:sj1]
        dq = mv(Cj, np.concatenate((xj, state)))
        a0 = mv(Minv, mv(G, np.minimum(np.maximum(state - off, lo), hi))) - dq
        qdd = mv(Jbar, u - Jdv - mv(J, a0)) + a0
        tau = mv(M, qdd) + bias
        k = 0
        for part in (tau, tau, ts, ref, u_nom, u, d_hat, s2, u_ismc, dq, tau, np.zeros(n)):
            out[k:k + part.size] = part
            k += part.size
        nxt = out[k:]
        nxt[si0:si1] = xi + mv(Mi, e_z)
        nxt[sd0:sd1] = mv(Ad, xd) + mv(Bd, np.concatenate((ts, u)))
        nxt[sj0:sj1] = mv(Aj, xj) + mv(Bj, np.concatenate((state, qdd)))
    return tick


def compiled_calc(kernel):
    """A FusedController._calc that calls ``kernel`` after the task model's evaluate."""
    def calc(self, context, output):
        start = context.get_discrete_state(self._start).get_value()
        x = start[1:] if context.get_time() == start[0] else self._mem.Eval(context)
        ref = self._r.Eval(context)
        d = self._task.evaluate(self._x.Eval(context), ref, self._d)
        Ad, Bd, Cd, sd = self._dob
        Aj, Bj, Cj, sj = self._jdob
        Mi, dmax, phi, si = self._ismc
        a = self._act
        kernel(x, d.task_state, ref, d.state, d.M, d.M_inv, d.Jbar, d.J, d.Jdot_v, d.bias,
               np.array(self._gains), self._E, Mi,
               context.get_discrete_state(self._seat).get_value(), dmax, phi, Ad, Bd, Cd,
               sd.start, sd.stop, a._G, a._offset, a._lo, a._hi, Aj, Bj, Cj, sj.start,
               sj.stop, si.start, si.stop, output.get_mutable_value(), self.n, self.m)
    return calc


def loop(repeats: int) -> None:
    from bench_closed_loop import time_closed_loop, time_plant_alone
    from floor import time_floor

    from drake_imp.sim.scenario import load_experiment
    s = load_experiment(REPO / "scenarios/paper_fig2_3.yaml").cases["proposed"]
    python, compiled = fused.FusedController._calc, compiled_calc(_kernels())
    runs = {"plant": [], "floor": [], "fused": [], "fused + kernel": []}
    fused.FusedController._calc = compiled
    time_closed_loop(s, 0.05, "fused")              # compile (or load the cache)
    time_floor(s, 2, 0.05)
    for _ in range(repeats):
        runs["plant"].append(time_plant_alone(s, 2.0))
        runs["floor"].append(time_floor(s, 2, 2.0))
        fused.FusedController._calc = python
        runs["fused"].append(time_closed_loop(s, 2.0, "fused"))
        fused.FusedController._calc = compiled
        runs["fused + kernel"].append(time_closed_loop(s, 2.0, "fused"))
    fused.FusedController._calc = python
    med = {k: statistics.median(v) * 1e3 for k, v in runs.items()}
    print(f"paper's proposed case, us per tick, median of {repeats}:")
    for k, v in med.items():
        print(f"  {k:<16} {v:7.1f}   {v / med['floor']:.2f}x the floor")


def robot() -> None:
    import robot_tick
    utime, q, v = robot_tick.record(1100)
    for label, calc in (("fused", None), ("fused + kernel", compiled_calc(_kernels()))):
        python = fused.FusedController._calc
        if calc is not None:
            fused.FusedController._calc = calc
        robot_tick.replay("fused", utime, q, v, 50)      # compile (or load the cache)
        latency, handle = robot_tick.replay("fused", utime, q, v, 1000)
        fused.FusedController._calc = python
        print(f"{label}: latency p50 {np.percentile(latency, 50) * 1e3:.3f} ms, whole handle "
              f"p50 {np.percentile(handle, 50) * 1e3:.3f} ms")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--robot", action="store_true", help="the robot loop's tick instead")
    a = p.parse_args(argv)
    if njit is None:
        print("compiled_ceiling: needs numba (pip install numba; not a dependency of "
              "drake_imp)", file=sys.stderr)
        return 2
    robot() if a.robot else loop(a.repeats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
