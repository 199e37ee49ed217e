import sys

from fleet.cli import main

sys.exit(main(["basestation"] + sys.argv[1:]))
