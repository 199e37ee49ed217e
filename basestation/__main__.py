import sys

from fleet_tools.cli import main

sys.exit(main(["basestation"] + sys.argv[1:]))
