"""A 16-point study: Dask LocalCluster on this machine's cores vs serial, in one process.

    python benchmarks/bench_sweep.py [--duration 2.0] [--workers N]

The study is a 4 x 4 grid (d_max x DOB time constant) of the paper's proposed case, plus its
nominal baseline (identical at every point: run once), so 17 runs. Reports the wall time of
each engine (cluster start-up included and excluded; the study's figures, drawn once on the
client either way, are timed apart), the speed-up, and Dask's overhead per task (1000 no-op
tasks). Writes benchmarks/sweep_results.json (not committed).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from drake_imp.studies.engine import DaskEngine, SerialEngine  # noqa: E402
from drake_imp.studies.sweep import load_study, run_study  # noqa: E402

STUDY = """name: bench16
scenario: {scenario}
cases: [proposed]
duration: {duration}
grid:
  controller.ismc.d_max: [10.0, 25.0, 50.0, 92.0]
  controller.dob.time_constant: [0.002, 0.004, 0.006, 0.008]
"""


def noop(x):
    return x


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=2.0, help="simulated seconds per run")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--json", default=str(REPO / "benchmarks" / "sweep_results.json"))
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "study.yaml"
        f.write_text(STUDY.format(scenario=REPO / "scenarios/paper_fig2_3.yaml",
                                  duration=a.duration))
        study = load_study(f)
        runs = len({t.key for t in study.tasks})
        t0 = time.perf_counter()
        serial = run_study(study, Path(tmp) / "serial", SerialEngine(), figures=False)
        t_serial = time.perf_counter() - t0
        from drake_imp.results.figures import study_figures
        t3 = time.perf_counter()
        study_figures(study, serial.rows, Path(tmp) / "serial")
        t_fig = time.perf_counter() - t3
        t0 = time.perf_counter()
        with DaskEngine(a.workers) as engine:
            t_up = time.perf_counter() - t0
            t1 = time.perf_counter()
            par = run_study(study, Path(tmp) / "dask", engine, figures=False)
            t_par = time.perf_counter() - t1
            t2 = time.perf_counter()
            futures = [engine.client.submit(noop, i, pure=False) for i in range(1000)]
            engine.client.gather(futures)
            overhead = (time.perf_counter() - t2) / 1000
        t_total = t_up + t_par
    assert serial.complete and par.complete
    out = {"runs": runs, "points": len(study.points), "duration_s": a.duration,
           "workers": a.workers, "serial_s": t_serial, "dask_s": t_par,
           "dask_with_startup_s": t_total, "cluster_startup_s": t_up,
           "speedup": t_serial / t_par, "speedup_with_startup": t_serial / t_total,
           "dask_overhead_per_task_ms": overhead * 1e3, "figures_s": t_fig}
    print(f"16-point study ({runs} runs of {a.duration:g} s): serial {t_serial:.1f} s, "
          f"Dask {a.workers} workers {t_par:.1f} s -> speed-up {t_serial / t_par:.2f}x "
          f"({t_serial / t_total:.2f}x with the {t_up:.1f} s cluster start-up); "
          f"Dask overhead {overhead * 1e3:.2f} ms per task; figures {t_fig:.1f} s on top")
    Path(a.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
