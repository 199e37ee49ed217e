"""fleet_tools (folder ``tools/``): the command line and the offline tools.

- ``cli``: the composition root of the ``fleet`` command: it parses every subcommand and wires
  the core (``fleet``) to the processes (``fleet_basestation``, ``fleet_robot_agent``);
  ``commands`` and the ``cli_*`` modules add subcommand groups to it; ``cli_robot`` holds
  ``fleet robot`` and the one dispatch every entry point uses, so that a robot process
  (``python -m fleet_robot_agent``) imports no other command's modules;
- offline tools over mission logs: replay, metrics, path-loss fitting, figures, the rerun and
  rosbag2 exports, and ``fleet experiment``'s sweeps.
"""
