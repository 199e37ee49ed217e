"""The base-station process's parameters (:class:`BaseConfig`), built at the command line's
edge (``fleet basestation``) or by the launcher; :mod:`fleet_basestation.run` re-exports it."""

from __future__ import annotations

from dataclasses import dataclass, field

from fleet.refit import RefitConfig
from fleet.ros2.rmw_zenoh import Ros2Config
from fleet.transport import TransportConfig

from .node import DT

__all__ = ["BaseConfig"]


@dataclass(frozen=True)
class BaseConfig:
    scenario: str
    algorithm: str = "dpa-fmm"
    mission: str | None = None
    transport: TransportConfig = field(default_factory=TransportConfig)
    log: str | None = None
    seed: int = 0
    dt: float = DT
    startup_timeout: float = 120.0  # [s] wall time to wait for every robot
    stall_timeout: float = 30.0  # [s] wall time without a pose or path from any robot before the mission is aborted
    timeout: float = 3600.0  # [s] wall time of the whole mission
    progress: bool = True
    pace: float = 0.0  # simulated seconds per wall-clock second; 0: as fast as the robots go
    foxglove: tuple[str, int] | None = None  # (host, port) of a live view, fed what the log gets
    refit: RefitConfig | None = None  # --refit: refit the signal model to the robots' RSS, replan when it breaks the plan
    ros2: Ros2Config | None = None  # --ros2: the mission's ROS 2 view (rmw_zenoh format), fed what the log gets
    standby: bool = False  # --standby: follow the primary base station, take over when its token goes
    expect_standby: bool = False  # --expect-standby: the start-up also waits for a standby's token
    term: int = 1  # this base station's term (fleet.fencing); a standby takes the primary's + 1
