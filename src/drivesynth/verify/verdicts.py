"""Verdicts of requirements over the rows of a campaign, and index statistics.

For a requirement with ``max = X`` the margin of a case is ``X - value``;
with ``min = X`` it is ``value - X``: positive passes, the smallest margin is
the worst case.  An undefined value (NaN) passes or fails by the
requirement's ``nan`` setting; a failing NaN is worse than any number (its
margin is reported as null).  The verdict is ``pass`` when every case it
applies to passes, ``fail`` otherwise, ``no_cases`` when it applies to none
(which is not a failure).  The relative margin is margin / |threshold|.
``p_violation_upper`` is the 95 % Clopper-Pearson upper bound on the probability that a case drawn as
the campaign draws them violates the requirement (:mod:`drivesynth.verify.confidence`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence

import numpy as np

from drivesynth.spec.project import portable
from drivesynth.spec.requirements import Requirement, Requirements
from drivesynth.verify.case_run import INDEX_KEYS, PARAM_PREFIX, PER_EVENT_KEYS
from drivesynth.verify.confidence import clopper_pearson_upper

_EVENT_COL = re.compile(r"^e([1-9][0-9]*)\.(.+)$")


def is_index_column(name: str) -> bool:
    """Whether a column is numeric and a requirement can name it.

    Parameters
    ----------
    name : str

    Returns
    -------
    bool
        True for the fixed indices, ``gear``, ``speed_kmh``, ``e<k>.<key>`` and ``param.<key>``.
    """
    if name in INDEX_KEYS or name in ("gear", "speed_kmh"):
        return True
    m = _EVENT_COL.match(name)
    if m and m.group(2) in PER_EVENT_KEYS:
        return True
    return name.startswith(PARAM_PREFIX)


def check_requirements(reqs: Requirements, controllers: Iterable[str] | None = None) -> None:
    """Check the index names (and, given the campaign's controllers, the controller names) of requirements.

    Parameters
    ----------
    reqs : Requirements
    controllers : iterable of str, optional

    Raises
    ------
    drivesynth.base.errors.SpecError
        For an unknown index or controller name.
    """
    reqs.check_indices(INDEX_KEYS, is_index_column)
    if controllers is not None:
        reqs.check_controllers(controllers)


def _value(row: dict, key: str) -> float:
    v = row.get(key, math.nan)
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _replay(row: dict, campaign_ref: str | None) -> str:
    c = campaign_ref or "CAMPAIGN"
    return f"drivesynth verify {c} --case {row['case_id']}"


def worst_case_info(row: dict, campaign_ref: str | None = None) -> dict:
    """What identifies a case and replays it.

    Parameters
    ----------
    row : dict
        The case's row.
    campaign_ref : str, optional
        How the replay command names the campaign.

    Returns
    -------
    dict
        Identity, parameters, sensors and the ``replay`` command.
    """
    info = {k: row.get(k) for k in ("case", "case_id", "sweep", "sample", "controller", "scenario", "class",
                                     "gear", "speed_kmh", "seed")}
    info["parameters"] = {k[len(PARAM_PREFIX):]: v for k, v in row.items() if k.startswith(PARAM_PREFIX)
                          and not (isinstance(v, float) and math.isnan(v))}
    info["sensors"] = {k: row.get(k) for k in ("noise_omega_e", "noise_omega_vehicle", "quant_omega_e",
                                               "quant_omega_vehicle", "delay")}
    info["replay"] = _replay(row, campaign_ref)
    return info


def evaluate(req: Requirement, rows: Sequence[dict], campaign_ref: str | None = None) -> dict:
    """The verdict of one requirement over ``rows`` (see the module docstring).

    Parameters
    ----------
    req : Requirement
    rows : sequence of dict
    campaign_ref : str, optional
        How the replay command names the campaign.

    Returns
    -------
    dict
        Verdict, case counts, worst value and margin (the index's unit), the worst case.
    """
    sel = [r for r in rows if req.applies_to(str(r["class"]), str(r["controller"]), str(r["controller_kind"]))]
    out = {
        "id": req.id, "description": req.description, "index": req.index, "sense": req.sense,
        "threshold": req.threshold, "classes": list(req.classes) if req.classes else "all",
        "controllers": req.controllers if isinstance(req.controllers, str) else list(req.controllers),
        "nan": req.nan, "rationale": req.rationale, "n_cases": len(sel), "n_failed": 0, "n_nan": 0,
        "verdict": "no_cases", "margin": None, "relative_margin": None, "worst_value": None, "worst_case": None,
        "p_violation_upper": None,
    }
    if not sel:
        return out
    thr = req.threshold
    worst_key = None
    worst_row = None
    nfail = nnan = 0
    for r in sel:
        v = _value(r, req.index)
        if math.isnan(v):
            nnan += 1
            if req.nan == "pass":
                continue
            key = (-math.inf,)
            nfail += 1
        else:
            m = thr - v if req.sense == "max" else v - thr
            key = (m,)
            if m < 0:
                nfail += 1
        if worst_key is None or key < worst_key:
            worst_key, worst_row = key, r
    out["n_failed"] = nfail
    out["n_nan"] = nnan
    out["p_violation_upper"] = clopper_pearson_upper(nfail, len(sel))
    out["verdict"] = "fail" if nfail else "pass"
    if worst_row is None:          # every value NaN and NaN passes
        return out
    v = _value(worst_row, req.index)
    out["worst_value"] = None if math.isnan(v) else v
    m = worst_key[0]
    if math.isfinite(m):
        out["margin"] = m
        out["relative_margin"] = m / abs(thr) if thr != 0 else None
    out["worst_case"] = worst_case_info(worst_row, campaign_ref)
    return out


def evaluate_all(req_sets: Sequence[Requirements], rows: Sequence[dict], campaign_ref: str | None = None) -> list[dict]:
    """The verdicts of every requirement of every requirement file (:func:`evaluate`).

    Parameters
    ----------
    req_sets : sequence of Requirements
    rows : sequence of dict
    campaign_ref : str, optional

    Returns
    -------
    list of dict
    """
    out = []
    for rs in req_sets:
        for req in rs.requirement:
            v = evaluate(req, rows, campaign_ref)
            v["requirements_file"] = portable(rs.source)
            out.append(v)
    return out


def case_verdicts(req_sets: Sequence[Requirements], row: dict) -> list[dict]:
    """Pass / fail of every requirement that applies to one case (for --case).

    Parameters
    ----------
    req_sets : sequence of Requirements
    row : dict

    Returns
    -------
    list of dict
        id, index, value, sense, threshold, margin (the index's unit) and verdict.
    """
    out = []
    for rs in req_sets:
        for req in rs.requirement:
            if not req.applies_to(str(row["class"]), str(row["controller"]), str(row["controller_kind"])):
                continue
            v = _value(row, req.index)
            if math.isnan(v):
                ok = req.nan == "pass"
                m = None
            else:
                m = req.threshold - v if req.sense == "max" else v - req.threshold
                ok = m >= 0
            out.append({"id": req.id, "index": req.index, "value": None if math.isnan(v) else v,
                        "sense": req.sense, "threshold": req.threshold, "margin": m,
                        "verdict": "pass" if ok else "fail"})
    return out


def _stats(vals: np.ndarray) -> dict:
    finite = vals[np.isfinite(vals)]
    d = {"n": int(vals.size), "n_nan": int(np.sum(np.isnan(vals)))}
    if finite.size:
        q = np.percentile(finite, [5, 50, 95])
        d.update(min=float(finite.min()), max=float(finite.max()), mean=float(finite.mean()),
                 std=float(finite.std()), p05=float(q[0]), p50=float(q[1]), p95=float(q[2]))
    else:
        d.update(min=None, max=None, mean=None, std=None, p05=None, p50=None, p95=None)
    return d


def index_statistics(rows: Sequence[dict], keys: Sequence[str] = INDEX_KEYS) -> dict:
    """Per index: statistics over all cases and per controller.

    Parameters
    ----------
    rows : sequence of dict
    keys : sequence of str

    Returns
    -------
    dict
        Index -> n, n_nan, min, max, mean, std, p05, p50, p95 (the index's unit) and ``by_controller``.
    """
    ctrls = sorted({str(r["controller"]) for r in rows})
    out = {}
    for k in keys:
        allv = np.array([_value(r, k) for r in rows], dtype=float)
        d = _stats(allv)
        d["by_controller"] = {c: _stats(np.array([_value(r, k) for r in rows if r["controller"] == c], float))
                              for c in ctrls}
        out[k] = d
    return out


__all__ = ["case_verdicts", "check_requirements", "evaluate", "evaluate_all", "index_statistics",
           "is_index_column", "worst_case_info"]
