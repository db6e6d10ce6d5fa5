"""The process pool that runs the report's simulations (replays, H_m comparison), or the stand-in that
runs them at once.

The pool forks (its workers start warm: they inherit the compiled simulator and whatever the parent has
loaded), and every task is a module-level function of explicit, picklable arguments: nothing a task needs
is passed through module state.
"""

from __future__ import annotations

import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor

from drivesynth.base.parallel import default_workers, start_method

__all__ = ["Done", "Failed", "fork_pool", "run_now", "submitter"]


class Done:
    """A finished "future": the value of a task run at once, without a pool."""

    def __init__(self, value):
        self._v = value

    def result(self):
        """The task's value."""
        return self._v


class Failed:
    """A failed "future": a task run at once that raised; :meth:`result` raises it, as a pool's future does."""

    def __init__(self, exc: Exception):
        self._exc = exc

    def result(self):
        """Raise the task's exception."""
        raise self._exc


def run_now(fn, *args) -> Done | Failed:
    """Run ``fn(*args)`` here; its value or its error (an ``Exception``) comes out of ``.result()``."""
    try:
        return Done(fn(*args))
    except Exception as exc:  # noqa: BLE001 - re-raised by result(), where a pool's future would raise it
        return Failed(exc)


def fork_pool(workers: int | None, n_tasks: int) -> ProcessPoolExecutor | None:
    """A fork-based process pool for the report's simulations, or None.

    Parameters
    ----------
    workers : int or None
        Processes (None: all cores).
    n_tasks : int
        Tasks to come (no more workers than tasks).

    Returns
    -------
    ProcessPoolExecutor or None
        None for one worker, one task, or no safe fork (not available, or other threads alive in this
        process: the sweep's own rule).
    """
    n = min(default_workers() if workers is None else int(workers), n_tasks)
    if n <= 1 or start_method() != "fork":
        return None
    return ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("fork"))


def submitter(pool):
    """``submit(fn, *args)`` -> an object with ``.result()``: on the pool, or called at once without one."""
    if pool is None:
        return run_now
    return pool.submit
