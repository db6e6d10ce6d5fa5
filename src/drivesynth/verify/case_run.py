"""One case's run on H_M and its row of indices; a case rebuilt from its row, or replayed alone.

:func:`run_case` is a pure function of a :class:`~drivesynth.verify.cases.Case` and the campaign's
resolved :class:`~drivesynth.verify.cases.Context` (the scenario with the case's gear, speed and input
parameters applied, the vehicle with its drawn parameters, the controller, the sensor noise drawn from the
case seed's noise stream), which is what makes serial, process-pool and Dask runs bit-identical and any
case replayable (:func:`replay_case`, :func:`case_from_row`).  The row's columns: :data:`META_KEYS`,
``param.<key>``, :data:`SIM_KEYS`, :data:`TRACE_KEYS`, :data:`EVENT_AGG_KEYS`, the backlash and manoeuvre
columns and the per-event ``e<k>.<key>`` columns (:data:`PER_EVENT_KEYS`).
"""

from __future__ import annotations

import json
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np

from drivesynth.base.errors import InputError
from drivesynth.models.detailed.params import build_params
from drivesynth.sim.controllers import LinearController, speed_difference_damper
from drivesynth.sim.simulate import simulate
from drivesynth.spec.campaign import INPUT_PARAMETERS, Campaign, campaign_path, load_campaign
from drivesynth.spec.scenario import InputTable
from drivesynth.verify.backlash import BACKLASH_KEYS, backlash_report
from drivesynth.verify.cases import Case, Context, expand, find_case, modified_scenario, streams
from drivesynth.verify.indices import prepare_trace, trace_indices
from drivesynth.verify.manoeuvre import MANOEUVRE_INDEX_KEYS, manoeuvre_indices

META_KEYS = (
    "case", "case_id", "sweep", "sample", "controller", "controller_kind", "scenario", "class",
    "gear", "speed_kmh", "seed", "noise_omega_e", "noise_omega_vehicle", "quant_omega_e",
    "quant_omega_vehicle", "delay", "events",
)
SAT_MARGIN = 1.0  # N m: a demand this close to a torque limit counts as at the limit

SIM_KEYS = ("status", "sim_ok", "energy_residual", "chatter_samples", "mode_repairs", "n_sim_events", "u_saturation")
TRACE_KEYS = ("vdv", "rms_w", "mtvv", "crest_factor", "peak_jerk")
#: Per-case event indices (worst over the case's events), see docs/verification.md.
EVENT_AGG_KEYS = (
    "n_events", "response_delay", "rise_time", "event_peak_jerk", "first_shuffle_pp",
    "first_shuffle_pp_rel", "shuffle_frequency_hz", "damping_ratio", "settling_time", "overshoot",
    "shuffle_band_energy", "event_vdv",
)
#: Keys of each event, in the ``e<k>.`` columns.
PER_EVENT_KEYS = (
    "t0", "delta", "response_delay", "rise_time", "peak_jerk", "first_shuffle_pp", "first_shuffle_pp_rel",
    "shuffle_frequency_hz", "damping_ratio", "settling_time", "overshoot", "shuffle_band_energy", "vdv",
)
INDEX_KEYS = SIM_KEYS[1:] + TRACE_KEYS + EVENT_AGG_KEYS + BACKLASH_KEYS + MANOEUVRE_INDEX_KEYS
PARAM_PREFIX = "param."


# --------------------------------------------------------------------------
# controllers
# --------------------------------------------------------------------------


#: Controllers built from design gain files, kept per thread for reuse (:func:`build_controller`).
_BUILT = threading.local()
#: The most design controllers a thread keeps (a campaign names a handful).
BUILT_CONTROLLERS_KEPT = 16


def _design_controller(g: dict):
    """The controller of a design's gain file content ``g``, built once per thread and reused.

    Keyed by the dict's identity (the entry keeps the dict alive, so the identity is not reused while
    kept); per thread, so that no two threads ever run one controller object.
    """
    kept = getattr(_BUILT, "by_id", None)
    if kept is None:
        kept = _BUILT.by_id = OrderedDict()
    hit = kept.get(id(g))
    if hit is not None and hit[0] is g:
        kept.move_to_end(id(g))
        return hit[1]
    from drivesynth.synth.registry import load_controller

    ctrl = load_controller(g)
    kept[id(g)] = (g, ctrl)
    while len(kept) > BUILT_CONTROLLERS_KEPT:
        kept.popitem(last=False)
    return ctrl


def build_controller(spec: dict, veh, gear: int, dt: float, reuse: bool = False):
    """The simulator controller of a campaign controller spec.

    Parameters
    ----------
    spec : dict
        A controller spec of :class:`~drivesynth.verify.cases.Context` (``kind`` open_loop, damper or gain_file).
    veh : Vehicle
        The case's vehicle.
    gear : int
        The initial gear.
    dt : float
        The scenario's sample time (s).
    reuse : bool
        For a design's gain file: the controller built for this spec before in this thread, if any.  A
        design's controller depends on its gain file only, and every run starts by resetting it (the
        simulator calls ``reset()``, which restores the initial state: the MPC's also sets up fresh OSQP
        solvers), so one object serves every case of a campaign; building the MPC (a condensed QP per
        gear) costs about a quarter of its simulation.

    Returns
    -------
    controller or None
        None for the open loop.

    Raises
    ------
    drivesynth.base.errors.InputError
        For an unknown kind, or a gain file whose design needs a package this installation lacks.
    """
    kind = spec["kind"]
    if kind == "open_loop":
        return None
    if kind == "damper":
        gain = spec["gain"]
        gain = [float(k) for k in gain] if isinstance(gain, (list, tuple)) else float(gain)
        return speed_difference_damper(veh, gear, gain, dt=dt, u_min=float(spec["u_min"]),
                                       u_max=float(spec["u_max"]))
    if kind == "gain_file":
        g = spec["gains"]
        if "format" in g:        # a design's gain file: the synthesis builds its controller
            try:
                if reuse:
                    return _design_controller(g)
                from drivesynth.synth.registry import load_controller
                return load_controller(g)
            except ImportError as exc:
                raise InputError(f"{spec['file']}: a {g.get('kind')} gain file needs {exc.name}, which is not "
                                 "available in this installation; fix: update drivesynth") from None
        A = np.asarray(g["A"], float) if np.size(g["A"]) else np.zeros((0, 0))
        # only the keys the file has: E (observer input) and ref_names are for gear-scheduled laws
        kw = {k: g[k] for k in ("E", "u_min", "u_max", "u_max_curve", "x0", "name", "ref_names") if k in g}
        return LinearController(A=A, B=g["B"], C=g["C"], D=g["D"], dt=float(g["dt"]), **kw)
    raise InputError(f"controller kind '{kind}': unknown; fix: use open_loop, damper or a gain file")


def check_controllers(campaign: Campaign) -> None:
    """Build the controller of every gain file of a campaign once, before any case runs.

    The gain files were checked when the campaign was read (:func:`drivesynth.spec.controllers.check_gain_content`:
    every entry the controllers read); this is the last check, by the controllers themselves (e.g. an MPC's
    design settings against this version's).

    Parameters
    ----------
    campaign : Campaign

    Raises
    ------
    drivesynth.base.errors.InputError
        One line naming the gain file and the controller entry when a controller cannot be built.
    """
    for name, g in campaign.gains.items():
        where = f"{g['_path']} (controllers.{name} of {campaign.source})"
        check_controller({k: v for k, v in g.items() if k != "_path"}, where, campaign.vehicle)


def check_controller(gains: dict, where: str, veh=None) -> None:
    """Build the controller of one gain file's content (:func:`build_controller`); one-line InputError if it cannot be.

    Parameters
    ----------
    gains : dict
        The gain file's content.
    where : str
        The gain file (and where it is named), for the message.
    veh : Vehicle, optional
        The vehicle (for a plain law: only its build is checked); default none needed.
    """
    kind = gains.get("kind", "state-space") if "format" in gains else "state-space"
    spec = {"kind": "gain_file", "file": where, "gains": gains}
    try:
        build_controller(spec, veh, 1, float(gains.get("dt", 0.01)))
    except InputError as exc:
        msg = str(exc)
        raise InputError(msg if where.split(" ")[0] in msg else f"{where}: {msg}") from None
    except (KeyError, IndexError, TypeError, ValueError) as exc:   # an entry the controller needs
        raise InputError(f"{where}: the {kind} controller cannot be built from this gain file "
                         f"({type(exc).__name__}: {exc}); fix: re-run the design"
                         + (f" (drivesynth design {kind})" if "format" in gains else "")) from None


# --------------------------------------------------------------------------
# one case
# --------------------------------------------------------------------------


@dataclass
class CaseRun:
    """A case's row of indices plus what produced it (for replay and inspection)."""

    row: dict
    result: Any = None       # SimulationResult
    backlash: Any = None     # BacklashReport
    indices: dict | None = None
    vehicle: Any = None
    scenario: Any = None


def _nanmax(vals):
    v = [x for x in vals if not math.isnan(x)]
    return max(v) if v else math.nan


def _nanmin(vals):
    v = [x for x in vals if not math.isnan(x)]
    return min(v) if v else math.nan


@dataclass
class CasePlant:
    """What one case simulates: its scenario, vehicle (and parameter vector), controller and sensors."""

    scenario: Any                 # Scenario: gear, speed and input parameters applied
    vehicle: Any                  # Vehicle: the drawn parameters applied
    controller: Any               # the simulator controller, None for the open loop
    P: np.ndarray                 # build_params(vehicle)
    noise: np.ndarray | None      # (n_samples, 2) sensor noise (rad/s), None when noise-free
    sensors: dict
    method: str = "exact"         # the H_M integrator (the campaign's method)

    def simulate(self):
        """The case's run on H_M (:func:`drivesynth.sim.simulate.simulate`): a SimulationResult."""
        s = self.sensors
        return simulate(self.vehicle, self.scenario, controller=self.controller, y_noise=self.noise,
                        y_quant=(s.get("quant_omega_e", 0.0), s.get("quant_omega_vehicle", 0.0)),
                        delay=int(s.get("delay", 0)), P=self.P, method=self.method)


def run_case(case: Case, ctx: Context, keep: bool = False) -> CaseRun:
    """Simulate one case on H_M and compute its row (deterministic in ``case`` and ``ctx``).

    :func:`case_plant`, its :meth:`CasePlant.simulate` and :func:`case_row`.

    Parameters
    ----------
    case : Case
        The case (scenario, operating point, drawn parameters, seed, sensors, events).
    ctx : Context
        The campaign's resolved vehicle, scenarios and controllers.
    keep : bool
        Keep the simulation result, the backlash report, the trace indices, the vehicle and the scenario
        in the returned :class:`CaseRun` (for replay and inspection); otherwise only the row.

    Returns
    -------
    CaseRun
        ``row``: the case's identity (:func:`case_meta`), the simulation's checks (:data:`SIM_KEYS`), the
        trace indices (:data:`TRACE_KEYS`), the events' worst (:data:`EVENT_AGG_KEYS`), the backlash and
        manoeuvre columns and the per-event ``e<k>.<key>`` columns (units: see
        :mod:`drivesynth.verify.catalogue`).
    """
    plant = case_plant(case, ctx)
    return case_row(case, ctx, plant, plant.simulate(), keep)


def case_row(case: Case, ctx: Context, plant: CasePlant, res, keep: bool = False) -> CaseRun:
    """The row of a simulated case: the backlash analysis, every index and the case's columns.

    The driver's sampled inputs and the trace's filtered signals
    (:func:`~drivesynth.verify.indices.prepare_trace`) are computed once here and shared by the indices,
    the backlash analysis, the saturation and the manoeuvre indices.

    Parameters
    ----------
    case : Case
    ctx : Context
    plant : CasePlant
        :func:`case_plant` of the case.
    res : SimulationResult
        ``plant.simulate()``.
    keep : bool
        As :func:`run_case` takes it.

    Returns
    -------
    CaseRun
        As :func:`run_case` gives it.
    """
    scen, veh = plant.scenario, plant.vehicle
    u_in = scen.sample_inputs()
    a = res["a_vehicle"]
    tr = prepare_trace(res.t, a)
    ti = trace_indices(res.t, a, events=list(case.events), prepared=tr)
    bl = backlash_report(res, plant.P, scen, inputs=u_in)
    row = case_meta(case, ctx)
    row.update(_simulation_checks(res, _saturation(plant.controller, res, scen, case.sensors, plant.noise, u_in)))
    for k in TRACE_KEYS:
        row[k] = float(ti[k])
    evs = ti["events"]
    row.update(_event_worst(evs))
    row.update(bl.figures())
    row.update(manoeuvre_indices(res, scen, ctx.plan_starts.get(case.scenario), idle=veh.engine.idle_speed,
                                 inputs=u_in, prepared=tr))
    for i, e in enumerate(evs, start=1):
        for k in PER_EVENT_KEYS:
            row[f"e{i}.{k}"] = float(e[k])
    if keep:
        return CaseRun(row, res, bl, ti, veh, scen)
    return CaseRun(row)


def case_plant(case: Case, ctx: Context) -> CasePlant:
    """The case's scenario (gear, speed and input parameters applied), vehicle (drawn parameters applied),
    simulator controller (None for open loop) and sensor noise.

    Parameters
    ----------
    case : Case
    ctx : Context

    Returns
    -------
    CasePlant
    """
    base = ctx.scenarios[case.scenario]
    scen = modified_scenario(base, case.gear, case.speed_kmh, case.params,
                             label=f"{ctx.campaign_source}: case {case.case_id}")
    veh = scen.apply_to(ctx.vehicle)
    vp = {k: v for k, v in case.params.items() if k not in INPUT_PARAMETERS}
    if vp:
        veh = veh.model_copy_with(vp, label=f"{ctx.campaign_source}: case {case.case_id}", key_prefix="")
    ctrl = build_controller(ctx.controllers[case.controller], veh, scen.initial.gear, scen.dt, reuse=True)
    return CasePlant(scen, veh, ctrl, build_params(veh), _sensor_noise(case, scen.n_samples), case.sensors,
                     ctx.method)


def _sensor_noise(case: Case, n: int) -> np.ndarray | None:
    """The (n, 2) noise (rad/s) on the measured engine and wheel speeds (omega_e, omega_vehicle), drawn
    from the case seed's noise stream; None when the sensors are noise-free."""
    sens = case.sensors
    if sens.get("noise_omega_e", 0.0) > 0 or sens.get("noise_omega_vehicle", 0.0) > 0:
        ns = case.params.get("sensors.noise_seed")
        _, nrng = streams(case.seed if ns is None else int(ns))
        z = nrng.standard_normal((n, 2))
        return z * np.array([sens["noise_omega_e"], sens["noise_omega_vehicle"]])
    return None


def _saturation(ctrl, res, scen, sens: dict, noise, inputs: dict | None = None) -> float:
    """The fraction of controller samples pinned at a torque limit while the driver's demand is at least
    SAT_MARGIN inside the limits (0 in open loop); ``inputs``: ``scen.sample_inputs()`` if at hand."""
    if ctrl is None or res.u_command is None or not res.u_command.size:
        return 0.0
    uc = res.u_command
    lo, hi = float(getattr(ctrl, "u_min", -np.inf)), float(getattr(ctrl, "u_max", np.inf))
    if getattr(ctrl, "u_max_w", np.zeros(0)).size:
        # the upper limit follows the measured engine speed (the full-load curve): as the loop saw it
        we = np.interp(np.arange(uc.size) * scen.dt, res.t, res["omega_e"])
        if noise is not None:
            we = we + noise[:uc.size, 0]
        q = float(sens.get("quant_omega_e", 0.0))
        if q > 0:
            we = np.round(we / q) * q
        hi = ctrl.upper_limit(we)
    # pinned at a limit that the driver's own demand does not touch (a closed throttle demanded
    # by the driver, T_e = u_min, is the driver's choice, not the law running out of authority)
    same = inputs is not None and inputs["T_e"].size == uc.size
    dem = np.asarray((inputs if same else scen.sample_inputs(uc.size))["T_e"], float)
    inside = (dem > lo + SAT_MARGIN) & (dem < hi - SAT_MARGIN)
    pinned = (uc <= lo + 1e-9) | (uc >= hi - 1e-6)
    return float(np.mean(pinned & inside))


def _simulation_checks(res, sat: float) -> dict:
    """The :data:`SIM_KEYS` columns: the simulator's status and counters, the energy residual, ``sat``."""
    return {
        "status": res.counters["status"],
        "sim_ok": 1.0 if res.counters["status"] == "ok" else 0.0,
        "energy_residual": float(res.energy.relative),
        "chatter_samples": float(res.counters["chatter_samples"]),
        "mode_repairs": float(res.counters["mode_repairs"]),
        "n_sim_events": float(res.counters["events"]),
        "u_saturation": sat,
    }


def _event_worst(evs: list[dict]) -> dict:
    """The :data:`EVENT_AGG_KEYS` columns: the worst over the events (each event also gets its
    ``first_shuffle_pp_rel``, the first peak-to-peak over |delta|)."""
    for e in evs:
        d = e.get("delta", math.nan)
        pp = e.get("first_shuffle_pp", math.nan)
        e["first_shuffle_pp_rel"] = pp / abs(d) if (math.isfinite(d) and abs(d) > 0) else math.nan
    row: dict[str, Any] = {}
    row["n_events"] = float(len(evs))
    row["response_delay"] = _nanmax(e["response_delay"] for e in evs)
    row["rise_time"] = _nanmax(e["rise_time"] for e in evs)
    row["event_peak_jerk"] = _nanmax(e["peak_jerk"] for e in evs)
    row["first_shuffle_pp"] = _nanmax(e["first_shuffle_pp"] for e in evs)
    row["first_shuffle_pp_rel"] = _nanmax(e["first_shuffle_pp_rel"] for e in evs)
    row["damping_ratio"] = _nanmin(e["damping_ratio"] for e in evs)
    # the frequency of the least damped event (the one the damping figure comes from)
    fr = [(e["damping_ratio"], e["shuffle_frequency_hz"]) for e in evs if not math.isnan(e["damping_ratio"])]
    row["shuffle_frequency_hz"] = min(fr)[1] if fr else math.nan
    # not settled within its window (NaN) is the worst case: it propagates
    row["settling_time"] = max((e["settling_time"] for e in evs), default=math.nan,
                               key=lambda x: math.inf if math.isnan(x) else x)
    row["overshoot"] = _nanmax(e["overshoot"] for e in evs)
    row["shuffle_band_energy"] = _nanmax(e["shuffle_band_energy"] for e in evs)
    row["event_vdv"] = _nanmax(e["vdv"] for e in evs)
    return row


def case_meta(case: Case, ctx: Context) -> dict:
    """A case's identity columns (:data:`META_KEYS`) and its ``param.<key>`` columns.

    Parameters
    ----------
    case : Case
    ctx : Context

    Returns
    -------
    dict
        Gear and speed (km/h) are the scenario's own where the case leaves them.
    """
    sens = case.sensors
    row: dict[str, Any] = {
        "case": case.index, "case_id": case.case_id, "sweep": case.sweep, "sample": case.sample,
        "controller": case.controller, "controller_kind": ctx.controllers[case.controller]["kind"],
        "scenario": case.scenario, "class": case.scenario_class,
        "gear": ctx.scenarios[case.scenario].initial.gear if case.gear is None else case.gear,
        "speed_kmh": ctx.scenarios[case.scenario].initial.speed_kmh if case.speed_kmh is None else case.speed_kmh,
        "seed": case.seed,
        "noise_omega_e": float(sens.get("noise_omega_e", 0.0)),
        "noise_omega_vehicle": float(sens.get("noise_omega_vehicle", 0.0)),
        "quant_omega_e": float(sens.get("quant_omega_e", 0.0)),
        "quant_omega_vehicle": float(sens.get("quant_omega_vehicle", 0.0)),
        "delay": int(sens.get("delay", 0)),
        "events": json.dumps(list(case.events)),
    }
    for k, v in case.params.items():
        row[PARAM_PREFIX + k] = v
    return row


# --------------------------------------------------------------------------
# replay
# --------------------------------------------------------------------------


def case_from_row(row: dict, ctx: Context) -> Case:
    """Rebuild a case from a stored row (its seed and parameters), without re-expanding the campaign.

    Parameters
    ----------
    row : dict
        A row as in ``indices.csv`` (values may be strings, as read by ``csv.DictReader``).
    ctx : Context
        The campaign's context.

    Returns
    -------
    Case
    """
    def num(v):
        return None if v in (None, "", "None") else float(v)

    params = {}
    for k, v in row.items():
        if k.startswith(PARAM_PREFIX) and v not in (None, ""):
            if isinstance(v, str):
                v = json.loads(v) if v.startswith("[") else float(v)
            if isinstance(v, float) and math.isnan(v):
                continue
            params[k[len(PARAM_PREFIX):]] = v
    ev = row.get("events", "[]")
    events = tuple(json.loads(ev) if isinstance(ev, str) else ev)
    scen = ctx.scenarios[row["scenario"]]
    # setting a scenario's own gear or speed again leaves it unchanged; a gear table is never overridden
    gear = None if isinstance(scen.inputs.gear, InputTable) else int(float(row["gear"]))
    speed = num(row["speed_kmh"])
    sens = {k: float(row[k]) for k in ("noise_omega_e", "noise_omega_vehicle", "quant_omega_e",
                                      "quant_omega_vehicle")}
    sens["delay"] = int(float(row["delay"]))
    return Case(index=int(float(row["case"])), case_id=str(row["case_id"]), sweep=str(row["sweep"]),
                sample=int(float(row["sample"])), controller=str(row["controller"]), scenario=str(row["scenario"]),
                scenario_class=str(row["class"]),
                gear=gear, speed_kmh=speed,
                params=params, seed=int(row["seed"]), sensors=sens, events=events)


def replay_case(campaign: Campaign | str, ident: str | int, keep: bool = True) -> CaseRun:
    """Run one case of a campaign alone: ``replay_case("verification/campaigns/ci.toml", "tips.0003.damper")``.

    Parameters
    ----------
    campaign : Campaign or str
        A campaign, a path or a name in verification/campaigns/.
    ident : str or int
        The case id or index.
    keep : bool
        Keep the simulation result and the backlash report (see :func:`run_case`).

    Returns
    -------
    CaseRun
    """
    if not isinstance(campaign, Campaign):
        campaign = load_campaign(campaign_path(campaign))
    case = find_case(expand(campaign), ident)
    return run_case(case, Context.of(campaign), keep=keep)


__all__ = [
    "BUILT_CONTROLLERS_KEPT",
    "EVENT_AGG_KEYS",
    "INDEX_KEYS",
    "META_KEYS",
    "PARAM_PREFIX",
    "PER_EVENT_KEYS",
    "SAT_MARGIN",
    "SIM_KEYS",
    "TRACE_KEYS",
    "CasePlant",
    "CaseRun",
    "build_controller",
    "case_from_row",
    "check_controller",
    "check_controllers",
    "case_meta",
    "case_plant",
    "case_row",
    "replay_case",
    "run_case",
]
