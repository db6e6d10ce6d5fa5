"""The case cache that lets an interrupted verification resume where it stopped.

While a verification runs, every finished case's row is appended to ``.<DIR name>.cases/rows.jsonl``
beside its output folder DIR (one JSON object per line, flushed per chunk of cases), under a key that
names everything a row depends on: the campaign's, vehicle's, scenarios' and gain files' content
hashes, the seed, the cap on cases and the code (a hash of every source file of the installed package).
``drivesynth verify ... --resume`` reads the rows of the same key back and runs only the cases that are
missing; a row read back is the row that was written (JSON keeps Python floats exactly, NaN included),
so the results are the bytes an uninterrupted run writes.  A completed verification removes the cache;
a run without ``--resume`` starts a new one.  The worst-case search is not cached: it is deterministic and
runs again.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

from drivesynth.spec.campaign import Campaign

__all__ = ["CaseCache", "cache_key", "code_hash"]


@lru_cache(maxsize=1)
def code_hash() -> str:
    """The sha256 of every Python source file of the installed drivesynth package (path and bytes)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def _file_hash(path) -> str:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return "-"


def cache_key(camp: Campaign, max_cases: int) -> str:
    """The key of a campaign's cached rows (see the module docstring).

    Parameters
    ----------
    camp : Campaign
        The resolved campaign.
    max_cases : int
        The cap on cases (part of the run's definition).

    Returns
    -------
    str
        A sha256 hex digest.
    """
    parts = {
        "campaign": camp.spec_hash, "seed": camp.seed, "max_cases": int(max_cases),
        "vehicle": camp.vehicle.spec_hash,
        "scenarios": {k: getattr(s, "spec_hash", None) for k, s in sorted(camp.scenario_specs.items())},
        "gains": {k: _file_hash(g.get("_path")) for k, g in sorted(camp.gains.items())},
        "code": code_hash(),
    }
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


def _plain(x):
    if hasattr(x, "item"):          # numpy scalars
        return x.item()
    raise TypeError(f"not JSON: {type(x).__name__}")


class CaseCache:
    """The rows of one campaign run, kept beside its output folder until the verification completes.

    Parameters
    ----------
    out_dir : Path
        The verification's output folder.
    key : str
        :func:`cache_key`.
    resume : bool
        Read the rows a run of the same key left (False: start afresh).
    """

    def __init__(self, out_dir: Path, key: str, resume: bool):
        self.dir = Path(out_dir).parent / f".{Path(out_dir).name}.cases"
        self.key = key
        self.rows: dict[int, dict] = {}
        self.discarded = 0
        self.written = 0
        if resume:
            self._read()
        else:
            self.clear()
        self._fh = None

    @property
    def _rows_path(self) -> Path:
        return self.dir / "rows.jsonl"

    def _read(self) -> None:
        try:
            meta = json.loads((self.dir / "key.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            self.clear()
            return
        if meta.get("key") != self.key:
            self.clear()
            return
        try:
            lines = self._rows_path.read_text(encoding="utf-8").splitlines()
        except OSError:
            lines = []
        for ln in lines:
            try:
                row = json.loads(ln)
                self.rows[int(row["case"])] = row
            except (ValueError, KeyError, TypeError):
                self.discarded += 1          # a line cut short by the interruption: that case runs again

    @property
    def kept(self) -> int:
        """The finished cases on disk (read back and written since)."""
        return len(self.rows) + self.written

    def clear(self) -> None:
        """Remove the cache folder."""
        shutil.rmtree(self.dir, ignore_errors=True)

    def writer(self) -> Callable[[list[dict]], None]:
        """A callable that appends finished rows (flushed to disk per call)."""
        self.dir.mkdir(parents=True, exist_ok=True)
        kp = self.dir / "key.json"
        if not kp.is_file():
            kp.write_text(json.dumps({"key": self.key}) + "\n", encoding="utf-8")
        self._fh = open(self._rows_path, "a", encoding="utf-8")  # noqa: SIM115 - closed by close()

        def write(rows: list[dict]) -> None:
            for r in rows:
                self._fh.write(json.dumps(r, default=_plain) + "\n")
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self.written += len(rows)

        return write

    def close(self) -> None:
        """Close the rows file (the cache stays for a later ``--resume``)."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None
