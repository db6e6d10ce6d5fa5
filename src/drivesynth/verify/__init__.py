"""drivesynth.verify: closed-loop verification on H_M.

* :mod:`~drivesynth.verify.iso2631`, :mod:`~drivesynth.verify.indices`: the
  ISO 2631-1 weighting and the driveability indices of a trace;
* :mod:`~drivesynth.verify.backlash`: backlash crossings from the event log
  and the once-per-torque-reversal property;
* :mod:`~drivesynth.verify.cases`: campaign expansion (seeds, draws);
* :mod:`~drivesynth.verify.case_run`: one case's run and row, replay;
* :mod:`~drivesynth.verify.sweep`: serial / process-pool / Dask execution;
* :mod:`~drivesynth.verify.verdicts`: requirement verdicts and statistics;
* :mod:`~drivesynth.verify.run`: a whole verification to indices.csv and
  summary.json;
* :mod:`~drivesynth.verify.catalogue`: every index with its unit, meaning and direction;
* :mod:`~drivesynth.verify.evidence`: what a report shows of a case (its replayed trace, crossings,
  energy balance) and the H_m-vs-H_M agreement, as data;
* :mod:`~drivesynth.verify.agreement`: H_m against H_M (Sec. 4.6);
* :mod:`~drivesynth.verify.traces`: indices of a trace read from a file.

Nothing heavy is imported here; the names below load on first use.
"""

from __future__ import annotations

_LAZY = {
    "verify_campaign": "run",
    "Verification": "run",
    "replay_case": "case_run",
    "run_case": "case_run",
    "expand": "cases",
    "case_from_row": "case_run",
    "Context": "cases",
    "run_cases": "sweep",
    "backlash_report": "backlash",
}

__all__ = sorted(_LAZY)


def __getattr__(name):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'drivesynth.verify' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(f"drivesynth.verify.{mod}"), name)
