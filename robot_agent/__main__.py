import sys

from tools.cli import main

sys.exit(main(["robot"] + sys.argv[1:]))
