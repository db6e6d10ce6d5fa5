"""Errors a user can cause (bad input), as opposed to bugs.

The CLI turns any :class:`InputError` into one line on stderr and exit status 2.
"""


class InputError(Exception):
    """Bad user input: a malformed spec, a missing file, an infeasible request.

    The message is one line that names the offending field and the fix.
    """


class SpecError(InputError):
    """A spec file (vehicle, scenario, campaign, requirements) failed validation."""


def run_cli(parser, argv=None) -> int:
    """Parse ``argv`` with ``parser`` and run the chosen verb: bad input is one line on stderr, exit 2."""
    import sys

    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except InputError as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"drivesynth: error: {msg}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0
