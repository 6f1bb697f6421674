"""``python -m hil_sim.cli`` is the same as ``softarm``."""

import sys

from hil_sim.cli import main

sys.exit(main())
