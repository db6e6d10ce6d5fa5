"""Campaign cases: expansion with seeds, one case's run, its row of indices.

Expansion (:func:`expand`) walks every ``[[sweep]]`` in order:

    scenario x operating point x grid point x draw  ->  a plant sample
    plant sample x controller                       ->  a case

Every plant sample gets a seed from ``numpy.random.SeedSequence(campaign
seed, spawn_key=(crc32(sweep name), sample index))``; its 63-bit integer
``seed`` is stored with the case.  From that seed two independent streams
are spawned: stream 0 draws the Monte Carlo parameters (in the order the
``random`` table lists them), stream 1 the sensor noise.  All controllers
of a sweep see the same plant samples and the same noise (common random
numbers), so their indices compare case by case.

A case carries everything needed to run it alone (:class:`Case`: scenario
name, gear, speed, the absolute parameter values, the seed, the sensor
settings, the event times): :func:`run_case` is a pure function of the case
and the campaign's resolved context (vehicle, scenarios, controllers), which
is what makes serial, process-pool and Dask runs bit-identical and any case
replayable (:func:`replay_case`, :func:`case_from_row`).
"""

from __future__ import annotations

import itertools
import json
import math
import threading
import zlib
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from drivesynth.base.errors import InputError, SpecError
from drivesynth.models.detailed.params import build_params
from drivesynth.sim.controllers import LinearController, speed_difference_damper
from drivesynth.sim.simulate import simulate
from drivesynth.spec.campaign import (
    INPUT_PARAMETERS,
    Campaign,
    Factor,
    GainFile,
    campaign_path,
    load_campaign,
    nominal_value,
    scale_value,
)
from drivesynth.spec.scenario import InputTable, Scenario
from drivesynth.spec.sweep import apply_inputs
from drivesynth.verify.backlash import BACKLASH_KEYS, backlash_report
from drivesynth.verify.indices import prepare_trace, trace_indices
from drivesynth.verify.manoeuvre import MANOEUVRE_INDEX_KEYS, manoeuvre_indices

#: Event detection from the scenario's inputs (when a scenario gives no events):
#: a T_e table segment changing by at least this much (N m) ...
EVENT_MIN_TE_STEP = 10.0
#: ... within at most this time (s) is a pedal step starting at the segment start;
EVENT_MAX_RAMP = 0.5
#: a T_brake change of at least this much (N m) within EVENT_MAX_RAMP is a brake event;
EVENT_MIN_BRAKE_STEP = 100.0
#: events closer than this (s) to an earlier one are merged into it,
EVENT_MERGE = 0.3
#: and events later than duration - EVENT_TAIL (s) are dropped (no window to judge).
EVENT_TAIL = 0.5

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
# the case
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """Everything that defines one run (picklable, JSON-able)."""

    index: int
    case_id: str
    sweep: str
    sample: int
    controller: str
    scenario: str
    scenario_class: str
    gear: int | None             # None: the scenario's own
    speed_kmh: float | None      # None: the scenario's own
    params: dict = field(default_factory=dict)   # dotted key -> absolute value (number or list)
    seed: int = 0
    sensors: dict = field(default_factory=dict)
    events: tuple = ()

    def to_json(self) -> dict:
        """The case as plain JSON-able data (``class`` for the scenario class)."""
        return {"index": self.index, "case_id": self.case_id, "sweep": self.sweep, "sample": self.sample,
                "controller": self.controller, "scenario": self.scenario, "class": self.scenario_class,
                "gear": self.gear, "speed_kmh": self.speed_kmh, "params": dict(self.params), "seed": self.seed,
                "sensors": dict(self.sensors), "events": list(self.events)}


@dataclass
class Context:
    """The campaign's resolved data that every case needs (sent once to each worker)."""

    vehicle: Any                      # Vehicle
    scenarios: dict                   # name -> Scenario
    controllers: dict                 # name -> controller spec dict (kind, ...)
    campaign_source: str = "<memory>"
    plan_starts: dict = field(default_factory=dict)   # scenario name -> the plan's t_start (plan = scenarios)

    @classmethod
    def of(cls, campaign: Campaign) -> Context:
        """The context of a resolved campaign (gain files loaded, controller specs as dicts).

        Parameters
        ----------
        campaign : Campaign

        Returns
        -------
        Context
        """
        ctrls = {}
        for name, c in campaign.controllers.items():
            if isinstance(c, GainFile):
                g = campaign.gains[name]
                ctrls[name] = {"kind": "gain_file", "file": g["_path"],
                               "gains": {k: v for k, v in g.items() if k != "_path"}}
            else:
                ctrls[name] = c.model_dump()
        starts = {name: p["t_start"] for name, p in campaign.plans.items()}
        return cls(campaign.vehicle, dict(campaign.scenario_specs), ctrls, campaign.source, starts)


def _spawn_key(name: str) -> int:
    return zlib.crc32(name.encode("utf-8"))


def sample_seed(campaign_seed: int, sweep_name: str, sample: int) -> int:
    """The 63-bit seed of one plant sample (see the module docstring).

    Parameters
    ----------
    campaign_seed : int
        The campaign's master seed.
    sweep_name : str
        The sweep (its crc32 is the first spawn key).
    sample : int
        The plant sample's index in the sweep.

    Returns
    -------
    int
    """
    ss = np.random.SeedSequence(int(campaign_seed), spawn_key=(_spawn_key(sweep_name), int(sample)))
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


def streams(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """The two random streams of a case seed.

    Parameters
    ----------
    seed : int
        A case seed (:func:`sample_seed`).

    Returns
    -------
    (numpy.random.Generator, numpy.random.Generator)
        The parameter stream and the sensor-noise stream.
    """
    return (np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(0,))),
            np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(1,))))


def demand_events(scen: Scenario) -> tuple[float, ...]:
    """Pedal-step (and brake) event times from the scenario's T_e / T_brake tables.

    A T_e change of at least :data:`EVENT_MIN_TE_STEP` N m (T_brake: :data:`EVENT_MIN_BRAKE_STEP`) within
    :data:`EVENT_MAX_RAMP` s is an event; events closer than :data:`EVENT_MERGE` s to an earlier one are
    merged into it, and those in the last :data:`EVENT_TAIL` s dropped.

    Parameters
    ----------
    scen : Scenario

    Returns
    -------
    tuple of float
        Event times (s), sorted.
    """
    ev: list[float] = []
    for name, min_step in (("T_e", EVENT_MIN_TE_STEP), ("T_brake", EVENT_MIN_BRAKE_STEP)):
        sig = getattr(scen.inputs, name)
        if not isinstance(sig, InputTable):
            continue
        t, v = list(sig.t), list(sig.value)
        if sig.interp == "step":
            ev += [t[i] for i in range(1, len(t)) if abs(v[i] - v[i - 1]) >= min_step]
        else:
            ev += [t[i] for i in range(len(t) - 1)
                   if abs(v[i + 1] - v[i]) >= min_step and t[i + 1] - t[i] <= EVENT_MAX_RAMP]
    out: list[float] = []
    for e in sorted(ev):
        if e > scen.duration - EVENT_TAIL:
            continue
        if out and e - out[-1] < EVENT_MERGE:
            continue
        out.append(float(e))
    return tuple(out)


def modified_scenario(scen: Scenario, gear: int | None, speed: float | None, params: dict,
                      label: str = "<case>") -> Scenario:
    """The scenario with a case's gear, initial speed and input parameters applied.

    Parameters
    ----------
    scen : Scenario
    gear : int or None
        The gear (None: the scenario's own).
    speed : float or None
        The initial speed (km/h; None: the scenario's own).
    params : dict
        The case's parameters; those of the inputs (``inputs.*``) are applied here.
    label : str
        Where the modified scenario comes from (for error messages).

    Returns
    -------
    Scenario
        ``scen`` itself when nothing changes.
    """
    inputs = {k: v for k, v in params.items() if k in INPUT_PARAMETERS and not k.startswith("sensors.")}
    if gear is None and speed is None and not inputs:
        return scen
    d = scen.model_dump(mode="json")
    if gear is not None:
        d["initial"]["gear"] = int(gear)
        d["inputs"]["gear"] = int(gear)
    if speed is not None:
        d["initial"]["speed_kmh"] = float(speed)
    apply_inputs(d, inputs)
    return Scenario.from_dict(d, source=label)


def case_events(entry_events, scen: Scenario, params: dict) -> tuple[float, ...]:
    """The event times (s) of a case: the scenario entry's own, moved with ``inputs.pedal_time``, or those
    of its (modified) scenario's inputs (:func:`demand_events`).

    Parameters
    ----------
    entry_events : tuple of float or None
        ``[scenarios.NAME].events`` of the campaign.
    scen : Scenario
        The case's modified scenario.
    params : dict
        The case's parameters.

    Returns
    -------
    tuple of float
    """
    if entry_events is None:
        return demand_events(scen)
    dt = float(params.get("inputs.pedal_time", 0.0))
    return tuple(float(e) + dt for e in entry_events)


#: The most cases a campaign may expand to unless the caller raises it (``drivesynth verify --max-cases``):
#: at about 50 ms a case, 200 000 cases are some hours on two cores.
MAX_CASES = 200_000


def count_cases(campaign: Campaign) -> dict[str, int]:
    """How many cases each sweep expands to, without expanding it.

    A sweep's count is scenarios x operating points x grid points (the product of its grid's value
    counts) x draws x controllers.

    Parameters
    ----------
    campaign : Campaign

    Returns
    -------
    dict
        Sweep name -> its case count (an int, however large).
    """
    out = {}
    for sw in campaign.sweep:
        n_grid = math.prod(len(g.factor) if isinstance(g, Factor) else len(g) for g in sw.grid.values())
        out[sw.name] = (len(sw.scenarios) * len(sw.operating_points()) * n_grid * int(sw.draws)
                        * len(sw.controllers))
    return out


def check_case_count(campaign: Campaign, max_cases: int = MAX_CASES) -> int:
    """The campaign's case count; SpecError (one line) when it exceeds ``max_cases``.

    Parameters
    ----------
    campaign : Campaign
    max_cases : int
        The cap.

    Returns
    -------
    int
        The total number of cases.
    """
    counts = count_cases(campaign)
    total = sum(counts.values())
    if total > max_cases:
        big = max(counts, key=counts.get)
        raise SpecError(f"{campaign.source}: the campaign expands to {total:,} cases (sweep {big}: "
                        f"{counts[big]:,} = scenarios x operating points x grid points x draws x controllers), "
                        f"more than the cap of {max_cases:,}; fix: thin the grids or the draws, or raise the cap "
                        "with --max-cases")
    return total


def expand(campaign: Campaign, max_cases: int = MAX_CASES) -> list[Case]:
    """All cases of the campaign, in a fixed order (see the module docstring).

    Every drawn vehicle is validated here, so that a draw outside a
    parameter's valid range is a SpecError before anything runs.

    Parameters
    ----------
    campaign : Campaign

    Returns
    -------
    list of Case

    Raises
    ------
    drivesynth.base.errors.SpecError
        When a draw lies outside a parameter's valid range, or the campaign has more than ``max_cases``
        cases (:func:`check_case_count`, before anything is drawn).
    """
    check_case_count(campaign, max_cases)
    cases: list[Case] = []
    veh = campaign.vehicle
    file = campaign.source
    for si, sw in enumerate(campaign.sweep):
        grid_keys = list(sw.grid)
        grid_vals = []
        for k in grid_keys:
            g = sw.grid[k]
            if isinstance(g, Factor):
                nom = nominal_value(veh, k)
                grid_vals.append([scale_value(nom, f) for f in g.factor])
            else:
                grid_vals.append([float(x) for x in g])
        sensors = sw.sensors.model_dump()
        sample = 0
        for sname in sw.scenarios:
            scen = campaign.scenario_specs[sname]
            entry = campaign.scenarios[sname]
            for gear, speed in sw.operating_points():
                for combo in itertools.product(*grid_vals) if grid_keys else [()]:
                    for _draw in range(sw.draws):
                        seed = sample_seed(campaign.seed, sw.name, sample)
                        prng, _ = streams(seed)
                        params: dict[str, Any] = dict(zip(grid_keys, combo))
                        for k, dist in sw.random.items():
                            x = dist.draw(prng)
                            params[k] = scale_value(nominal_value(veh, k), x) if dist.relative else x
                        _check_params(veh, params, file, f"sweep[{si}] ({sw.name}) sample {sample}")
                        mscen = modified_scenario(scen, gear, speed, params,
                                                  label=f"{file}: sweep[{si}] ({sw.name}) sample {sample}")
                        events = case_events(entry.events, mscen, params)
                        for cname in sw.controllers:
                            cases.append(Case(
                                index=len(cases), case_id=f"{sw.name}.{sample:04d}.{cname}", sweep=sw.name,
                                sample=sample, controller=cname, scenario=sname,
                                scenario_class=entry.scenario_class, gear=gear, speed_kmh=speed,
                                params=params, seed=seed, sensors=sensors, events=events))
                        sample += 1
    return cases


def _check_params(veh, params: dict, file: str, where: str) -> None:
    vp = {k: v for k, v in params.items() if k not in INPUT_PARAMETERS}
    for k, v in params.items():
        if k in INPUT_PARAMETERS:
            _, lo, hi, what = INPUT_PARAMETERS[k]
            if not lo <= v <= hi:
                raise SpecError(f"{file}: {where}: {k}: draws {v:.6g}, outside {lo:g} to {hi:g} ({what}); "
                                f"fix: narrow the distribution of {k}")
    if vp:
        veh.model_copy_with(vp, label=f"{file}: {where} (drawn parameters)", key_prefix="")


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
        A controller spec of :class:`Context` (``kind`` open_loop, damper or gain_file).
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

    def simulate(self):
        """The case's run on H_M (:func:`drivesynth.sim.simulate.simulate`): a SimulationResult."""
        s = self.sensors
        return simulate(self.vehicle, self.scenario, controller=self.controller, y_noise=self.noise,
                        y_quant=(s.get("quant_omega_e", 0.0), s.get("quant_omega_vehicle", 0.0)),
                        delay=int(s.get("delay", 0)), P=self.P)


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
    return CasePlant(scen, veh, ctrl, build_params(veh), _sensor_noise(case, scen.n_samples), case.sensors)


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


def find_case(cases: list[Case], ident: str | int) -> Case:
    """A case by its id (``"tips.0003.damper"``) or its integer index.

    Parameters
    ----------
    cases : list of Case
    ident : str or int

    Returns
    -------
    Case

    Raises
    ------
    drivesynth.base.errors.InputError
        When there is no such case (naming some ids that exist).
    """
    s = str(ident)
    for c in cases:
        if c.case_id == s:
            return c
    if s.isdigit() and int(s) < len(cases):
        return cases[int(s)]
    near = [c.case_id for c in cases if c.case_id.startswith(s.split(".")[0])][:3] or [c.case_id for c in cases[:3]]
    raise InputError(f"--case {s}: no such case in the campaign ({len(cases)} cases); "
                     f"fix: give a case id from indices.csv, e.g. {', '.join(near)}, or an index 0..{len(cases) - 1}")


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
    "Case",
    "CasePlant",
    "CaseRun",
    "Context",
    "EVENT_AGG_KEYS",
    "INDEX_KEYS",
    "META_KEYS",
    "PARAM_PREFIX",
    "PER_EVENT_KEYS",
    "SIM_KEYS",
    "TRACE_KEYS",
    "build_controller",
    "case_from_row",
    "case_meta",
    "case_plant",
    "case_row",
    "case_events",
    "demand_events",
    "expand",
    "find_case",
    "modified_scenario",
    "replay_case",
    "run_case",
    "sample_seed",
    "streams",
]
