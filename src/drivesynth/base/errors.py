"""Errors a user can cause (bad input), as opposed to bugs.

The CLI turns any :class:`InputError` into one line on stderr and exit status 2, and an interruption
(SIGINT, SIGTERM, SIGHUP: :class:`~drivesynth.base.interrupt.Interrupted`) into one line and the shell's
status for that signal (130, 143, 129).
"""

import sys

from drivesynth.base.interrupt import Interrupted, ignore_signals, interruptible

__all__ = ["InputError", "Interrupted", "SpecError", "run_cli"]


class InputError(Exception):
    """Bad user input: a malformed spec, a missing file, an infeasible request.

    The message is one line that names the offending field and the fix.
    """


class SpecError(InputError):
    """A spec file (vehicle, scenario, campaign, requirements) failed validation."""


def run_cli(parser, argv=None) -> int:
    """Parse ``argv`` with ``parser`` and run the chosen verb: bad input is one line on stderr, exit 2.

    An interruption is one line too ("drivesynth: interrupted", and what became of the output when the verb
    says so), with exit status 128 + the signal number (130 for SIGINT / Ctrl-C); the interrupting signals
    are then ignored in this process, which is taken to be ending.
    """
    args = parser.parse_args(argv)
    try:
        with interruptible():
            return args.func(args)
    except KeyboardInterrupt as e:
        note = getattr(e, "note", "")
        print("drivesynth: interrupted" + (f"; {note}" if note else ""), file=sys.stderr, flush=True)
        ignore_signals()      # the process is ending: a repeated signal must not kill it during the exit
        return e.exit_code if isinstance(e, Interrupted) else 130
    except InputError as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"drivesynth: error: {msg}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0
