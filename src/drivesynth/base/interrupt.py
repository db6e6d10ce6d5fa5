"""Interruption of a command: SIGINT, SIGTERM and SIGHUP as one exception; workers that watch their parent.

:func:`interruptible` (used by :func:`drivesynth.base.errors.run_cli`) turns the first of these signals
into :class:`Interrupted` in the main thread, after sending SIGTERM to this process's worker processes (those
of :mod:`multiprocessing` and its pools, so that whoever waits for them need not wait for their running
tasks).  A repeated signal while the run ends (a second Ctrl-C, ``timeout -s INT``) is ignored, so the cleanup
under way (ending the workers, removing a staged folder) is not cut short; should the cleanup still run 5 s
after the first signal, a repeated signal ends the process at once.  A process forked from this one (a pool
worker) ignores SIGINT and SIGHUP (its parent ends it), dies on SIGTERM, and, through :func:`watch_parent`,
dies with its parent: a killed parent (even by SIGKILL) leaves no worker behind.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator

__all__ = ["SIGNALS", "Interrupted", "held_signals", "ignore_signals", "interruptible", "watch_parent",
           "worker_signals"]

#: The signals that interrupt a command (those this platform has).
SIGNALS: tuple[int, ...] = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))

_PR_SET_PDEATHSIG = 1          # <linux/prctl.h>
_FORCE_AFTER_S = 5.0           # a repeated signal this long after the first ends the process at once


class Interrupted(KeyboardInterrupt):
    """The run was interrupted by signal ``signum``; ``note`` says what became of its output."""

    def __init__(self, signum: int, note: str = ""):
        super().__init__(signum)
        self.signum = int(signum)
        self.note = note

    @property
    def exit_code(self) -> int:
        """The shell's status for a death by this signal: 128 + the signal number (130, 143, 129)."""
        return 128 + self.signum


_state: dict = {"pid": None, "first": None, "signum": None, "forking": None, "hooked": False}


def _handler(signum, frame) -> None:
    if os.getpid() != _state["pid"]:
        # a forked worker that kept the handler: its parent ends it; SIGTERM ends it now
        if signum == getattr(signal, "SIGTERM", None):
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
        return
    if _state["signum"] is None:
        _state["signum"], _state["first"] = signum, time.monotonic()
        for p in multiprocessing.active_children():      # pool workers: their running tasks are not awaited
            p.terminate()
        raise Interrupted(signum)
    if time.monotonic() - _state["first"] >= _FORCE_AFTER_S:
        os.write(2, b"drivesynth: interrupted; ending at once\n")
        os._exit(128 + _state["signum"])


def _before_fork() -> None:
    _state["forking"] = os.getpid()


def _after_fork_child() -> None:
    if _state["pid"] is not None:
        watch_parent(_state["forking"])


@contextlib.contextmanager
def interruptible() -> Iterator[None]:
    """For the block: SIGINT, SIGTERM and SIGHUP raise :class:`Interrupted` (once) in the main thread.

    Every process forked from this one meanwhile watches its parent (:func:`watch_parent`).  The previous
    handlers are restored after the block, unless it ended by an exception (the process is taken to be
ending: a repeated signal stays ignored).  Outside the main thread it does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in SIGNALS}
    _state.update(pid=os.getpid(), first=None, signum=None)
    if not _state["hooked"] and hasattr(os, "register_at_fork"):
        os.register_at_fork(before=_before_fork, after_in_child=_after_fork_child)
        _state["hooked"] = True
    for s in SIGNALS:
        signal.signal(s, _handler)
    yield
    # not restored after an interruption (the exception skips this): a repeated signal while the process
    # ends (joining threads at exit) is still ignored rather than killing it by the default action
    for s, h in old.items():
        signal.signal(s, h if h is not None else signal.SIG_DFL)
    _state["pid"] = None


def worker_signals() -> None:
    """In a pool worker: ignore SIGINT and SIGHUP (the parent ends its workers), die on SIGTERM, watch the parent."""
    for name, action in (("SIGINT", signal.SIG_IGN), ("SIGHUP", signal.SIG_IGN), ("SIGTERM", signal.SIG_DFL)):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), action)
    watch_parent()


def _pdeathsig(sig: int) -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _poll_parent(ppid: int) -> None:
    while os.getppid() == ppid:
        time.sleep(0.5)
    os.kill(os.getpid(), getattr(signal, "SIGKILL", signal.SIGTERM))


_watching: dict = {"pid": None}


def watch_parent(parent_pid: int | None = None) -> None:
    """End this process (SIGKILL) when its parent dies.

    On Linux the kernel does it (``prctl(PR_SET_PDEATHSIG)``); elsewhere a daemon thread polls
    ``os.getppid()`` every 0.5 s.  Calling it again in the same process does nothing more.

    Parameters
    ----------
    parent_pid : int, optional
        The parent's pid as the parent saw it before forking (default: ``os.getppid()`` now); when the
        parent has already died this process ends at once.
    """
    if _watching["pid"] == os.getpid():
        return
    _watching["pid"] = os.getpid()
    ppid = os.getppid() if parent_pid is None else parent_pid
    if _pdeathsig(getattr(signal, "SIGKILL", 9)):
        if os.getppid() != ppid:          # the parent died before the kernel watched it
            os._exit(1)
        return
    threading.Thread(target=_poll_parent, args=(ppid,), daemon=True, name="drivesynth-parent-watch").start()


def ignore_signals() -> None:
    """Ignore :data:`SIGNALS` from now on (a process that is ending after an interruption).

    Python resets its own handlers to the default action while the interpreter shuts down, so a repeated
    Ctrl-C at that moment would kill the process by SIGINT; an ignored signal stays ignored.
    """
    if threading.current_thread() is threading.main_thread():
        for s in SIGNALS:
            signal.signal(s, signal.SIG_IGN)


@contextlib.contextmanager
def held_signals() -> Iterator[None]:
    """Hold back :data:`SIGNALS` for the block (a rename pair, a cleanup); they are delivered after it.

    Does nothing where signals cannot be blocked (no ``pthread_sigmask``).
    """
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
