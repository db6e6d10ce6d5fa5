"""Regression check between two verification summaries (``summary.json`` of ``drivesynth verify``).

    drivesynth regress BASELINE CURRENT [--rtol R] [--atol A]

Compared, index by index:

* every requirement (matched by id): its worst value, in the requirement's
  own direction (``max = X``: lower is better, ``min = X``: higher is
  better), and its verdict (pass -> fail is always a regression);
* every index statistic, per controller: the mean, the median and the bad
  tail (p95 / max when lower is better, p05 / min when higher is better);
* the simulation status counts (fewer ``ok`` runs is a regression).

Direction of an index: the sense of the requirement that names it (so a new
requirement gives its index a direction automatically), otherwise the
index catalogue's (:data:`drivesynth.verify.catalogue.CATALOGUE`, as
:data:`DIRECTIONS`); an index with no direction (a frequency, a count of
events) is reported when it changes but never fails the check.

Tolerance of a comparison: ``atol_index + rtol * |baseline|`` with ``rtol``
(default :data:`RTOL`) and the per-index absolute floor of :data:`ATOL`
(``--atol`` replaces every floor).  A change in the bad direction larger
than the tolerance is a regression, one in the good direction an
improvement, one of an index without a direction a change (listed, never
a failure), anything else is within tolerance.

A figure the baseline has as a number but the current summary has as null,
leaves out, or gives as NaN / infinity is a regression (never within
tolerance).  A requirement, an index or an index's controller that the
baseline has and the current summary lacks is bad input (exit 2) unless
``--allow-removed`` is given (then it is listed as removed).  A malformed
summary (a section of the wrong type, a string where a number belongs, a
non-finite number in the baseline) is bad input naming its JSON path.

Ignored: the ``run`` section (wall time, cases/s, workers), file paths, and
which case is the worst (reported only).  Exit status: 0 no regression,
1 a regression, 2 bad input (one line naming the problem and the fix).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from drivesynth.base.errors import InputError
from drivesynth.verify.catalogue import CATALOGUE

#: Default relative tolerance.
RTOL = 0.02

#: +1: higher is better, -1: lower is better, 0: no direction (the index catalogue's).  Requirements
#: override this table.
DIRECTIONS = {k: info.direction for k, info in CATALOGUE.items()}

#: Absolute tolerance floors per index, in the index's unit (default :data:`ATOL_DEFAULT`).
ATOL = {
    "energy_residual": 1e-8, "response_delay": 0.002, "rise_time": 0.002, "settling_time": 0.02,
    "bl_max_time_in_gap": 0.002, "bl_first_crossing_time": 0.002, "u_saturation": 0.005,
    "damping_ratio": 0.002, "shuffle_frequency_hz": 0.02, "overshoot": 0.005, "first_shuffle_pp_rel": 0.005,
    "manoeuvre_time": 0.002, "omega_e_min": 0.05, "omega_e_min_idle": 5e-4, "clutch_energy": 1.0,
}
ATOL_DEFAULT = 1e-6

#: "changed": beyond the tolerance, but the index has no direction (never a failure).
STATUS_ORDER = ("regressed", "improved", "changed", "within tolerance", "new", "removed")


def _sense_direction(sense: str) -> int:
    return -1 if sense == "max" else +1


def directions(baseline: dict, current: dict) -> dict:
    """Index -> direction: :data:`DIRECTIONS`, overridden by every requirement's sense.

    Parameters
    ----------
    baseline, current : dict
        The two summaries (their requirements: ``max`` gives -1, lower is better; ``min`` +1).

    Returns
    -------
    dict
        Index -> +1 (higher is better), -1 (lower is better) or 0 (no direction).
    """
    d = dict(DIRECTIONS)
    for s in (baseline, current):
        for r in s.get("requirements", []):
            if r.get("index") and r.get("sense") in ("min", "max"):
                d[r["index"]] = _sense_direction(r["sense"])
    return d


@dataclass
class Change:
    """One compared figure: what, where, both values (the index's unit), its direction, tolerance and status."""

    kind: str            # "requirement", "index", "status"
    name: str            # requirement id or index name
    where: str           # controller ("all" for every case) or "-"
    stat: str            # which figure: worst_value, verdict, mean, p95, ...
    baseline: object
    current: object
    direction: int
    tol: float
    status: str          # see STATUS_ORDER

    @property
    def delta(self):
        """current - baseline when both are numbers, else None."""
        if isinstance(self.baseline, (int, float)) and isinstance(self.current, (int, float)):
            return self.current - self.baseline
        return None


def load_summary(path) -> dict:
    """Read a ``summary.json`` of ``drivesynth verify``.

    Parameters
    ----------
    path : path

    Returns
    -------
    dict

    Raises
    ------
    drivesynth.base.errors.InputError
        When the file is missing, not JSON or not a verification summary (one line with the fix).
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: file not found; fix: give the summary.json written by drivesynth verify "
                         "(DIR/summary.json)")
    try:
        s = json.loads(p.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: not JSON ({str(exc).splitlines()[0]}); fix: give the summary.json written by "
                         "drivesynth verify") from None
    if not isinstance(s, dict) or not all(k in s for k in ("campaign", "requirements", "indices")) \
            or not isinstance(s["campaign"], dict) or "name" not in s["campaign"]:
        raise InputError(f"{p}: not a summary.json of drivesynth verify (no campaign / requirements / indices "
                         "sections); fix: give DIR/summary.json from drivesynth verify --out DIR")
    return s


def _num(x):
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else None


_FIX = "fix: give the summary.json written by drivesynth verify"


def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _check_value(x, where: str, path, baseline: bool) -> None:
    """A compared figure: a number or null; in the baseline a finite one."""
    if x is None:
        return
    if not _is_num(x):
        raise InputError(f"{path}: {where} is {type(x).__name__} {json.dumps(x)[:40]}, expected a number or "
                         f"null; {_FIX}")
    if baseline and not math.isfinite(x):
        raise InputError(f"{path}: {where} is {x} in the baseline, expected a finite number or null; fix: "
                         "regenerate the baseline with drivesynth verify (it writes null for a missing value)")


def _check_object(x, where: str, path, what: str = "an object") -> None:
    if not isinstance(x, dict):
        raise InputError(f"{path}: {where} is {type(x).__name__}, expected {what}; {_FIX}")


def _check_stats(stats, where: str, path, baseline: bool) -> None:
    _check_object(stats, where, path, "an object of statistics")
    for s, v in stats.items():
        if s != "by_controller":
            _check_value(v, f"{where}.{s}", path, baseline)


def validate_summary(s: dict, path, baseline: bool = False) -> None:
    """Check the types of the compared sections of a summary (after :func:`load_summary`).

    Parameters
    ----------
    s : dict
        The summary.
    path : path
        Its file (for the messages).
    baseline : bool
        The summary is the baseline: its numbers must also be finite.

    Raises
    ------
    drivesynth.base.errors.InputError
        One line naming the JSON path of the first malformed entry and the fix.
    """
    reqs = s["requirements"]
    if not isinstance(reqs, list):
        raise InputError(f"{path}: requirements is {type(reqs).__name__}, expected a list of objects; {_FIX}")
    seen: dict = {}
    for i, r in enumerate(reqs):
        w = f"requirements[{i}]"
        _check_object(r, w, path)
        rid = r.get("id")
        if not isinstance(rid, str) or not rid:
            raise InputError(f"{path}: {w}.id is {json.dumps(rid)[:40]}, expected a requirement id; {_FIX}")
        if rid in seen:
            raise InputError(f"{path}: {w}.id '{rid}' repeats requirements[{seen[rid]}]; {_FIX}")
        seen[rid] = i
        for k in ("index", "sense", "verdict"):
            if r.get(k) is not None and not isinstance(r[k], str):
                raise InputError(f"{path}: {w}.{k} is {type(r[k]).__name__}, expected a string; {_FIX}")
        if r.get("worst_case") is not None:
            _check_object(r["worst_case"], f"{w}.worst_case", path)
        _check_value(r.get("worst_value"), f"{w}.worst_value", path, baseline)
    _check_object(s["indices"], "indices", path)
    for k, st in s["indices"].items():
        _check_stats(st, f"indices.{k}", path, baseline)
        bc = st.get("by_controller", {})
        _check_object(bc, f"indices.{k}.by_controller", path)
        for c, v in bc.items():
            _check_stats(v, f"indices.{k}.by_controller.{c}", path, baseline)
    sim = s.get("simulation", {})
    _check_object(sim, "simulation", path)
    _check_object(sim.get("status", {}), "simulation.status", path)
    for k, v in sim.get("status", {}).items():
        w = f"simulation.status.{k}"
        if not _is_num(v) or not math.isfinite(v):
            raise InputError(f"{path}: {w} is {json.dumps(v)[:40]}, expected a count of cases; {_FIX}")


def _judge(b, c, direction: int, rtol: float, atol: float) -> tuple[str, float]:
    tol = atol + rtol * abs(b) if b is not None else atol
    if b is not None and (c is None or not math.isfinite(c)):
        # the baseline measured it, the current summary does not: never within tolerance
        return "regressed", tol
    if b is None or c is None:
        # a value that appeared (NaN in the baseline: e.g. no shuffle left to measure a damping ratio on) is
        # listed as a change but not judged: the requirements' own NaN rules judge it
        return "within tolerance", tol
    d = c - b
    if abs(d) <= tol:
        return "within tolerance", tol
    if direction == 0:
        return "changed", tol
    return ("improved" if d * direction > 0 else "regressed"), tol


def compare_summaries(baseline: dict, current: dict, rtol: float | None = None, atol: float | None = None,
                      ) -> list[Change]:
    """Every compared figure as a :class:`Change` (unchanged ones too).

    Parameters
    ----------
    baseline, current : dict
        The two summaries.
    rtol : float, optional
        Relative tolerance (default :data:`RTOL`).
    atol : float, optional
        Absolute tolerance for every index (default: the per-index floors of :data:`ATOL`, in the index's unit).

    Returns
    -------
    list of Change
    """
    rt = RTOL if rtol is None else rtol
    dirs = directions(baseline, current)

    def at(index):
        return ATOL.get(index, ATOL_DEFAULT) if atol is None else atol

    out: list[Change] = []
    # requirements
    breq = {r["id"]: r for r in baseline.get("requirements", [])}
    creq = {r["id"]: r for r in current.get("requirements", [])}
    for rid in list(breq) + [k for k in creq if k not in breq]:
        b, c = breq.get(rid), creq.get(rid)
        if b is None or c is None:
            out.append(Change("requirement", rid, "-", "verdict", b and b.get("verdict"), c and c.get("verdict"),
                              0, 0.0, "new" if b is None else "removed"))
            continue
        vb, vc = b.get("verdict"), c.get("verdict")
        st = "regressed" if (vb != "fail" and vc == "fail") else ("improved" if vb == "fail" and vc != "fail"
                                                                  else "within tolerance")
        out.append(Change("requirement", rid, "-", "verdict", vb, vc, 0, 0.0, st))
        d = _sense_direction(c.get("sense", "max"))
        wb, wc = _num(b.get("worst_value")), _num(c.get("worst_value"))
        status, tol = _judge(wb, wc, d, rt, at(c.get("index", "")))
        out.append(Change("requirement", rid, "-", f"worst {c.get('index')}", wb, wc, d, tol, status))
        cb = (b.get("worst_case") or {}).get("case_id")
        cc = (c.get("worst_case") or {}).get("case_id")
        out.append(Change("requirement", rid, "-", "worst case", cb, cc, 0, 0.0, "within tolerance"))
    # simulation status
    sb = baseline.get("simulation", {}).get("status", {})
    sc = current.get("simulation", {}).get("status", {})
    for k in sorted(set(sb) | set(sc)):
        d = +1 if k == "ok" else -1
        status, _ = _judge(float(sb.get(k, 0)), float(sc.get(k, 0)), d, 0.0, 0.0)
        out.append(Change("status", k, "all", "cases", sb.get(k, 0), sc.get(k, 0), d, 0.0, status))
    # index statistics, all cases and per controller
    bi, ci = baseline.get("indices", {}), current.get("indices", {})
    for k in list(bi) + [x for x in ci if x not in bi]:
        if k not in bi or k not in ci:
            out.append(Change("index", k, "all", "-", None, None, 0, 0.0, "new" if k not in bi else "removed"))
            continue
        d = dirs.get(k, 0)
        stats = ("mean", "p50", "p95", "max") if d <= 0 else ("mean", "p50", "p05", "min")
        groups = [("all", bi[k], ci[k])]
        bc, cc = bi[k].get("by_controller", {}), ci[k].get("by_controller", {})
        groups += [(c, bc[c], cc[c]) for c in sorted(set(bc) & set(cc))]
        for c in sorted(set(bc) ^ set(cc)):
            out.append(Change("index", k, c, "-", None, None, 0, 0.0, "new" if c not in bc else "removed"))
        for where, b, c in groups:
            for s in stats:
                vb, vc = _num(b.get(s)), _num(c.get(s))
                status, tol = _judge(vb, vc, d, rt, at(k))
                out.append(Change("index", k, where, s, vb, vc, d, tol, status))
    return out


def check_same_campaign(baseline: dict, current: dict, bpath, cpath) -> list[str]:
    """Check that two summaries are of the same campaign.

    Parameters
    ----------
    baseline, current : dict
    bpath, cpath : path
        Their files (for the messages).

    Returns
    -------
    list of str
        Notes when only the contents differ (campaign file, vehicle spec, number of cases).

    Raises
    ------
    drivesynth.base.errors.InputError
        When the campaigns differ by name.
    """
    nb, nc = baseline["campaign"]["name"], current["campaign"]["name"]
    if nb != nc:
        raise InputError(f"{cpath}: campaign '{nc}' but the baseline {bpath} is campaign '{nb}'; fix: compare "
                         f"summaries of the same campaign (regenerate the baseline with drivesynth verify {nc})")
    notes = []
    for what, kb, kc in (("campaign file", baseline["campaign"].get("spec_hash"), current["campaign"].get("spec_hash")),
                         ("vehicle spec", (baseline["campaign"].get("vehicle") or {}).get("spec_hash"),
                          (current["campaign"].get("vehicle") or {}).get("spec_hash"))):
        if kb and kc and kb != kc:
            notes.append(f"note: the {what} changed since the baseline ({kb[:12]} -> {kc[:12]})")
    nb_, nc_ = baseline["campaign"].get("n_cases"), current["campaign"].get("n_cases")
    if nb_ != nc_:
        notes.append(f"note: {nb_} cases in the baseline, {nc_} now")
    # (a summary without the entry was written on the fast path, the only one campaigns ran on then)
    mb, mc = ((s.get("simulation") or {}).get("method", "fast") for s in (baseline, current))
    if mb != mc:
        notes.append(f"note: the baseline's cases ran on the {mb} path, these on the {mc} path (the two agree to "
                     "their accuracy, not to the bit)")
    return notes


def _f(v):
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.5g}"
    return str(v)


def format_table(changes: list[Change], show_all: bool = False) -> str:
    """The changes as a text table: regressions, then improvements.

    Parameters
    ----------
    changes : list of Change
    show_all : bool
        List every figure, the unchanged ones too.

    Returns
    -------
    str
    """
    rows = [c for c in changes if show_all or c.status not in ("within tolerance",)]
    rows.sort(key=lambda c: STATUS_ORDER.index(c.status))
    if not rows:
        return "  no figure changed beyond its tolerance"
    head = ("status", "kind", "name", "controller", "figure", "baseline", "current", "change", "tolerance", "better")
    cells = []
    for c in rows:
        d = c.delta
        ch = "-" if d is None else (f"{d:+.3g}" + (f" ({100 * d / abs(c.baseline):+.1f} %)"
                                                   if c.baseline not in (0, 0.0) else ""))
        cells.append((c.status.upper() if c.status == "regressed" else c.status, c.kind, c.name, c.where, c.stat,
                      _f(c.baseline), _f(c.current), ch, _f(c.tol) if c.direction else "-",
                      {1: "higher", -1: "lower", 0: "-"}[c.direction]))
    w = [max(len(str(x[i])) for x in cells + [head]) for i in range(len(head))]
    lines = ["  " + "  ".join(str(h).ljust(w[i]) for i, h in enumerate(head))]
    lines += ["  " + "  ".join(str(x).ljust(w[i]) for i, x in enumerate(r)) for r in cells]
    return "\n".join(lines)


def removed_message(changes: list[Change], cpath, bpath) -> str | None:
    """The one-line error for figures the baseline has and the current summary lacks (None when there are none).

    Parameters
    ----------
    changes : list of Change
        From :func:`compare_summaries`.
    cpath, bpath : path
        The current summary and the baseline (for the message).

    Returns
    -------
    str or None
    """
    gone = [c for c in changes if c.status == "removed"]
    if not gone:
        return None
    names = [f"requirement {c.name}" if c.kind == "requirement" else
             (f"index {c.name}" if c.where == "all" else f"index {c.name} of controller {c.where}") for c in gone]
    shown = ", ".join(names[:4]) + (f" and {len(names) - 4} more" if len(names) > 4 else "")
    return (f"{cpath}: lacks {len(names)} figure(s) the baseline {bpath} has ({shown}); fix: run the same "
            "campaign for the current summary, or give --allow-removed if they were dropped on purpose")


def regress(baseline_path, current_path, rtol: float | None = None, atol: float | None = None,
            show_all: bool = False, out=print, allow_removed: bool = False) -> int:
    """Compare two summaries, print the table and the verdict.

    Parameters
    ----------
    baseline_path, current_path : path
        The two ``summary.json`` files.
    rtol, atol : float, optional
        As :func:`compare_summaries` takes them (>= 0).
    show_all : bool
        List unchanged figures too.
    out : callable
        Where the lines go (default ``print``).
    allow_removed : bool
        List requirements, indices and controllers the current summary lacks as removed instead of refusing
        the comparison.

    Returns
    -------
    int
        The exit status: 0 no regression, 1 a regression.

    Raises
    ------
    drivesynth.base.errors.InputError
        For a bad tolerance, a file that is not a well-formed summary, or (without ``allow_removed``) a
        current summary that lacks what the baseline has.
    """
    for name, v in (("--rtol", rtol), ("--atol", atol)):
        if v is not None and (not math.isfinite(v) or v < 0):
            raise InputError(f"{name} {v}: must be a finite number >= 0; fix: e.g. {name} 0.02")
    b = load_summary(baseline_path)
    c = load_summary(current_path)
    validate_summary(b, baseline_path, baseline=True)
    validate_summary(c, current_path)
    notes = check_same_campaign(b, c, baseline_path, current_path)
    changes = compare_summaries(b, c, rtol, atol)
    msg = removed_message(changes, current_path, baseline_path)
    if msg and not allow_removed:
        raise InputError(msg)
    n = {s: sum(1 for x in changes if x.status == s) for s in STATUS_ORDER}
    out(f"regress: campaign {c['campaign']['name']}, {current_path} against baseline {baseline_path} "
        f"(rtol {RTOL if rtol is None else rtol:g}, atol {'per index' if atol is None else f'{atol:g}'})")
    for line in notes:
        out("  " + line)
    out(format_table(changes, show_all))
    n_moved = sum(1 for x in changes if x.status == "within tolerance" and x.baseline != x.current)
    if n_moved and not show_all:
        out(f"  ({n_moved} further figures moved within their tolerance; --all lists them)")
    bad = [x for x in changes if x.status == "regressed"]
    summary = (f"{n['regressed']} regressed, {n['improved']} improved, "
               + (f"{n['changed']} changed (no direction), " if n["changed"] else "")
               + f"{n['within tolerance']} within tolerance"
               + (f", {n['new']} new, {n['removed']} removed" if n['new'] or n['removed'] else ""))
    if bad:
        names = sorted({x.name for x in bad})
        out(f"FAIL: {summary}; regressed: {', '.join(names)}")
        return 1
    out(f"PASS: {summary}")
    return 0


__all__ = ["ATOL", "DIRECTIONS", "RTOL", "Change", "compare_summaries", "directions", "format_table",
           "load_summary", "regress", "removed_message", "validate_summary"]
