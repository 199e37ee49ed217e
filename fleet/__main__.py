"""``python -m fleet``: the one entry point inside fleet/, and the only module there that
imports the layers above the core. Nothing imports it; it hands the command line to
:mod:`fleet_tools.cli`, the composition layer (see README, Layout)."""

import sys

from fleet_tools.cli import main

sys.exit(main())
