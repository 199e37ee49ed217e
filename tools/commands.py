"""The offline tools' subcommands of ``fleet`` (each module adds its own parsers)."""

from __future__ import annotations

import importlib

__all__ = ["register"]

_MODULES = ("fleet_tools.cli_logs", "fleet_tools.cli_fit", "fleet_tools.cli_ros2")


def register(sub) -> None:
    """Add every tool module's subcommands to the ``fleet`` subparsers ``sub``."""
    for name in _MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:
                continue  # that tool is not part of this checkout
            raise
        mod.register(sub)
