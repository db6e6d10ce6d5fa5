"""The compiled-code cache: the numba decorators used by every compiled piece of H_M and the simulator.

* ``njit_leaf``: small torque laws and table lookups.  ``inline='always'``
  pastes them into their caller at the IR level, so the right-hand side
  makes no calls (and no array reference counting) into them.
* ``njit``: everything bigger (the assembled flow, guards, the integrator).
  Inlining those too made the cold compile take minutes for no measured gain.
  ``njit_inline`` is the same decorator under the name the model's mid-sized
  pieces use.

``cache=True`` keeps the compiled kernel on disk between runs.  numba only
invalidates a cached function when *its own* file changes, not when a helper
it inlined from another file does; so the cache lives in a folder named after
a hash of every compiled source file of the package, and any edit to the model
gets a fresh cache.  ``NUMBA_CACHE_DIR`` set by the user wins.
"""

import hashlib
import os
from pathlib import Path

import numba

__all__ = ["njit", "njit_inline", "njit_leaf"]

_PKG = Path(__file__).resolve().parents[1]


def _source_stamp() -> str:
    h = hashlib.sha256(numba.__version__.encode())
    for sub in ("models/detailed", "sim"):
        for f in sorted((_PKG / sub).glob("*.py")):
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


if not os.environ.get("NUMBA_CACHE_DIR"):
    _base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "drivesynth"
    try:
        _dir = _base / f"numba-{_source_stamp()}"
        _dir.mkdir(parents=True, exist_ok=True)
        numba.config.CACHE_DIR = str(_dir)
    except OSError:  # read-only home: fall back to numba's default (__pycache__)
        pass

njit_leaf = numba.njit(inline="always", cache=True, nogil=True, fastmath=False)
njit = numba.njit(cache=True, nogil=True, fastmath=False)
njit_inline = njit
