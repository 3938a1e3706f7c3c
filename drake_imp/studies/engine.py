"""Where runs execute: in this process (serial), on a Dask LocalCluster, or on a Dask cluster.

Tasks are plain functions of plain data (a resolved scenario as YAML text, not pydrake
objects, which do not pickle); each builds its diagram on the worker. ``submit`` takes other
futures as arguments (the baseline run a case is compared against), like Dask itself.
"""
from __future__ import annotations

import os
from typing import Any, Callable, Iterable, Iterator, List, Optional


class _Done:
    """A finished 'future' of the serial engine (same calls as a Dask future)."""

    def __init__(self, key: str, value: Any = None, error: Optional[BaseException] = None):
        self.key, self._value, self._error = key, value, error

    def result(self) -> Any:
        if self._error is not None:
            raise self._error
        return self._value

    def exception(self):
        return self._error

    @property
    def status(self) -> str:
        return "error" if self._error is not None else "finished"


class SerialEngine:
    """Runs every task at submit time, in this process (``--workers 1``: no Dask at all)."""
    workers = 1
    description = "serial, in-process"

    def submit(self, fn: Callable, *args, key: str, **_) -> _Done:
        args = tuple(a.result() if isinstance(a, _Done) else a for a in args)
        try:
            return _Done(key, fn(*args))
        except KeyboardInterrupt:
            raise
        except BaseException as e:      # noqa: BLE001 - recorded as the task's status
            return _Done(key, error=e)

    def as_completed(self, futures: Iterable[_Done]) -> Iterator[_Done]:
        yield from futures

    def wait_first(self, futures: List[_Done]) -> List[_Done]:
        """The futures that are done (all of them: they ran at submit)."""
        return list(futures)

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class DaskEngine:
    """A distributed.Client: a LocalCluster of ``workers`` single-threaded processes, or an
    existing cluster at ``scheduler`` (``dask scheduler`` + ``dask worker`` on any machines,
    each with drake_imp installed). Tasks of a lost worker are rescheduled by Dask; a task
    whose workers keep dying fails with KilledWorker, which the caller records."""

    def __init__(self, workers: Optional[int] = None, scheduler: Optional[str] = None,
                 retries: int = 1):
        from distributed import Client, LocalCluster
        self.retries = retries
        self._cluster = None
        if scheduler:
            self.client = Client(scheduler, timeout="20s")
            self.description = f"Dask cluster at {scheduler}"
        else:
            n = workers or os.cpu_count() or 1
            # Dask's own log stays off the terminal (CRITICAL only): a task that raises is
            # recorded in the study's CSV with its reason and said once by the command. No
            # dashboard; the scheduler's HTTP server (its health routes, always started) on
            # a free port of localhost: dashboard_address=None had left it on 8787, and two
            # studies at once warned that the port was taken.
            self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                         dashboard_address="127.0.0.1:0",
                                         scheduler_kwargs={"dashboard": False},
                                         silence_logs=50)
            self.client = Client(self._cluster)
            self.description = f"Dask LocalCluster, {n} worker processes"
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})) or 1)
        # Import pydrake and the package on every worker now (about a second each), so the
        # first tasks do not pay it; part of the start-up, like the cluster itself.
        self.client.run(_warm_up)

    def submit(self, fn: Callable, *args, key: str, **_):
        return self.client.submit(fn, *args, key=key, pure=False, retries=self.retries)

    def as_completed(self, futures):
        from distributed import as_completed
        yield from as_completed(list(futures))

    def wait_first(self, futures):
        """Block until at least one of ``futures`` is done; the done ones."""
        from distributed import wait
        return list(wait(list(futures), return_when="FIRST_COMPLETED").done)

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _warm_up() -> bool:
    import importlib
    for module in ("drake_imp.sim.simulate", "drake_imp.results.metrics"):
        importlib.import_module(module)
    return True


def make_engine(workers: Optional[int] = None, scheduler: Optional[str] = None):
    """SerialEngine for ``workers == 1`` (and no scheduler), else a DaskEngine."""
    if scheduler is None and workers == 1:
        return SerialEngine()
    return DaskEngine(workers, scheduler)
