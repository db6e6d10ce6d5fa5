"""The ``falsify`` verb: search every closed-loop target's worst case inside the campaign's box.

    drivesynth falsify CAMPAIGN [--budget N] [--controller NAME ...] [--requirement ID ...]
                       [--method random|de|cma] [--seed S] [--out DIR] [--workers N] [--scheduler ADDR] [--json]

Writes DIR/falsification.json (default reports/<campaign>-falsify/) and one counterexample campaign per
violated requirement and target beside it (``drivesynth verify FILE`` runs it), all or nothing: DIR is
replaced as a whole when the search completes, an interrupted or failed run leaves it as it was. Exit
status: 0 no violation found, 1 a violation found, 2 bad input, 128 + the signal number when interrupted.
The search stages are imported inside the command.
"""

from __future__ import annotations

__all__ = ["add_parsers", "cmd_falsify"]


def _fmt(v) -> str:
    return "-" if v is None else f"{v:+.4g}"


def _line(r) -> str:
    """One console line of a target's result."""
    from drivesynth.verify.falsify import governing

    g = governing({rid: w.margin for rid, w in r.worst.items()})
    head = f"  {r.target.id:<40} {r.runs:>5} runs"
    if g is None:
        return f"{head}  pass  (no requirement judged a run: every value a passing NaN)"
    rid, m = g
    if not r.violated:
        return f"{head}  pass  smallest normalised margin {_fmt(m)} ({rid})"
    cx = r.worst[rid].counterexample
    return (f"{head}  FAIL  {', '.join(r.violated)}; worst {rid} {_fmt(m)}, first violation at run "
            f"{r.first_violation_run}" + (f" -> {cx}" if cx is not None else ""))


def cmd_falsify(args) -> int:
    from drivesynth.base.errors import InputError
    from drivesynth.verify.falsify import falsify  # the options are checked there (bad input: exit 2)

    if args.scheduler is not None and args.workers is not None:
        raise InputError("--workers with --scheduler: the Dask cluster has its own workers; fix: drop --workers")
    from drivesynth.verify.run import to_json

    def on_target(r) -> None:
        if not args.json:
            print(_line(r), flush=True)

    f = falsify(args.campaign, budget=args.budget, method=args.method, seed=args.seed,
                controllers=args.controller, requirements=args.requirement, out=args.out, workers=args.workers,
                scheduler=args.scheduler, on_target=on_target, progress=None)
    if args.json:
        print(to_json(f.summary), end="")
        return f.exit_code
    s = f.summary
    print(f"{'FAIL' if f.violated else 'PASS'}: {s['n_violated']} of {s['n_targets']} targets violated "
          f"({s['runs']} runs, {f.method}, seed {f.seed}); wrote {f.out / 'falsification.json'}")
    return f.exit_code


def add_parsers(sub) -> None:
    """Register ``falsify`` on an argparse subparsers object."""
    s = sub.add_parser("falsify", help="search each closed-loop controller's worst case inside the campaign's box",
                       description="Search the box a campaign states (its sweeps' random and grid ranges and the "
                       "speeds between its operating points) for a requirement violation, per closed-loop "
                       "controller, scenario and gear. Writes DIR/falsification.json and a replayable "
                       "counterexample campaign per violation, all or nothing: an interrupted or failed run leaves "
                       "DIR as it was. Exit 0 no violation found, 1 one found, 2 bad input.")
    s.add_argument("campaign", help="campaign file or name in verification/campaigns")
    s.add_argument("--budget", type=int, default=100, metavar="N", help="simulated runs per target (default 100)")
    s.add_argument("--controller", nargs="+", metavar="NAME", help="search only these controllers")
    s.add_argument("--requirement", nargs="+", metavar="ID", help="search only these requirements")
    s.add_argument("--method", default="de", metavar="NAME",
                   help="random (uniform sampling, the baseline), de (differential evolution, default) or cma")
    s.add_argument("--seed", type=int, metavar="S", help="search seed (default: the campaign's seed)")
    s.add_argument("--out", metavar="DIR", help="output folder, replaced as a whole when the search completes "
                   "(default: reports/<campaign>-falsify/); a folder that is not empty and holds no "
                   "falsification.json is refused")
    s.add_argument("--workers", type=int, metavar="N",
                   help="local worker processes for each batch of runs (default: all cores; 1: serially)")
    s.add_argument("--scheduler", metavar="ADDR", help="run on a Dask distributed scheduler, e.g. tcp://host:8786")
    s.add_argument("--json", action="store_true", help="print falsification.json on stdout")
    s.set_defaults(func=cmd_falsify)
