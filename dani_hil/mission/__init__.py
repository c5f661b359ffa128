"""The mission: connect, sweep, then map, plan and drive to the goal (``loop``), with its
settings (``settings``), its map update (``mapper``) and its run files (``report``)."""

from dani_hil.mission.loop import Mission, MissionRecorder
from dani_hil.mission.settings import (
    ExitReason,
    HostReport,
    MissionProgress,
    MissionResult,
    MissionSettings,
    MissionState,
    TrajectoryRow,
    replace_settings,
)

__all__ = [
    "ExitReason",
    "HostReport",
    "Mission",
    "MissionProgress",
    "MissionRecorder",
    "MissionResult",
    "MissionSettings",
    "MissionState",
    "TrajectoryRow",
    "replace_settings",
]
