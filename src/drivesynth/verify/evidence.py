"""The evidence behind a verification's verdicts, as plain data: the worst cases replayed, H_m against H_M.

    from drivesynth.verify.evidence import case_evidence, model_agreement, worst_cases
    for case_id, requirement_ids in worst_cases(summary).items():
        ev = case_evidence(campaign, case_id, stored_row)   # ev.trace["a_vehicle"], ev.crossings, ev.same

A worst case is replayed from the campaign (its seed and parameters, the same run as in the campaign's
sweep) and returned as a :class:`CaseEvidence`: the replayed row, the trace channels a figure of the case
needs (:data:`CASE_CHANNELS`), its backlash crossings, its energy balance and whether the replayed indices
equal the stored ones.  :func:`model_agreement` runs the H_m-vs-H_M comparison of
:func:`drivesynth.verify.agreement.compare` and returns its figures with the traces of each scenario.
Everything returned is picklable and holds no simulator object, so a process pool can send it back.

The comparison depends on the vehicle alone (not on the controllers or the campaign), and it is the
slowest piece of evidence (H_m runs on the reference event driver).  :func:`model_agreement` therefore
runs its scenarios as separate tasks (:func:`agreement_part`, on a process pool when given one) and keeps
its result in the user's cache folder (``$XDG_CACHE_HOME/drivesynth/agreement/``, default
``~/.cache``) under a key of everything it is made of (:func:`agreement_key`: the vehicle's and the
scenarios' content, the source of every stage it runs and the numeric libraries' versions).  A hit is
the same object a fresh run returns; delete the folder to force a fresh run.

The campaign's context and case list are cached per process (:func:`prepared`), keyed by the content of
the campaign (:func:`campaign_key`): replaying several cases of one campaign expands it once.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import pickle
import platform
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drivesynth.base.io import atomic_write
from drivesynth.reduction import reduce
from drivesynth.spec import load_scenario, scenario_path
from drivesynth.spec.campaign import Campaign
from drivesynth.verify.agreement import SCENARIOS, compare, targets
from drivesynth.verify.backlash import Crossing
from drivesynth.verify.case_run import run_case
from drivesynth.verify.cases import Case, Context, expand, find_case

__all__ = [
    "AGREEMENT_CACHE_MAX",
    "AGREEMENT_CHANNELS",
    "Agreement",
    "CASE_CHANNELS",
    "CaseEvidence",
    "SAME_KEYS",
    "Trace",
    "agreement_cache_dir",
    "agreement_key",
    "agreement_part",
    "campaign_key",
    "case_evidence",
    "model_agreement",
    "prepared",
    "same_indices",
    "worst_cases",
]

#: The channels of a replayed worst case that its figure draws.
CASE_CHANNELS = ("a_vehicle", "engine_speed_rpm", "omega_w", "omega_clutch", "T_sma", "T_e", "clutch",
                 "gearbox", "backlash")
#: The channels of an H_m-vs-H_M run that the comparison figure draws.
AGREEMENT_CHANNELS = ("engine_speed_rpm", "omega_clutch", "v_vehicle_kmh", "a_vehicle", "clutch")
#: The indices whose replayed values are compared with the stored ones.
SAME_KEYS = ("peak_jerk", "first_shuffle_pp", "damping_ratio", "energy_residual", "manoeuvre_peak_jerk",
             "omega_e_min")
#: Relative tolerance of that comparison (of max(1, |replayed|)).
SAME_RTOL = 1e-9

#: Campaign content key -> (context, cases); the few most recent campaigns of this process.
_PREPARED: OrderedDict[str, tuple[Context, list[Case]]] = OrderedDict()
_PREPARED_MAX = 4


@dataclass(frozen=True)
class Trace:
    """Some channels of a simulation result: ``trace.t`` (s) and ``trace["a_vehicle"]`` as in the result.

    ``model`` ("H_M" or "H_m"), ``scenario`` and ``vehicle`` name the run; ``n_gears`` is the vehicle's
    number of forward gears (None: not known).
    """

    t: np.ndarray
    channels: dict
    model: str = ""
    scenario: str = ""
    vehicle: str = ""
    n_gears: int | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        return self.channels[name]

    @classmethod
    def of(cls, res, names) -> Trace:
        """The channels ``names`` of a simulation result (those it has), copied.

        Parameters
        ----------
        res : drivesynth.sim.result.SimulationResult
            A result of H_M or H_m.
        names : sequence of str
            Channel names as ``res[name]`` takes them (SI units, speeds in rpm where the name says so).

        Returns
        -------
        Trace
        """
        chans = {}
        for n in names:
            try:
                chans[n] = np.array(res[n])
            except KeyError:
                continue
        return cls(np.array(res.t), chans, str(res.model), str(res.scenario), str(res.vehicle),
                   getattr(res, "n_gears", None))


@dataclass(frozen=True)
class CaseEvidence:
    """One case replayed: what the report shows of a worst case.

    Attributes
    ----------
    case_id : str
    seed : int
        The case's seed.
    params : dict
        The drawn parameters (dotted key -> absolute value, number or list).
    row : dict
        The replayed row of indices (as :func:`drivesynth.verify.case_run.run_case` gives it).
    trace : Trace
        The channels :data:`CASE_CHANNELS` over time (s).
    crossings : tuple of Crossing
        The backlash crossings (times in s, impact speeds in rad/s).
    energy : dict
        The energy balance (J): W_in, the energy terms and the residual.
    same : bool or None
        Whether the replayed indices :data:`SAME_KEYS` equal the stored ones (None: no stored row).
    """

    case_id: str
    seed: int
    params: dict
    row: dict
    trace: Trace
    crossings: tuple[Crossing, ...] = ()
    energy: dict = field(default_factory=dict)
    same: bool | None = None


@dataclass(frozen=True)
class Agreement:
    """The H_m-vs-H_M comparison: ``figures`` as :func:`~drivesynth.verify.agreement.compare` returns them
    (shuffle table, scenario metrics, targets) and per scenario the traces ``(H_M, H_m, H_m with H_M's
    friction table or None)``."""

    figures: dict
    traces: dict
    #: Where it came from: "computed" in this process, or the cache file it was read from.
    origin: str = field(default="computed", compare=False)


def worst_cases(summary: dict) -> dict[str, list[str]]:
    """The worst cases of a verification and what they are the worst case of.

    Parameters
    ----------
    summary : dict
        A ``summary.json`` of ``drivesynth verify``.

    Returns
    -------
    dict
        Case id -> requirement ids, in the order of the requirements: every requirement's worst case,
        then each controller's own worst case of a requirement it fails (tagged ``"id (controller)"``).
    """
    seen: dict[str, list[str]] = {}
    for r in summary.get("requirements", []):
        wc = r.get("worst_case")
        if wc:
            seen.setdefault(wc["case_id"], []).append(r["id"])
    # a controller's own worst case of a requirement it fails (linked from the per-controller table)
    for c, vs in (summary.get("by_controller") or {}).items():
        for rid, x in vs.items():
            if x["verdict"] == "fail" and x.get("worst_case_id"):
                tag = f"{rid} ({c})"
                lst = seen.setdefault(x["worst_case_id"], [])
                if rid not in lst and tag not in lst:
                    lst.append(tag)
    return seen


def campaign_key(campaign: Campaign) -> str:
    """A digest of everything a campaign's context and cases are made of.

    Parameters
    ----------
    campaign : Campaign
        A resolved campaign.

    Returns
    -------
    str
        The sha256 (hex) of its file's content and source, its vehicle's, its scenarios' and its gain
        files' contents and its plans: equal for a copy (e.g. one a pool worker unpickled), different
        when any of them changed.
    """
    parts = [campaign.source, campaign.spec_hash, campaign.vehicle.spec_hash,
             {n: sc.spec_hash for n, sc in campaign.scenario_specs.items()}, campaign.gains, campaign.plans]
    text = json.dumps(parts, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def prepared(campaign: Campaign) -> tuple[Context, list[Case]]:
    """The campaign's context and case list, cached in this process by the campaign's content.

    Parameters
    ----------
    campaign : Campaign
        A resolved campaign (vehicle, scenarios, gain files loaded).

    Returns
    -------
    (Context, list of Case)
    """
    key = campaign_key(campaign)
    hit = _PREPARED.get(key)
    if hit is None:
        hit = _PREPARED[key] = (Context.of(campaign), expand(campaign))
        while len(_PREPARED) > _PREPARED_MAX:
            _PREPARED.popitem(last=False)
    else:
        _PREPARED.move_to_end(key)
    return hit


def _num(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def same_indices(stored: dict | None, replayed: dict) -> bool | None:
    """Whether a replayed row's indices :data:`SAME_KEYS` equal the stored ones.

    Parameters
    ----------
    stored : dict or None
        The stored row (values may be strings, as read from ``indices.csv``).
    replayed : dict
        The replayed row.

    Returns
    -------
    bool or None
        True when each index agrees to :data:`SAME_RTOL` of max(1, |replayed|) or both are NaN; None
        without a stored row.
    """
    if not stored:
        return None
    for k in SAME_KEYS:
        s, r = _num(stored.get(k)), _num(replayed.get(k))
        if not (abs(s - r) <= SAME_RTOL * max(1.0, abs(r)) or (math.isnan(s) and math.isnan(r))):
            return False
    return True


def case_evidence(campaign: Campaign, case_id: str, stored_row: dict | None = None) -> CaseEvidence:
    """Replay one case of a campaign and return what shows its behaviour.

    Parameters
    ----------
    campaign : Campaign
        The resolved campaign the case belongs to.
    case_id : str
        The case's id (``"tips.0003.damper"``) or index.
    stored_row : dict, optional
        The case's row in ``indices.csv`` (strings are fine), to tell whether the replay reproduces it.

    Returns
    -------
    CaseEvidence

    Raises
    ------
    drivesynth.base.errors.InputError
        When the campaign has no such case.
    """
    ctx, cases = prepared(campaign)
    case = find_case(cases, case_id)
    cr = run_case(case, ctx, keep=True)
    return CaseEvidence(case_id=case.case_id, seed=case.seed, params=dict(case.params), row=dict(cr.row),
                        trace=Trace.of(cr.result, CASE_CHANNELS), crossings=tuple(cr.backlash.crossings),
                        energy=cr.result.energy.as_dict(), same=same_indices(stored_row, cr.row))


#: The source the comparison is made of (any change there makes a fresh run): the stages below verify,
#: the comparison itself and this module (its Trace).
_AGREEMENT_SOURCES = ("base", "spec", "models", "sim", "reduction", "verify/agreement.py", "verify/evidence.py")
_PKG = Path(__file__).resolve().parents[1]
_DEFAULT = object()
#: The most comparisons the cache folder keeps (the least recently used go first; each is about 2 MB).
AGREEMENT_CACHE_MAX = 8


def agreement_cache_dir() -> Path:
    """The folder :func:`model_agreement` keeps its results in: ``$XDG_CACHE_HOME/drivesynth/agreement``
    (``~/.cache`` when the variable is not set)."""
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "drivesynth" / "agreement"


def agreement_key(vehicle, scenarios=SCENARIOS) -> str:
    """A digest of everything the H_m-vs-H_M comparison of ``vehicle`` is made of.

    Parameters
    ----------
    vehicle : drivesynth.spec.vehicle.Vehicle
    scenarios : sequence of str
        The comparison scenarios (names in ``specs/scenarios``).

    Returns
    -------
    str
        The sha256 (hex) of the vehicle's and the scenarios' content (spec hashes), the source files of
        what the comparison runs (the stages below verify, :mod:`drivesynth.verify.agreement` and this
        module) and the versions of Python, numpy, scipy and numba: different whenever any of them changed.
    """
    import numba
    import scipy

    h = hashlib.sha256()
    parts = [vehicle.spec_hash, [(n, load_scenario(scenario_path(n)).spec_hash) for n in scenarios],
             platform.python_version(), np.__version__, scipy.__version__, numba.__version__]
    h.update(json.dumps(parts).encode("utf-8"))
    for src in _AGREEMENT_SOURCES:
        p = _PKG / src
        for f in (sorted(p.rglob("*.py")) if p.is_dir() else [p]):
            h.update(str(f.relative_to(_PKG)).encode("utf-8"))
            h.update(f.read_bytes())
    return h.hexdigest()


def _read_cached(path: Path) -> Agreement | None:
    """The Agreement stored at ``path``, or None (missing, unreadable or not one)."""
    try:
        with open(path, "rb") as f:
            agr = pickle.load(f)
    except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError, TypeError, ValueError):
        return None
    if not isinstance(agr, Agreement):
        return None
    try:
        os.utime(path)          # recently used: the last to be pruned
    except OSError:
        pass
    return Agreement(agr.figures, agr.traces, origin=str(path))


def _write_cached(path: Path, agr: Agreement) -> None:
    """Store ``agr`` at ``path`` (atomic) and prune the folder to :data:`AGREEMENT_CACHE_MAX` files; a folder
    that cannot be written is skipped."""
    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            pickle.dump(Agreement(agr.figures, agr.traces), f, protocol=pickle.HIGHEST_PROTOCOL)

    try:
        atomic_write(path, write, suffix=".tmp", make_parents=True)
        old = sorted(path.parent.glob("*.pkl"), key=lambda p: p.stat().st_mtime, reverse=True)
        for p in old[AGREEMENT_CACHE_MAX:]:
            p.unlink()
    except OSError:
        pass


def agreement_part(vehicle, rm, scenario: str) -> tuple[dict, tuple]:
    """One scenario of the comparison: H_M, H_m and H_m with H_M's friction table on it.

    Parameters
    ----------
    vehicle : drivesynth.spec.vehicle.Vehicle
    rm : drivesynth.models.reduced.ReducedModel
        The vehicle's reduced model (``reduce(vehicle)``).
    scenario : str
        A comparison scenario's name.

    Returns
    -------
    (dict, tuple)
        Its figures as :func:`~drivesynth.verify.agreement.compare` gives them under ``scenarios`` and its
        traces ``(H_M, H_m, H_m with H_M's friction table)`` (:data:`AGREEMENT_CHANNELS`).
    """
    cmp = compare(vehicle, rm, (scenario,), keep_results=True)
    runs = cmp.pop("_results")[scenario]
    return cmp["scenarios"][scenario], tuple(None if r is None else Trace.of(r, AGREEMENT_CHANNELS) for r in runs)


def model_agreement(vehicle, submit=None, cache_dir=_DEFAULT) -> Agreement:
    """H_m against H_M on the comparison scenarios of :mod:`drivesynth.verify.agreement`.

    The same figures and traces as :func:`~drivesynth.verify.agreement.compare` on the whole set: each
    scenario's runs are independent, so they run as separate tasks and are put together in the order of
    :data:`~drivesynth.verify.agreement.SCENARIOS`.

    Parameters
    ----------
    vehicle : drivesynth.spec.vehicle.Vehicle
        The vehicle; its reduced model is derived here.
    submit : callable, optional
        ``submit(fn, *args)`` -> an object with ``.result()`` (a process pool's ``submit``): runs the
        scenarios (:func:`agreement_part`); default: one after the other here.
    cache_dir : path or None, optional
        Where results are kept by :func:`agreement_key` (default :func:`agreement_cache_dir`; None: no
        cache, always a fresh run).

    Returns
    -------
    Agreement
        The comparison's figures (frequencies in Hz, errors relative) and the traces of each scenario;
        ``origin`` says whether it was computed here or read from the cache.
    """
    cache_dir = agreement_cache_dir() if cache_dir is _DEFAULT else cache_dir
    path = None
    if cache_dir is not None:
        path = Path(cache_dir) / f"{agreement_key(vehicle)}.pkl"
        hit = _read_cached(path)
        if hit is not None:
            return hit
    rm = reduce(vehicle)
    futures = [(name, submit(agreement_part, vehicle, rm, name) if submit is not None
                else None) for name in SCENARIOS]
    cmp = compare(vehicle, rm, ())         # the vehicle's rows: shuffle per gear, b_method
    traces = {}
    for name, fut in futures:
        cmp["scenarios"][name], traces[name] = (fut.result() if fut is not None
                                                else agreement_part(vehicle, rm, name))
    cmp["targets"] = targets(cmp)
    agr = Agreement(cmp, traces)
    if path is not None:
        _write_cached(path, agr)
    return agr
