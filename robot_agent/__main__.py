import sys

from fleet_tools.cli_robot import main

sys.exit(main())
