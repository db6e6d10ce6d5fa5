"""The model verbs: ``info``, ``check``, ``simulate``, ``reduce`` and ``compare``.

Verbs only: each composes the stages (spec, models, sim, reduction, verify, report) and prints.  The
stages are imported inside the commands, so that ``drivesynth --help`` and the light verbs start fast.
Plausibility warnings (:mod:`drivesynth.spec.plausibility`) go to stderr through :func:`print_warnings`
(``check``, ``simulate``; ``verify`` through :func:`warn_campaign`).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from drivesynth.base.errors import InputError

__all__ = ["add_parsers", "cmd_check", "cmd_compare", "cmd_info", "cmd_reduce", "cmd_simulate", "print_warnings",
           "warn_campaign"]


def _vehicle(path):
    from drivesynth.spec import default_vehicle_path, load_vehicle

    return load_vehicle(path or default_vehicle_path())


def cmd_info(args):
    from drivesynth.models.detailed import describe

    veh = _vehicle(args.vehicle)
    d = describe(veh.n_gears)
    d["vehicle"] = {"name": veh.meta.name, "source": str(veh.source), "spec_hash": veh.spec_hash,
                    "forward_gears": veh.n_gears}
    if args.json:
        print(json.dumps(d, indent=2))
        return 0
    hm = d["H_M"]
    print(f"vehicle {veh.meta.name}  ({veh.source}, sha256 {veh.spec_hash[:12]})")
    print(f"H_M: {hm['continuous_states']} continuous states, {hm['discrete_states']} discrete states "
          f"({hm['discrete_states_including_transient']} counting the tire's initial Start state)")
    print(f"  discrete states = {hm['discrete_states_formula']}, N = {veh.n_gears} forward gears")
    print("\ncontinuous states:")
    for s in hm["states"]:
        print(f"  {s['name']:<14} [{s['unit']:<5}]  {s['description']}")
    print("\nFSMs (CSV integer columns):")
    for f in hm["fsms"]:
        st = ", ".join(f"{k} {v}" for k, v in f["states"].items())
        print(f"  {f['name']:<15} {f['n_states']} states: {st}")
    print("\ninputs: " + ", ".join(f"{i['name']} [{i['unit']}]" for i in hm["inputs"]))
    return 0


def print_warnings(warnings) -> None:
    """Print plausibility warnings (:class:`drivesynth.spec.plausibility.SpecWarning`) on stderr, one line each:
    ``drivesynth: warning: <field>: <why>; check <what>``."""
    for w in warnings:
        print(f"drivesynth: {w.line}", file=sys.stderr, flush=True)


def warn_campaign(campaign) -> None:
    """Print the plausibility warnings of a resolved campaign's vehicle and of its scenarios' plants on stderr."""
    from drivesynth.spec.plausibility import plant_warnings

    print_warnings(plant_warnings(campaign.vehicle, campaign.scenario_specs))


def cmd_check(args):
    """Validate each file as the verb that reads it does, and print its plausibility warnings.

    A vehicle and a scenario (applied to ``--vehicle`` or the default vehicle) as ``simulate`` reads
    them; a campaign as ``verify`` does before running anything (its files, gain files and their
    controllers, its requirements against the index names and the campaign's controllers, its case
    count against the cap, every drawn plant); a requirements file against the index names; design
    settings as ``drivesynth design`` reads them (their gears and per-gear lists against ``--vehicle`` or
    the default vehicle); a gain file (.json) as a campaign reads it, its
    controller built.  Nothing is written.
    """
    from drivesynth.spec import load_vehicle

    veh = load_vehicle(args.vehicle) if args.vehicle else None
    for p in args.specs:
        what, warnings = _check_one(Path(p), veh, args)
        print(f"{p}: ok ({what})")
        print_warnings(warnings)
    return 0


def _check_one(p: Path, veh, args):
    """(what the file is, its plausibility warnings) for one file of ``check``; SpecError on a problem."""
    from drivesynth.spec.common import read_toml

    if p.suffix.lower() == ".json":
        return _check_gain_file(p, veh)
    if p.name == "drivesynth.toml":
        return _check_marker(p)
    data = read_toml(p)
    others = "engine" not in data and "scenario" not in data
    if "campaign" in data and others:
        return _check_campaign(p, args)
    if ("requirement" in data or "requirements" in data) and others:
        return _check_requirements(p)
    kind = _settings_kind(data) if others else None
    if kind is not None:
        from drivesynth.synth.registry import KINDS

        mod = KINDS[kind].load()
        st = getattr(mod, KINDS[kind].load_settings)(p)
        st.check_vehicle(veh if veh is not None else _vehicle(None), str(p))   # gears and per-gear lists
        return f"{kind} design settings", []
    return _check_spec(p, veh)


def _check_marker(p: Path):
    """A project's marker file: its table, and the vehicle it names."""
    from drivesynth.spec import default_vehicle_path, load_vehicle
    from drivesynth.spec.project import project_file

    root = p.absolute().parent
    proj = project_file(root)
    hit = default_vehicle_path(root)          # as every command of that project finds it
    veh = load_vehicle(hit)
    return f"project marker of {proj.project.name}, vehicle {veh.meta.name} ({hit})", []


def _check_spec(p: Path, veh):
    """A vehicle, or a scenario applied to ``veh`` (default: the default vehicle), as ``simulate`` reads them."""
    from drivesynth.spec import Scenario, load_any
    from drivesynth.spec.plausibility import plant_warnings

    spec = load_any(p)
    if isinstance(spec, Scenario):
        base = veh if veh is not None else _vehicle(None)
        spec.apply_to(base)
        return f"scenario, sha256 {spec.spec_hash[:12]}, on vehicle {base.meta.name}", \
            plant_warnings(base, {spec.name: spec})
    return f"{type(spec).__name__.lower()}, sha256 {spec.spec_hash[:12]}", plant_warnings(spec)


def _check_campaign(p: Path, args):
    """A campaign, checked as ``verify`` checks it before running a case."""
    from drivesynth.spec.plausibility import plant_warnings
    from drivesynth.verify.case_run import check_controllers
    from drivesynth.verify.cases import MAX_CASES, check_case_count, expand
    from drivesynth.verify.run import as_campaign, load_campaign_requirements

    camp = as_campaign(p)
    load_campaign_requirements(camp)
    cap = args.max_cases if args.max_cases is not None else MAX_CASES
    if cap < 1:
        raise InputError(f"--max-cases {cap}: must be >= 1; fix: give the most cases the campaign may have")
    n = check_case_count(camp, cap)
    expand(camp, cap)                       # every drawn plant validated
    check_controllers(camp)                 # every gain file's controller built, as verify does
    return (f"campaign, sha256 {camp.spec_hash[:12]}, {n} cases", plant_warnings(camp.vehicle, camp.scenario_specs))


def _check_requirements(p: Path):
    """A requirements file, its index names checked as ``verify`` checks them."""
    from drivesynth.spec import load_requirements
    from drivesynth.verify.verdicts import check_requirements

    reqs = load_requirements(p)
    check_requirements(reqs)
    return f"requirements, sha256 {reqs.spec_hash[:12]}, {len(reqs.requirement)} requirements", []


def _check_gain_file(p: Path, veh):
    """A gain file, checked as a campaign checks it (against ``veh`` when given), its controller built."""
    from drivesynth.spec.controllers import PLAN_KINDS, check_gain_file
    from drivesynth.spec.plan import scenario_from_gains
    from drivesynth.spec.plausibility import SpecWarning

    data = check_gain_file(p, veh)
    if "format" not in data:
        _design_controller(data, str(p))
        return "plain state-space gain file", []
    if data["kind"] in PLAN_KINDS:           # its replay scenario, as a campaign's plan = FILE makes it
        try:
            scenario_from_gains(data)
        except (KeyError, IndexError, TypeError, ValueError) as exc:
            raise InputError(f"{p}: the {data['kind']} plan has no usable replay schedule ({type(exc).__name__}: "
                             f"{exc}); fix: re-run drivesynth design {data['kind']}") from None
    _design_controller(data, str(p))
    warnings = []
    want = data["vehicle"].get("spec_hash")
    if veh is None:
        default = _vehicle(None)
        if want != default.spec_hash:
            warnings.append(SpecWarning(
                "vehicle.spec_hash", f"{p} was designed for vehicle {data['vehicle'].get('name')!r} (sha256 "
                f"{str(want)[:12]}), not the default vehicle (sha256 {default.spec_hash[:12]})",
                "--vehicle with the vehicle it is for, or design it again (drivesynth design "
                f"{data['kind']})"))
    return f"{data['kind']} gain file, designed for vehicle {data['vehicle'].get('name')}", warnings


def _design_controller(data: dict, where: str) -> None:
    """Build a gain file's controller from its content, as a case does (InputError if it cannot be)."""
    from drivesynth.verify.case_run import check_controller

    check_controller(data, where)


def _settings_kind(data: dict) -> str | None:
    """The design kind whose settings file has these tables (lqr, mpc, shift, launch), else None."""
    if "lqr" in data or "kalman" in data:
        return "lqr"
    if "horizon" in data or "osqp" in data:
        return "mpc"
    if "condition" in data:
        cond, design = data.get("condition"), data.get("design")
        shift = (isinstance(cond, dict) and ("from_gear" in cond or "to_gear" in cond)) or \
            (isinstance(design, dict) and "variant" in design)
        return "shift" if shift else "launch"
    return None


_OUT_KINDS = {".csv": "to_csv", ".mat": "to_mat"}


def cmd_simulate(args):
    from drivesynth.reduction import simulate
    from drivesynth.spec import load_scenario, scenario_path

    for opt, p, kinds in (("--out", args.out, (".csv", ".mat")), ("--events", args.events, (".csv",)),
                          ("--plot", args.plot, (".png",))):
        if p is not None:
            p = Path(p)
            if p.suffix.lower() not in kinds:
                raise InputError(f"{opt} {p}: unknown file type '{p.suffix}'; fix: use one of {', '.join(kinds)}")
            if not p.parent.exists():
                raise InputError(f"{opt} {p}: folder {p.parent} does not exist; fix: create it first")
    from drivesynth.spec.plausibility import plausibility_warnings

    base = _vehicle(args.vehicle)
    scen = load_scenario(scenario_path(args.scenario)).for_vehicle(base)   # relative inputs: --vehicle's numbers
    veh = scen.apply_to(base)
    print_warnings(plausibility_warnings(veh))
    ctrl = None
    if args.controller:
        from drivesynth.synth.registry import controller_for_run

        ctrl = controller_for_run(args.controller, base, scen, plant=veh)
    if args.method == "exact" and args.model != "HM":
        raise InputError("--method exact: only for the detailed model; fix: drop --model Hm or use --method fast")
    res = simulate(veh, scen, controller=ctrl, method=args.method, model=args.model)
    if args.out:
        getattr(res, _OUT_KINDS[Path(args.out).suffix.lower()])(args.out)
    if args.events:
        res.events_to_csv(args.events)
    if args.plot:
        from drivesynth.report.plots import plot_result

        plot_result(res, args.plot)
    if args.json:
        print(json.dumps(res.summary(), indent=2, default=float))
    else:
        _print_summary(res, args)
    return 0 if res.ok else 1


def _print_summary(res, args):
    c = res.counters
    print(f"{res.model} {res.scenario} on {res.vehicle} ({res.method} path): {c['status']}, "
          f"{res.t[-1]:.2f} s simulated in {res.wall_time_s * 1e3:.1f} ms"
          + (" (including the one-time compilation; cached from now on)" if c.get("includes_compilation") else ""))
    print(f"  steps {c['accepted_steps']} (+{c['rejected_steps']} rejected), events {c['events']}, "
          f"backlash contacts {len(res.backlash_contacts())}, chatter samples {c['chatter_samples']}")
    e = res.energy
    print(f"  energy balance: W_in {e.w_in:.1f} J = dE_kin {e.d_kinetic:.1f} + dE_el {e.d_elastic:.2f} "
          f"+ W_tire {e.w_tire:.2f} + W_slope {e.w_slope:.1f} + W_diss {e.w_diss:.1f} + W_reset {e.w_reset:.2f}"
          f"  (relative residual {e.relative:.1e})")
    cp = res.clutch_power
    print(f"  clutch power balance (eq. 28): relative residual {cp.residual_rel:.1e}, slip loss {cp.slip_loss_J:.1f} J")
    a = res["a_vehicle"]
    print(f"  final speed {res['v_vehicle_kmh'][-1]:.2f} km/h, engine {res['engine_speed_rpm'][-1]:.0f} rpm, "
          f"acceleration {a.min():.2f} .. {a.max():.2f} m/s^2")
    for opt in ("out", "events", "plot"):
        p = getattr(args, opt)
        if p:
            print(f"  wrote {p}")


def cmd_reduce(args):
    from drivesynth.base.io import atomic_write_text
    from drivesynth.reduction import reduce

    if args.out is not None:
        p = Path(args.out)
        if p.suffix.lower() != ".json":
            raise InputError(f"--out {p}: unknown file type '{p.suffix}'; fix: use a .json file")
        if not p.parent.exists():
            raise InputError(f"--out {p}: folder {p.parent} does not exist; fix: create it first")
    veh = _vehicle(args.vehicle)
    rm = reduce(veh, b_method=args.b_method)
    d = rm.to_dict()
    text = json.dumps(d, indent=2)
    if args.out:
        atomic_write_text(args.out, text + "\n")
    if args.json:
        print(text)
        return 0
    fr, kc = d["fits"]["friction_line"], d["fits"]["clutch_spring_line"]
    how = {"lsq": "least squares of H_m's step response on H_M's",
           "decay": "H_M's damping ratio matched"}[args.b_method]
    print(f"H_m of vehicle {veh.meta.name} (sha256 {veh.spec_hash[:12]}); b_i: {how}")
    print(f"  b_e {rm.b_e:.5g} N m s/rad, T_offset {rm.T_offset:.5g} N m  (T_fric line at {fr['t_engine_C']:g} C "
          f"over {fr['omega_range'][0]:.1f}..{fr['omega_range'][1]:.1f} rad/s; rms {fr['rms_N_m']:.2f} N m, "
          f"worst {fr['max_abs_N_m']:.2f} N m at {fr['max_abs_at_omega']:.0f} rad/s)")
    print(f"  K_clutch {rm.K_clutch:.5g} N m/rad (springs between the stops, {kc['alpha_range'][0]:.4g}.."
          f"{kc['alpha_range'][1]:.4g} rad; rms {kc['rms_N_m']:.1f} N m)")
    print(f"  J_e {rm.J_e:.4g}, J_clutch_eq {rm.J_clutch_eq:.4g}, J_v_eq {rm.J_v_eq:.5g} kg m^2; "
          f"b_v_eq {rm.b_v_eq:.4g} N m s/rad; mu_d {rm.mu_d:.4g}")
    print()
    print("  gear   ratio   k_i[N m/rad]  b_i[N m s/rad]  f_n[Hz]  f_d[Hz]  zeta   |  H_M f_d[Hz]  zeta   f_d err"
          "  fit resid")
    rows = d["gears"] + ([d["reverse"]] if d["reverse"] else [])
    for g in rows:
        f = g["b_fit"] or {}
        hm = (f"{f['f_HM_hz']:11.3f}  {f['zeta_HM']:.3f}  {100 * (g['f_d_hz'] / f['f_HM_hz'] - 1):+6.2f} %  "
              f"{f['residual']:.4f}") if f.get("method") in ("lsq", "decay") else "(given)"
        name = "R" if g["gear"] < 0 else str(g["gear"])
        print(f"  {name:>4} {g['ratio']:7.3f} {g['k']:13.1f} {g['b']:15.3f} {g['f_n_hz']:8.3f} {g['f_d_hz']:8.3f}"
              f"  {g['zeta']:.3f}  |  {hm}")
    if args.out:
        print(f"\n  wrote {args.out}")
    return 0


def cmd_compare(args):
    from drivesynth.base.io import check_output_folder
    from drivesynth.report.comparison import write_comparison
    from drivesynth.spec import load_scenario, scenario_path
    from drivesynth.spec.project import write_root
    from drivesynth.verify.agreement import SCENARIOS

    default = args.out is None
    out = write_root() / "reports" / "compare" if default else Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: is a file, not a folder; fix: give a folder for the JSON and PNG files")
    if not out.exists():
        if not default and not out.parent.exists():
            raise InputError(f"--out {out}: folder {out.parent} does not exist; fix: create it first")
    scenarios = tuple(args.scenario) if args.scenario else SCENARIOS
    for name in scenarios:
        load_scenario(scenario_path(name))   # bad names fail here, before any work
    # the folder is replaced as a whole (nothing is created before the runs)
    check_output_folder(out, "comparison.json", "comparison", "comparison.json and one PNG per scenario")
    veh = _vehicle(args.vehicle)
    cmp = write_comparison(veh, out, scenarios=scenarios)
    if args.json:
        print(json.dumps(cmp, indent=2, default=float))
        return 0
    print(f"H_m vs H_M on vehicle {veh.meta.name} (b_i method {cmp['b_method']})")
    print("  shuffle   gear  H_m f_d[Hz]  zeta   H_M f_d[Hz]  zeta   error")
    for r in cmp["shuffle"]:
        hM = r["H_M"] or {}
        err = f"{100 * r['f_rel_error']:+6.2f} %" if r["f_rel_error"] is not None else "n/a"
        print(f"  {'':8}  {r['gear']:4}  {r['H_m']['f_d_hz']:10.3f}  {r['H_m']['zeta']:.3f}  "
              f"{hM.get('f_d_hz', float('nan')):10.3f}  {hM.get('zeta', float('nan')):.3f}  {err}")
    print("  scenario             Slip H_m/H_M [s]   Close H_m/H_M [s]   steady-state v error  (H_m with table T_fric)")
    for name, s in cmp["scenarios"].items():
        ct = s["clutch_time_s"]
        ss = s["steady_state"]["v_rel_error"]
        ssd = s["table_friction_diagnostic"]["steady_state"]["v_rel_error"]
        print(f"  {name:<20} {ct['H_m']['Slip']:6.3f} / {ct['H_M']['Slip']:6.3f}    {ct['H_m']['Close']:6.3f} / "
              f"{ct['H_M']['Close']:6.3f}     {100 * ss:+7.3f} %           ({100 * ssd:+.3f} %)")
    print("  targets: " + ", ".join(f"{k} {'met' if v['met'] else 'MISSED'}" for k, v in cmp["targets"].items()))
    print(f"  wrote {', '.join(cmp['files'])}")
    return 0


def add_parsers(sub) -> None:
    """Register ``info``, ``check``, ``simulate``, ``reduce`` and ``compare`` on an argparse subparsers object."""
    s = sub.add_parser("info", help="states, FSMs and counts of the models")
    s.add_argument("--vehicle", help="vehicle spec (default: specs/vehicles/default.toml)")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_info)

    s = sub.add_parser("check", help="validate spec, campaign, requirements, settings and gain files, nothing else",
                       description="Validate each file as the verb that reads it does (a campaign as verify does "
                       "before its first case) and print plausibility warnings on stderr. Exit 0 all valid, "
                       "2 the first invalid one (one line naming the key and the fix).")
    s.add_argument("specs", nargs="+", metavar="FILE",
                   help="a vehicle, scenario, campaign, requirements or design-settings .toml, or a gain .json")
    s.add_argument("--vehicle", help="the vehicle scenarios, design settings and gain files are checked against "
                   "(default: specs/vehicles/default.toml; a gain file for another vehicle is then only a warning)")
    s.add_argument("--max-cases", type=int, metavar="N", default=None,
                   help="the most cases a campaign may expand to (default 200000, as verify)")
    s.set_defaults(func=cmd_check)

    s = sub.add_parser("simulate", help="simulate a scenario on H_M")
    s.add_argument("--vehicle", help="vehicle spec or name (default: the project's vehicle, drivesynth.toml)")
    s.add_argument("--scenario", default="tip_in_2nd",
                   help="scenario file or name in specs/scenarios (default: tip_in_2nd)")
    s.add_argument("--method", choices=("fast", "exact", "reference"), default="fast",
                   help="fast: compiled event-locating DP5; exact: the per-mode exponential path (H_M only, "
                   "docs/model.md); reference: scipy solve_ivp DOP853 at 1e-10")
    s.add_argument("--out", help="trace file: .csv (columns name[unit]) or .mat")
    s.add_argument("--events", help="event log .csv")
    s.add_argument("--plot", help="plot .png")
    s.add_argument("--model", choices=("HM", "Hm"), default="HM",
                   help="HM: the detailed model (Sec. 2); Hm: the reduced model (Sec. 4, solve_ivp event driver)")
    s.add_argument("--json", action="store_true", help="print the run summary as JSON")
    s.add_argument("--controller", help="gain file .json from drivesynth design (default: open loop)")
    s.set_defaults(func=cmd_simulate)

    s = sub.add_parser("reduce",
                       help="the reduced model H_m of a vehicle (Sec. 4): parameters and per-gear linear systems")
    s.add_argument("--vehicle", help="vehicle spec (default: specs/vehicles/default.toml)")
    s.add_argument("--b-method", choices=("lsq", "decay"), default="lsq",
                   help="identification of b_i on H_M: lsq (least squares of the step response, default) "
                   "or decay (match H_M's damping ratio)")
    s.add_argument("--json", action="store_true", help="print the model as JSON")
    s.add_argument("--out", help="write the model as JSON to this .json file")
    s.set_defaults(func=cmd_reduce)

    s = sub.add_parser("compare",
                       help="H_m against H_M (Sec. 4.6): shuffle per gear, clutch timing, steady state, plots")
    s.add_argument("--vehicle", help="vehicle spec (default: specs/vehicles/default.toml)")
    s.add_argument("--out", help="folder for comparison.json and one PNG per scenario, replaced as a whole when "
                   "the runs complete (default: reports/compare); a folder that is not empty and holds no "
                   "comparison.json is refused")
    s.add_argument("--scenario", action="append",
                   help="scenario to compare (repeatable; default: launch_1st, shift_2_3, tip_out_tip_in_2nd)")
    s.add_argument("--json", action="store_true", help="print the comparison as JSON")
    s.set_defaults(func=cmd_compare)
