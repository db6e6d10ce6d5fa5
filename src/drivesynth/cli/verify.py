"""The ``verify`` and ``indices`` verbs: verify a campaign, then draw its report; indices of a trace.

    drivesynth verify [CAMPAIGN] [--out DIR] [--workers N] [--scheduler ADDR] [--case ID [--trace FILE]] [--json]
    drivesynth indices TRACE.csv [--json] [--events T0,T1,...]

Exit status: 0 all requirements pass, 1 a requirement fails, 2 bad input.
Like every verb module, this one imports the stages inside its commands: ``drivesynth --help`` and
the light verbs start without loading numpy, scipy or the compiled simulator.
"""

from __future__ import annotations

import math
from pathlib import Path

from drivesynth.base.errors import InputError
from drivesynth.verify.catalogue import EVENT_RENAMED, TRACE_ACC, TRACE_TIME, unit

# --------------------------------------------------------------------------
# verify
# --------------------------------------------------------------------------


def _fmt(v, nd=4):
    if v is None:
        return "-"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return f"{v:.{nd}g}"
    return str(v)


def _pct(p) -> str:
    """A probability as a percentage for the console ("-" for none)."""
    if p is None:
        return "-"
    return f"{100 * p:.3g} %"


def _report_writer(workers, timing: dict, missing: list):
    """The ``finish`` step of a verification: the report, drawn in the staged folder, naming the final one.

    The report reads summary.json and indices.csv in the staged folder; the output folder is replaced only
    once index.html is complete.  Its drawing time (s) goes to ``timing["report_s"]``, the sections it
    marked missing (title, reason) to ``missing``.
    """
    def finish(staged, v):
        import time

        from drivesynth.report.html import write_report

        t0 = time.perf_counter()
        p = write_report(staged, campaign=v.campaign, workers=workers, shown_as=v.out, missing=missing)
        timing["report_s"] = time.perf_counter() - t0
        return [p]

    return finish


def print_missing_sections(missing: list, where) -> None:
    """One line on stderr per reason the report could not draw sections (they are marked missing in it)."""
    import sys

    by_reason: dict[str, list[str]] = {}
    for title, reason in missing:
        by_reason.setdefault(reason, []).append(title)
    for reason, titles in by_reason.items():
        names = " and ".join(f"'{t}'" for t in titles)
        print(f"drivesynth: warning: report section{'s' if len(titles) > 1 else ''} {names} not drawn ({reason}); "
              f"marked missing in {where}", file=sys.stderr)


def _ensure_designs(args) -> None:
    """Design the campaign's gain files that are missing or out of date first (``--no-design``: refuse instead)."""
    from drivesynth.spec import campaign_path
    from drivesynth.synth.registry import ensure_designs

    if isinstance(args.campaign, (str, Path)) or args.campaign is None:
        ensure_designs(campaign_path(args.campaign), design=not getattr(args, "no_design", False))


def cmd_verify(args) -> int:
    from drivesynth.verify.run import as_campaign, to_json, verify_campaign

    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers {args.workers}: must be >= 1; fix: give a positive number of worker processes")
    if args.trace is not None and args.case is None:
        raise InputError("--trace: only with --case; fix: add --case ID to replay one case and write its trace")
    _ensure_designs(args)
    if args.case is not None:
        from drivesynth.cli.model import warn_campaign

        camp = as_campaign(args.campaign)
        warn_campaign(camp)
        return _replay(args, camp)
    if args.scheduler is not None and args.workers is not None:
        raise InputError("--workers with --scheduler: the Dask cluster has its own workers; fix: drop --workers")
    from drivesynth.cli.model import warn_campaign

    camp = as_campaign(args.campaign)
    warn_campaign(camp)
    timing: dict[str, float] = {}
    missing: list = []
    finish = None if getattr(args, "no_report", False) else _report_writer(args.workers, timing, missing)
    budget = getattr(args, "search_budget", None)
    if budget is not None and budget < 0:
        raise InputError(f"--search-budget {budget}: must be >= 0; fix: give the runs per closed-loop target "
                         "(0: no search)")
    v = verify_campaign(camp, out=args.out, workers=args.workers, scheduler=args.scheduler,
                        finish=finish, max_cases=_max_cases(args), search_budget=budget,
                        resume=getattr(args, "resume", False))
    report_s = timing.get("report_s")
    if missing:                      # the verdict stands: only the report lacks those sections
        print_missing_sections(missing, v.out / "index.html")
    if args.json:
        print(to_json(v.summary), end="")
        return v.exit_code
    s = v.summary
    run = s["run"]
    how = f"Dask {args.scheduler}" if args.scheduler else f"{run['workers']} worker(s)"
    print(f"campaign {v.campaign.name}: {len(v.rows)} cases on H_M in {v.wall_s:.1f} s "
          f"({run['scenarios_per_s']:.1f} cases/s, {how})"
          + (f"; {v.resumed} of them read back from the interrupted run" if v.resumed else ""))
    bad = {k: n for k, n in s["simulation"]["status"].items() if k != "ok"}
    if bad:
        print("  simulation status: " + ", ".join(f"{k}: {n}" for k, n in sorted(s["simulation"]["status"].items())))
    _print_verdicts(v.verdicts, s)
    ops = s.get("evidence", {}).get("operating_points")
    if ops and ops["n_thin"]:
        few = ops["points"][0]
        print(f"  {ops['n_thin']} of {ops['n_points']} operating points have fewer than {ops['min_draws']} draws, "
              f"too few to bound a violation probability below 5 % (fewest: {few['controller']} on "
              f"{few['scenario']}, gear {few['gear']}, {_fmt(few['speed_kmh'])} km/h, {few['draws']} draws)")
    byc = s.get("by_controller") or {}
    if len(byc) > 1:
        parts = []
        for c, vs in byc.items():
            judged = [x for x in vs.values() if x["verdict"] != "no_cases"]
            failed = [k for k, x in vs.items() if x["verdict"] == "fail"]
            parts.append(f"{c} {len(judged) - len(failed)}/{len(judged)}" + (f" (fails {', '.join(failed)})"
                                                                              if failed else ""))
        print("  per controller (requirements passed / applying): " + "; ".join(parts))
    for p in v.files:
        print(f"  wrote {p}" + (f" (report {report_s:.1f} s)" if report_s is not None and p.name == "index.html"
                                else ""))
    if v.passed:
        print(f"PASS: {len(v.verdicts)} requirements")
    else:
        first = next(r for r in v.verdicts if r["verdict"] == "fail")
        print(f"FAIL: {s['n_failed']} of {len(v.verdicts)} requirements "
              f"(replay a worst case with: {_replay_command(first, v.out)})")
    return v.exit_code


def _rel(m) -> str:
    """A normalised margin for the console, as a percentage of the limit ("-" for none)."""
    return "-" if m is None else f"{100 * m:+.3g} %"


def _print_verdicts(verdicts: list[dict], s: dict) -> None:
    """The verdict table: per requirement the sampled cases, the search and the replays."""
    w = max((len(r["id"]) for r in verdicts), default=10)
    conf = s.get("evidence", {}).get("confidence", 0.95)
    fz = s.get("falsification")
    searched = fz is not None and "runs" in fz
    head = (f"  {'requirement':<{w}}  verdict   cases  failed  {'worst':>10}  {'limit':>10}  margin    "
            f"P(viol) <=")
    if searched:
        head += "  sampled   searched  runs"
    print(head + "  worst case")
    for r in verdicts:
        lim = f"{'<=' if r['sense'] == 'max' else '>='} {_fmt(r['threshold'])}"
        wc = r["worst_case"]["case_id"] if r["worst_case"] else "-"
        pv = _pct(r.get("p_violation_upper"))
        line = (f"  {r['id']:<{w}}  {r['verdict']:<8}  {r['n_cases']:>5}  {r['n_failed']:>6}  "
                f"{_fmt(r['worst_value']):>10}  {lim:>10}  {_fmt(r['margin']):<8}  {pv:>10}")
        if searched:
            sr = r.get("search") or {}
            line += f"  {_rel(r.get('sampling_margin')):>8}  {_rel(sr.get('worst_margin')):>8}  {sr.get('runs', 0):>5}"
            if sr.get("violated"):
                wc = f"{wc}; search: {sr['worst_target']} -> {sr['counterexamples'][0]}"
        bad = (r.get("replay") or {}).get("failed")
        if bad:
            wc = f"{wc}; fails again on {', '.join(bad)}"
        print(f"{line}  {wc}")
    print(f"  (P(viol) <=: the {100 * conf:g} % Clopper-Pearson upper bound on the probability that a case\n"
          "   drawn as the campaign draws them violates the requirement"
          + (";\n   sampled / searched: the worst margin in % of the limit over the sampled cases and over the "
             "worst-case\n   search of every closed-loop target's box, runs: the search's runs where it applies)"
             if searched else ")"))
    if fz is not None:
        if searched:
            print(f"  search: {fz['runs']} runs over {fz['n_targets']} closed-loop targets ({fz['method']}, "
                  f"{fz['budget']} each, seed {fz['seed']}), {fz['n_violated']} violated")
        if fz["replayed"]:
            nbad = sum(1 for x in fz["replayed"] if x["failed"])
            print(f"  counterexamples replayed: {len(fz['replayed'])} files, {nbad} failing")


def _replay_command(r: dict, out) -> str:
    """The command that shows a failing requirement's worst case: a sampled case, else a counterexample."""
    if r.get("sampling_verdict", r["verdict"]) == "fail" and r.get("worst_case"):
        return r["worst_case"]["replay"]
    cx = (r.get("search") or {}).get("counterexamples") or []
    if cx:
        return f"drivesynth verify {Path(out) / cx[0] if out is not None else cx[0]}"
    bad = (r.get("replay") or {}).get("failed") or []
    return f"drivesynth verify {bad[0]}" if bad else "-"


def _max_cases(args) -> int:
    """The --max-cases cap (InputError below 1), or the default."""
    from drivesynth.verify.cases import MAX_CASES

    n = getattr(args, "max_cases", None)
    if n is None:
        return MAX_CASES
    if n < 1:
        raise InputError(f"--max-cases {n}: must be >= 1; fix: give the most cases the campaign may have")
    return n


def _replay(args, camp) -> int:
    from drivesynth.verify.case_run import run_case
    from drivesynth.verify.cases import Context, expand, find_case
    from drivesynth.verify.run import load_campaign_requirements, to_json
    from drivesynth.verify.verdicts import case_verdicts

    reqs = load_campaign_requirements(camp)
    if args.trace is not None:
        p = Path(args.trace)
        if p.suffix.lower() not in (".csv", ".mat"):
            raise InputError(f"--trace {p}: unknown file type '{p.suffix}'; fix: use .csv or .mat")
        if not p.parent.exists():
            raise InputError(f"--trace {p}: folder {p.parent} does not exist; fix: create it first")
    case = find_case(expand(camp, _max_cases(args)), args.case)
    cr = run_case(case, Context.of(camp), keep=True)
    verdicts = case_verdicts(reqs, cr.row)
    ok = all(v["verdict"] == "pass" for v in verdicts)
    if args.trace is not None:
        (cr.result.to_mat if Path(args.trace).suffix.lower() == ".mat" else cr.result.to_csv)(args.trace)
    if args.json:
        print(to_json({"case": case.to_json(), "row": cr.row, "verdicts": verdicts,
                       "backlash": cr.backlash.as_dict()}), end="")
        return 0 if ok else 1
    r = cr.row
    print(f"case {case.case_id} (#{case.index}): {r['controller']} on {r['scenario']} ({r['class']}), "
          f"gear {r['gear']}, {r['speed_kmh']:g} km/h, seed {case.seed}, status {r['status']}")
    if case.params:
        print("  parameters: " + ", ".join(f"{k} = {_fmt(v, 6) if not isinstance(v, list) else v}"
                                          for k, v in case.params.items()))
    keys = ("vdv", "peak_jerk", "response_delay", "rise_time", "first_shuffle_pp", "damping_ratio",
            "settling_time", "bl_crossings", "bl_once_per_reversal", "bl_max_impact_speed", "energy_residual")
    print("  " + ", ".join(f"{k} {_fmt(r[k])}" for k in keys))
    for v in verdicts:
        lim = f"{'<=' if v['sense'] == 'max' else '>='} {_fmt(v['threshold'])}"
        print(f"  {v['id']:<32} {v['verdict']:<5} {v['index']} = {_fmt(v['value'])} ({lim})")
    if args.trace is not None:
        print(f"  wrote {args.trace}")
    return 0 if ok else 1


# --------------------------------------------------------------------------
# indices
# --------------------------------------------------------------------------


def _parse_events(s: str | None):
    if s is None:
        return None
    try:
        vals = [float(x) for x in s.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"--events {s}: not a list of numbers; fix: give event times in s separated by commas, "
                         "e.g. --events 1.0,3.0") from None
    if any(not math.isfinite(v) for v in vals):
        raise InputError(f"--events {s}: non-finite time; fix: give finite event times in s")
    return vals


def cmd_indices(args) -> int:
    from drivesynth.verify.run import to_json
    from drivesynth.verify.traces import read_trace, trace_summary

    events = _parse_events(args.events)
    t, a, resampled = read_trace(args.trace)
    if events is not None:
        for e in events:
            if not t[0] <= e < t[-1]:
                raise InputError(f"--events {args.events}: {e:g} s is outside the trace ({t[0]:g} to {t[-1]:g} s); "
                                 "fix: give event times inside the trace")
    d = {"trace": str(args.trace), "resampled": resampled}
    d.update(trace_summary(t, a, events))
    if args.json:
        print(to_json(d), end="")
        return 0
    print(f"{args.trace}: {d['n_samples']} samples at {d['fs_hz']:.6g} Hz"
          + (" (resampled onto a uniform grid)" if resampled else "")
          + f", {len(d['events'])} event(s) {'detected' if events is None else 'given'} at "
          + (", ".join(f"{e['t0']:.3f}" for e in d["events"]) or "-") + " s")
    print("whole trace:")
    for k in ("vdv", "rms_w", "mtvv", "crest_factor", "peak_jerk"):
        print(f"  {k:<22} {_fmt(d[k], 5):>10} {unit(k)}")
    for i, e in enumerate(d["events"], start=1):
        print(f"event {i} at {e['t0']:.3f} s:")
        for k in ("response_delay", "rise_time", "peak_jerk", "first_shuffle_pp", "shuffle_frequency_hz",
                  "damping_ratio", "settling_time", "overshoot", "shuffle_band_energy", "vdv", "delta"):
            print(f"  {k:<22} {_fmt(e[k], 5):>10} {unit(EVENT_RENAMED.get(k, k))}")
    return 0


# --------------------------------------------------------------------------
# parsers
# --------------------------------------------------------------------------


def add_parsers(sub) -> None:
    """Register ``verify`` and ``indices`` on an argparse subparsers object."""
    s = sub.add_parser("verify", help="run a verification campaign on H_M and judge its requirements",
                       description="Run a campaign (controllers x scenarios x gears x speeds x parameter spread) on "
                       "the detailed model and judge the requirements. Writes DIR/indices.csv, "
                       "DIR/summary.json and the report DIR/index.html, all or nothing: an interrupted or failed "
                       "run leaves DIR as it was. Exit 0 all pass, 1 a requirement fails, "
                       "2 bad input.")
    s.add_argument("campaign", nargs="?", default=None,
                   help="campaign file or name in verification/campaigns (default: default)")
    s.add_argument("--out", metavar="DIR", help="the verification's own folder, replaced as a whole when the run "
                   "completes (default: reports/<campaign name>/); a folder that is not empty and holds no "
                   "summary.json is refused")
    s.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: all cores)")
    s.add_argument("--scheduler", metavar="ADDR", help="run on a Dask distributed scheduler, e.g. tcp://host:8786")
    s.add_argument("--case", metavar="ID", help="replay one case alone (case id or index from indices.csv)")
    s.add_argument("--trace", metavar="FILE", help="with --case: write the case's trace (.csv or .mat)")
    s.add_argument("--json", action="store_true", help="print summary.json (or the replayed case) on stdout")
    s.add_argument("--no-design", action="store_true",
                   help="do not design missing or out-of-date gain files: stop with one line naming the file, the "
                        "reason and the command that designs it")
    s.add_argument("--no-report", action="store_true", help="do not write DIR/index.html (drivesynth report DIR)")
    s.add_argument("--max-cases", type=int, metavar="N", default=None,
                   help="the most cases the campaign may expand to (default 200000; checked before any work)")
    s.add_argument("--resume", action="store_true",
                   help="reuse the cases an interrupted run of the same campaign, seed and code finished "
                   "(kept beside DIR until a run completes); the results are those of an uninterrupted run")
    s.add_argument("--search-budget", type=int, metavar="N", default=None,
                   help="runs per closed-loop target of the campaign's [falsify] search instead of its budget "
                   "(0: sampling only; the counterexamples it names are replayed all the same)")
    s.set_defaults(func=cmd_verify)

    s = sub.add_parser("indices", help="driveability indices of an acceleration trace (CSV)",
                       description=f"Driveability indices of any trace with columns {TRACE_TIME} and {TRACE_ACC} "
                       "(measured, synthetic or from drivesynth simulate --out).")
    s.add_argument("trace", metavar="TRACE.csv")
    s.add_argument("--json", action="store_true", help="print the indices as JSON")
    s.add_argument("--events", metavar="T0,T1,...", help="event (pedal step) times in s (default: detected)")
    s.set_defaults(func=cmd_indices)
