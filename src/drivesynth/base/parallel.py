"""Parallel helpers shared by the sweep and the report: core count and the safe start method."""

from __future__ import annotations

import multiprocessing
import os
import threading

__all__ = ["default_workers", "start_method"]


def default_workers() -> int:
    """The number of cores this process may run on (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover
        return max(1, os.cpu_count() or 1)


def start_method() -> str | None:
    """"fork" when it is available and safe (no other thread alive), else the platform default."""
    if "fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1:
        return "fork"
    return "spawn" if "fork" in multiprocessing.get_all_start_methods() else None
