"""The ``regress`` and ``report`` verbs.

    drivesynth regress BASELINE CURRENT [--rtol R] [--atol A] [--all] [--allow-removed]
    drivesynth report DIR [--campaign CAMPAIGN] [--no-compare] [--workers N]

Exit status: regress 0 no regression, 1 a regression, 2 bad input;
report 0 written (a section that cannot be drawn is marked missing in the page, with one line on stderr),
2 bad input.  The stages are imported inside the commands (a fast start).
"""

from __future__ import annotations

from drivesynth.base.errors import InputError


def cmd_regress(args) -> int:
    from drivesynth.report.regress import regress

    return regress(args.baseline, args.current, rtol=args.rtol, atol=args.atol, show_all=args.all,
                   allow_removed=args.allow_removed)


def cmd_report(args) -> int:
    import time

    from drivesynth.report.html import write_report

    t0 = time.perf_counter()
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers {args.workers}: must be >= 1; fix: give a positive number of processes")
    missing: list = []
    p = write_report(args.dir, campaign=args.campaign, compare_models=not args.no_compare, workers=args.workers,
                     missing=missing)
    print(f"wrote {p} ({time.perf_counter() - t0:.1f} s)")
    if missing:
        from drivesynth.cli.verify import print_missing_sections

        print_missing_sections(missing, p)
    return 0


def add_parsers(sub) -> None:
    """Register ``regress`` and ``report`` on an argparse subparsers object."""
    s = sub.add_parser("regress", help="compare two verification summaries; exit 1 if driveability regressed",
                       description="Compare CURRENT summary.json against BASELINE index by index (requirement worst "
                       "values and verdicts, per-controller index statistics) with a direction per index (lower "
                       "peak jerk is better, higher damping ratio is better, ...) and tolerances. Exit 0 no "
                       "regression, 1 a regression, 2 bad input.")
    s.add_argument("baseline", metavar="BASELINE", help="baseline summary.json (e.g. verification/baselines/ci.json)")
    s.add_argument("current", metavar="CURRENT", help="current summary.json (DIR/summary.json of drivesynth verify)")
    s.add_argument("--rtol", type=float, metavar="R", help="relative tolerance (default 0.02)")
    s.add_argument("--atol", type=float, metavar="A",
                   help="absolute tolerance for every index (default: a per-index floor in the index's unit)")
    s.add_argument("--all", action="store_true", help="list unchanged figures too")
    s.add_argument("--allow-removed", action="store_true",
                   help="list requirements, indices and controllers CURRENT lacks as removed instead of failing "
                   "with exit 2")
    s.set_defaults(func=cmd_regress)

    s = sub.add_parser("report", help="write DIR/index.html: a self-contained verification report",
                       description="Write a self-contained HTML report (figure data embedded and drawn by the "
                       "page's own inline script, nothing from the network) of the verification in DIR (its "
                       "summary.json and indices.csv): requirements, index distributions per scenario class and "
                       "controller, worst-case traces (re-simulated), backlash crossings, H_m vs H_M (kept in "
                       "the user's cache folder per vehicle and code) and energy residuals.")
    s.add_argument("dir", metavar="DIR", help="folder with summary.json and indices.csv from drivesynth verify")
    s.add_argument("--campaign", metavar="CAMPAIGN",
                   help="campaign file to replay the worst cases from (default: the one summary.json names)")
    s.add_argument("--no-compare", action="store_true",
                   help="leave out the H_m vs H_M comparison (faster when it is not in the cache yet)")
    s.add_argument("--workers", type=int, default=None, metavar="N",
                   help="processes running the worst cases' replays and the H_m vs H_M runs (default: all "
                   "cores; the report is the same for any N)")
    s.set_defaults(func=cmd_report)
