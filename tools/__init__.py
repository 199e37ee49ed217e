"""fleet_tools (folder ``tools/``): the command line and the offline tools.

- ``cli``: the composition root of the ``fleet`` command: it parses every subcommand and wires
  the core (``fleet``) to the processes (``fleet_basestation``, ``fleet_robot_agent``);
  ``commands`` and the ``cli_*`` modules add subcommand groups to it;
- offline tools over mission logs: replay, metrics, path-loss fitting, figures, the rerun and
  rosbag2 exports, and ``fleet experiment``'s sweeps.
"""
