import sys

from fleet.cli import main

sys.exit(main(["robot"] + sys.argv[1:]))
