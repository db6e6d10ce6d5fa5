"""Running many cases: serially, on a local process pool, or on a Dask cluster.

All three run the same pure function (:func:`drivesynth.verify.cases.run_case`)
on the same :class:`~drivesynth.verify.cases.Case` objects and return the
rows ordered by case index, so the results are bit-identical whichever way
they ran (the seeds travel with the cases; nothing depends on which worker
ran what or in which order).

* ``workers=1``: in this process.
* ``workers=N`` (default: all cores): a ``concurrent.futures``
  ``ProcessPoolExecutor``.  On Linux the pool forks after this process has
  run the first case, so the workers inherit the compiled simulator instead
  of each loading (or, on a cold cache, compiling) it; when other threads are
  alive (forking them is unsafe) it spawns instead.
* ``scheduler="tcp://host:8786"``: ``dask.distributed`` (install the ``dask``
  extra).  The context (vehicle, scenarios, controllers) is scattered once
  to every worker; cases go in chunks.

A progress bar is drawn on stderr when stderr is a terminal, nothing
otherwise.

An interruption (:class:`KeyboardInterrupt`, which the CLI raises for SIGINT,
SIGTERM and SIGHUP) cancels the pending work and ends every worker before it
propagates: local workers are terminated (killed if they do not end within
2 s), Dask futures are cancelled.  Local workers ignore SIGINT and SIGHUP
(their parent ends them) and die with their parent
(:func:`drivesynth.base.interrupt.watch_parent`).
"""

from __future__ import annotations

import math
import multiprocessing
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures import process as _cf_process

from drivesynth.base.errors import InputError
from drivesynth.base.interrupt import worker_signals
from drivesynth.base.parallel import default_workers, start_method
from drivesynth.sim.simulate import simulate
from drivesynth.spec import default_vehicle_path, load_scenario, load_vehicle, scenario_path
from drivesynth.verify.cases import Case, Context, run_case

_WORKER_CTX: Context | None = None


def _chunks(seq: Sequence, size: int) -> list[list]:
    return [list(seq[i:i + size]) for i in range(0, len(seq), size)]


def _chunk_size(n: int, workers: int) -> int:
    # about 8 chunks per worker: enough to balance, few enough to keep overhead low
    return max(1, min(32, math.ceil(n / (8 * max(1, workers)))))


def run_chunk(cases: list[Case], ctx: Context | None = None) -> list[dict]:
    """Rows of a list of cases (in the worker process)."""
    c = ctx if ctx is not None else _WORKER_CTX
    assert c is not None, "worker context not set"
    return [run_case(case, c).row for case in cases]


def _init_worker(ctx: Context) -> None:
    global _WORKER_CTX
    worker_signals()
    _WORKER_CTX = ctx


def _end_pool(ex: ProcessPoolExecutor, grace_s: float = 2.0) -> None:
    """Cancel the pool's pending work and end its workers now (terminate, then kill after ``grace_s``)."""
    # the executor's own record of its worker processes (a private attribute of the standard library: there
    # is no public way to end a pool's workers without waiting for their running tasks)
    procs = list((getattr(ex, "_processes", None) or {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + grace_s
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join(1.0)
    # the pool's manager thread ends once its workers are gone; the standard library's exit hook would
    # still wake it through a pipe it has closed by then ("Exception ignored ... Bad file descriptor" at
    # exit), so it is waited for and taken off that hook's list (private to concurrent.futures as well)
    thread = getattr(ex, "_executor_manager_thread", None)
    if thread is not None:
        thread.join(grace_s)
        if not thread.is_alive():
            _cf_process._threads_wakeups.pop(thread, None)


class Progress:
    """A one-line progress bar on stderr, drawn only on a terminal."""

    def __init__(self, total: int, enabled: bool | None = None, label: str = "cases", stream=None):
        self.total = total
        self.done = 0
        self.stream = stream or sys.stderr
        self.enabled = (self.stream.isatty() if enabled is None else enabled) and total > 0
        self.t0 = time.perf_counter()
        self.label = label
        self._last = 0.0

    def update(self, k: int = 1) -> None:
        self.done += k
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < 0.1 and self.done < self.total:
            return
        self._last = now
        frac = self.done / self.total
        width = 30
        bar = "#" * int(round(frac * width))
        rate = self.done / max(now - self.t0, 1e-9)
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        self.stream.write(f"\r[{bar:<{width}}] {self.done}/{self.total} {self.label}  {rate:.1f}/s  eta {eta:.0f} s ")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def run_cases(cases: Sequence[Case], ctx: Context, workers: int | None = None, scheduler: str | None = None,
              progress: bool | None = None, client=None, on_row: Callable[[dict], None] | None = None) -> list[dict]:
    """Rows of all ``cases``, ordered by case index (see the module docstring).

    ``client``: an existing ``dask.distributed.Client`` (used instead of
    connecting to ``scheduler``).  ``progress``: None draws a bar only on a
    terminal.
    """
    cases = list(cases)
    if workers is not None and workers < 1:
        raise InputError(f"--workers {workers}: must be >= 1; fix: give a positive number of worker processes")
    bar = Progress(len(cases), progress)
    try:
        if scheduler is not None or client is not None:
            rows = _run_dask(cases, ctx, scheduler, client, bar)
        else:
            n = default_workers() if workers is None else int(workers)
            rows = _run_local(cases, ctx, n, bar)
    finally:
        bar.close()
    rows.sort(key=lambda r: r["case"])
    return rows


def _run_local(cases: list[Case], ctx: Context, workers: int, bar: Progress) -> list[dict]:
    if not cases:
        return []
    rows: list[dict] = []
    if workers <= 1 or len(cases) <= 2:
        for c in cases:
            rows.append(run_case(c, ctx).row)
            bar.update()
        return rows
    # warm up here (loads / compiles the simulator once), then fork
    rows.append(run_case(cases[0], ctx).row)
    bar.update()
    rest = cases[1:]
    mp = multiprocessing.get_context(start_method())
    size = _chunk_size(len(rest), workers)
    ex = ProcessPoolExecutor(max_workers=min(workers, len(rest)), mp_context=mp, initializer=_init_worker,
                             initargs=(ctx,))
    try:
        futs = {ex.submit(run_chunk, ch): len(ch) for ch in _chunks(rest, size)}
        for f in as_completed(futs):
            rows.extend(f.result())
            bar.update(futs[f])
    except BaseException:
        _end_pool(ex)
        raise
    ex.shutdown()
    return rows


def _dask():
    try:
        from dask import distributed  # noqa: PLC0415
    except ImportError:
        raise InputError("--scheduler: dask.distributed is not installed; fix: pip install 'drivesynth[dask]' "
                         "(or dask[distributed])") from None
    return distributed


def _run_dask(cases: list[Case], ctx: Context, scheduler: str | None, client, bar: Progress) -> list[dict]:
    distributed = _dask()
    own = client is None
    if own:
        try:
            client = distributed.Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(f"--scheduler {scheduler}: cannot connect ({type(exc).__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else ''}); fix: start a scheduler there "
                             "(dask scheduler) or check the address, e.g. tcp://127.0.0.1:8786") from None
    try:
        nworkers = max(1, len(client.scheduler_info().get("workers", {})))
        ctx_f = client.scatter(ctx, broadcast=True, hash=False)   # a fresh key: no race with an earlier release
        size = _chunk_size(len(cases), nworkers)
        futs = [client.submit(run_chunk, ch, ctx_f, pure=False) for ch in _chunks(cases, size)]
        rows: list[dict] = []
        try:
            for f in distributed.as_completed(futs):
                part = f.result()
                rows.extend(part)
                bar.update(len(part))
        except BaseException:
            client.cancel(futs + [ctx_f])          # nothing left running on the cluster for this run
            raise
        return rows
    finally:
        if own:
            client.close()


def warm_dask(client) -> None:
    """Load (or compile) the simulator on every Dask worker."""
    client.run(_warm)


def _warm() -> bool:
    simulate(load_vehicle(default_vehicle_path()), load_scenario(scenario_path("tip_in_2nd")))
    return True


__all__ = ["Progress", "default_workers", "run_cases", "run_chunk", "warm_dask"]
