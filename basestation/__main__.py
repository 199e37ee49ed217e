import sys

from tools.cli import main

sys.exit(main(["basestation"] + sys.argv[1:]))
