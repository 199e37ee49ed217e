import sys

from fleet_tools.cli import main

sys.exit(main(["robot"] + sys.argv[1:]))
