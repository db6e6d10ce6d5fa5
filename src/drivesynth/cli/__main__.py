"""``python -m drivesynth.cli``: the same as the ``drivesynth`` command."""

import sys

from drivesynth.cli import main

sys.exit(main())
