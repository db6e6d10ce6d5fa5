"""Running many cases: serially, on a local process pool, or on a Dask cluster.

All three run the same pure function (:func:`drivesynth.verify.case_run.run_case`)
on the same :class:`~drivesynth.verify.cases.Case` objects and return the
rows ordered by case index, so the results are bit-identical whichever way
they ran (the seeds travel with the cases; nothing depends on which worker
ran what or in which order).

* ``workers=1``: in this process.
* ``workers=N`` (default: all cores): a ``concurrent.futures``
  ``ProcessPoolExecutor``.  On Linux the pool forks after this process has
  run the first case (or, for a search, warmed the campaign's integrator up:
  :meth:`CaseRunner.ready`), so the workers inherit the compiled simulator instead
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
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, CancelledError, ProcessPoolExecutor, wait
from concurrent.futures import process as _cf_process

from drivesynth.base.errors import InputError
from drivesynth.base.interrupt import worker_signals
from drivesynth.base.parallel import default_workers, start_method
from drivesynth.sim.simulate import simulate
from drivesynth.spec import default_vehicle_path, load_scenario, load_vehicle, scenario_path
from drivesynth.verify.case_run import run_case
from drivesynth.verify.cases import Case, Context

_WORKER_CTX: Context | None = None
#: How often [s] a wait for the pool's chunks looks whether the runner was closed meanwhile.
WAIT_POLL_S = 0.25
#: The most cases one chunk (one hand-over to a worker) holds.
CHUNK_MAX = 32


def _chunks(seq: Sequence, workers: int) -> list[list]:
    """Guided chunks: each about an eighth of what is left per worker (at most :data:`CHUNK_MAX` cases), so
    that the chunks shrink towards the end and the workers finish together, while the first ones are long
    enough that the hand-over costs little."""
    out, i, n, w = [], 0, len(seq), 8 * max(1, workers)
    while i < n:
        size = max(1, min(CHUNK_MAX, math.ceil((n - i) / w)))
        out.append(list(seq[i:i + size]))
        i += size
    return out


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
    terminal.  ``on_row``: called with each row as its chunk finishes.
    """
    cases = list(cases)
    bar = Progress(len(cases), progress)
    on_rows = None if on_row is None else (lambda part: [on_row(r) for r in part])
    try:
        with CaseRunner(ctx, workers, scheduler, client) as runner:
            return runner.run(cases, bar.update, on_rows)
    finally:
        bar.close()


class CaseRunner:
    """Where many batches of cases of one context run: one local pool or one Dask connection for all of them.

    ``run_cases`` makes one for its cases; a search that runs hundreds of small batches (a DE generation, a
    CMA-ES population) keeps one open, so that the pool starts once (after the first case has warmed the
    simulator up in this process) instead of once per batch.  The rows are those of
    :func:`~drivesynth.verify.case_run.run_case`, however and wherever they ran.

        with CaseRunner(ctx, workers=2) as runner:
            rows = runner.run(cases)

    Parameters
    ----------
    ctx : Context
        The vehicle, scenarios and controllers every case refers to.
    workers : int, optional
        Local worker processes (None: all cores; 1: in this process).
    scheduler : str, optional
        A Dask scheduler's address (instead of the local pool).
    client : dask.distributed.Client, optional
        An existing Dask client (not closed on exit).
    """

    def __init__(self, ctx: Context, workers: int | None = None, scheduler: str | None = None, client=None):
        if workers is not None and workers < 1:
            raise InputError(f"--workers {workers}: must be >= 1; fix: give a positive number of worker processes")
        self.ctx = ctx
        self.workers = default_workers() if workers is None else int(workers)
        self.scheduler, self.client = scheduler, client
        self._own_client = False
        self._ctx_future = None
        self._pool: ProcessPoolExecutor | None = None
        self._warm = False
        self._lock = threading.Lock()     # pool start and scatter, when several threads share the runner
        self._closed = False

    def __enter__(self) -> CaseRunner:
        if self.scheduler is not None and self.client is None:
            self.client = connect(self.scheduler)
            self._own_client = True
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(abort=exc_type is not None)

    def parallelism(self) -> int:
        """How many cases run at once: the local workers, or the Dask cluster's workers."""
        if self.client is not None:
            return max(1, len(self.client.scheduler_info().get("workers", {})))
        return max(1, self.workers)

    def ready(self) -> None:
        """Start the local workers now, from this thread: before other threads share the runner (a pool
        started by one of several live threads could not fork safely).  It warms the simulator up in this
        process first, so that the forked workers inherit it; nothing to do serially or on Dask."""
        if self.client is not None or self.workers <= 1:
            return
        with self._lock:
            if self._pool is not None:
                return
            if not self._warm:
                warm_integrators((self.ctx.method,))
                self._warm = True
            self._start_pool()
            self._pool.submit(int).result()     # the first task launches every worker process

    def _start_pool(self) -> None:
        mp = multiprocessing.get_context(start_method())
        self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=mp, initializer=_init_worker,
                                         initargs=(self.ctx,))

    def close(self, abort: bool = False) -> None:
        """End the pool (at once when ``abort``: pending work cancelled, workers ended) and an own Dask client.
        A closed runner runs nothing more: a thread still holding it gets :class:`RunnerClosed`."""
        self._closed = True
        if self._pool is not None:
            if abort:
                _end_pool(self._pool)
            else:
                self._pool.shutdown()
            self._pool = None
        if self.client is not None:
            if self._ctx_future is not None and abort:
                try:
                    self.client.cancel([self._ctx_future])
                except Exception:  # noqa: BLE001 - a lost connection must not hide the reason for aborting
                    pass
            if self._own_client:
                self.client.close()
                self.client = None
        self._ctx_future = None

    def run(self, cases: Sequence[Case], on_progress: Callable[[int], None] | None = None,
            on_rows: Callable[[list[dict]], None] | None = None) -> list[dict]:
        """The rows of ``cases``, ordered by case index.

        Parameters
        ----------
        cases : sequence of Case
        on_progress : callable, optional
            Called with the number of cases of each finished chunk.
        on_rows : callable, optional
            Called with the rows of each finished chunk, as they come (e.g. to keep them on disk).

        Returns
        -------
        list of dict
        """
        cases = list(cases)
        if self._closed:
            raise RunnerClosed("the runner is closed")
        report = _reporter(on_progress, on_rows)
        if self.client is not None:
            rows = self._run_dask(cases, report)
        else:
            rows = self._run_local(cases, report)
        rows.sort(key=lambda r: r["case"])
        return rows

    def _run_local(self, cases: list[Case], report: Callable[[list[dict]], None]) -> list[dict]:
        rows: list[dict] = []
        if not cases:
            return rows
        if self.workers <= 1 or (self._pool is None and len(cases) <= 2):
            for c in cases:
                rows.append(run_case(c, self.ctx).row)
                report(rows[-1:])
            self._warm = True
            return rows
        rest = cases
        if not self._warm:
            # warm up here (loads / compiles the simulator once), then fork
            rows.append(run_case(cases[0], self.ctx).row)
            report(rows[-1:])
            self._warm = True
            rest = cases[1:]
        with self._lock:
            if self._closed:
                raise RunnerClosed("the runner is closed")
            if self._pool is None:
                self._start_pool()
            pool = self._pool
        pending = {pool.submit(run_chunk, ch) for ch in _chunks(rest, self.workers)}
        while pending:
            # (not as_completed: a pool shut down with cancel_futures leaves its futures cancelled without
            # waking their waiters, and a thread of a search would wait for ever)
            done, pending = wait(pending, timeout=WAIT_POLL_S, return_when=FIRST_COMPLETED)
            for f in done:
                part = f.result()
                rows.extend(part)
                report(part)
            if self._closed or any(f.cancelled() for f in pending):
                raise CancelledError("the runner was closed while its cases ran")
        return rows

    def _run_dask(self, cases: list[Case], report: Callable[[list[dict]], None]) -> list[dict]:
        distributed = _dask()
        client = self.client
        with self._lock:
            if self._ctx_future is None:
                self._ctx_future = client.scatter(self.ctx, broadcast=True, hash=False)  # a fresh key: no race
        nworkers = max(1, len(client.scheduler_info().get("workers", {})))
        futs = [client.submit(run_chunk, ch, self._ctx_future, pure=False) for ch in _chunks(cases, nworkers)]
        rows: list[dict] = []
        try:
            for f in distributed.as_completed(futs):
                part = f.result()
                rows.extend(part)
                report(part)
        except BaseException:
            client.cancel(futs)          # nothing left running on the cluster for this run
            raise
        return rows


class RunnerClosed(RuntimeError):
    """A batch given to a :class:`CaseRunner` after it was closed (a search thread that outlived its runner)."""


def _dask():
    try:
        from dask import distributed  # noqa: PLC0415
    except ImportError:
        raise InputError("--scheduler: dask.distributed is not installed; fix: pip install 'drivesynth[dask]' "
                         "(or dask[distributed])") from None
    return distributed


def _reporter(on_progress: Callable[[int], None] | None,
              on_rows: Callable[[list[dict]], None] | None) -> Callable[[list[dict]], None]:
    """One callback for a finished chunk's rows: keep them (``on_rows``), then count them (``on_progress``)."""
    def report(part: list[dict]) -> None:
        if on_rows is not None:
            on_rows(part)
        if on_progress is not None:
            on_progress(len(part))
    return report


def connect(scheduler: str):
    """A ``dask.distributed.Client`` of the scheduler at ``scheduler`` (an InputError when none answers there).

    Parameters
    ----------
    scheduler : str
        The address, e.g. ``tcp://127.0.0.1:8786``.

    Returns
    -------
    dask.distributed.Client
    """
    distributed = _dask()
    _probe(scheduler)
    try:
        return distributed.Client(scheduler, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"--scheduler {scheduler}: cannot connect ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else ''}); fix: start a scheduler there "
                         "(dask scheduler) or check the address, e.g. tcp://127.0.0.1:8786") from None


#: Seconds a scheduler has to answer the probe of :func:`connect`.
PROBE_TIMEOUT_S = 10.0


def _probe(scheduler: str, timeout: float = PROBE_TIMEOUT_S) -> None:
    """Ask the server at ``scheduler`` who it is, and refuse it unless a Dask scheduler answers in time.

    ``distributed.Client`` waits forever on a server that accepts the connection and then says nothing
    in Dask's protocol (an HTTP server, say), or misreads its reply as a frame of exabytes; a one-message
    exchange under a deadline tells the two apart first.
    """
    import asyncio  # noqa: PLC0415 - the probe's event loop, only for --scheduler

    from distributed.comm import connect as comm_connect  # noqa: PLC0415 - with the dask extra only

    fix = "fix: give the address of a Dask scheduler (dask scheduler prints it), e.g. tcp://127.0.0.1:8786"

    async def ask():
        comm = await comm_connect(scheduler, timeout=timeout)
        try:
            await comm.write({"op": "identity"})
            return await comm.read()
        finally:
            comm.abort()

    try:
        reply = asyncio.run(asyncio.wait_for(ask(), timeout))
    except TimeoutError:
        raise InputError(f"--scheduler {scheduler}: no answer in the Dask protocol within {timeout:g} s; "
                         f"{fix}") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"--scheduler {scheduler}: cannot connect ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else ''}); {fix}") from None
    except Exception as exc:  # noqa: BLE001 - whatever a foreign server's bytes make of Dask's decoder
        raise InputError(f"--scheduler {scheduler}: the server there is not a Dask scheduler "
                         f"({type(exc).__name__}); {fix}") from None
    if not (isinstance(reply, dict) and reply.get("type") == "Scheduler"):
        raise InputError(f"--scheduler {scheduler}: the server there is not a Dask scheduler; {fix}")


def warm_dask(client) -> None:
    """Load (or compile) the simulator on every Dask worker."""
    client.run(warm_integrators)


def warm_integrators(methods: Sequence[str] = ("exact", "fast")) -> bool:
    """Load (or compile) H_M's integrators ``methods`` in this process: before a fork, so that the children
    inherit them instead of each loading or compiling them."""
    veh, scen = load_vehicle(default_vehicle_path()), load_scenario(scenario_path("tip_in_2nd"))
    for method in methods:
        simulate(veh, scen, method=method)
    return True


__all__ = ["CaseRunner", "Progress", "RunnerClosed", "connect", "default_workers", "run_cases", "run_chunk",
           "warm_dask", "warm_integrators"]
