"""The mission: connect, sweep-map standing still, then map, plan and drive until the goal.

One loop for every URL (mock, serial port, ...)::

    open_robot -> HELLO_ACK defaults (+ --config TOML) -> ARM, sweep config
    -> static sweep (§4.1: one full servo pass with the robot stopped, fused in one batch)
    -> every control period of DEVICE time:
         telemetry (encoders -> PoseFilter; sonar readings buffered)
         -> pose at each reading's own timestamp (pose history), mount + servo angle (Eq. 8)
         -> map update (one batch per period; an echo only once the next ping confirms it,
            ``dani_hil.mission.mapper``)
         -> plan (Navigator.step) -> safety checks -> wheel command (within the limits)
    until REACHED, UNREACHABLE, STUCK, --max-time (device seconds), an error or Ctrl-C.

Time. Everything is scheduled on the device's clock (``device_time_us`` of the readings), not on
the host's: on the mock that is simulated time, so a run behaves the same at any rtf (the host
only has to keep up). The control step runs when the newest encoder sample has passed the next
deadline; if the host fell behind, missed periods are skipped, never run in a burst.

Safety, in this order every period: the planner only offers steps that keep the robot's centre
``radius + margin`` away from occupied cells; the commanded motion (one period of travel plus a
stopping distance) is checked again with ``planning.motion_is_safe``; forward speed is zeroed
while a recent sonar echo lies in front of the robot closer than ``stop_distance_m``, or when
the motion would bring the robot within its radius + ``echo_guard_margin_m`` of a recent echo
(``planning.echoes_block_motion``, in the robot's own frame: it trusts neither map nor pose); wheel
speeds are clipped to the configured and the device's limit. On every way out (goal, error,
KeyboardInterrupt, timeout) the wheels are zeroed and STOP is sent *before* anything else
(``try/finally``); then the heartbeat stops, so the device's failsafe holds the robot too.

Observers: ``Mission(..., on_progress=callback)`` calls ``callback(MissionProgress)`` (an
immutable snapshot: state, exit reason, latest decision, pose and covariance, trajectory, map)
from the mission's thread after the sweep and after every control step; ``Mission.progress()``
returns the latest one from any thread. ``request_stop()``, ``set_goal()`` and ``set_paused()``
are thread-safe. No printing here: the CLI prints, the mission logs.

Modules: ``loop`` (Mission: connect, sweep, cadence, the control step's commands, stop),
``track`` (RunTrack: telemetry -> time base, pose, trajectory, the readings for the mapper;
progress snapshots and the result), ``pilot`` (Pilot: plan, twist, checks, wheel speeds, or the
end), ``mapper`` (MissionMapper: pending readings, echo confirmation, fusion, the reported
map's rebuild; live runs, replay and the monitor's live map feed it the same way), ``safety``
(the checks on a commanded motion, pure functions), ``sweep`` (which readings make the static
sweep), ``progress`` (the recorder's interface, the trail, recorded settings and decisions, the
host's figures), ``settings`` (MissionSettings, states, progress and result types), ``report``
(summary.json and the run's files).
"""

from dani_hil.mission.loop import Mission
from dani_hil.mission.progress import MissionRecorder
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
