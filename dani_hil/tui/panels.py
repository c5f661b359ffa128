"""Side panels and the log pane: each one renders a part of the ViewModel as text.

Panels are plain Static widgets that rebuild their Text from a snapshot and repaint only when
the text changed, so a 20 Hz stream of snapshots costs almost nothing when little moves.
"""

from __future__ import annotations

import math

from rich.text import Text
from textual.widgets import Log, Static

from dani_hil.tui.model import DeviceView, LinkView, LinkViewState, LogLine, MissionView, PoseView


def _num(value: float, fmt: str, unit: str = "") -> str:
    return f"{value:{fmt}}{unit}" if math.isfinite(value) else "--"


def _offset(offset_s: float) -> str:
    """Device minus host clock: ms when small, seconds when the clocks have different epochs."""
    if not math.isfinite(offset_s):
        return "--"
    return f"{offset_s * 1000:+.2f} ms" if abs(offset_s) < 10 else f"{offset_s:+.3f} s"


class Panel(Static):
    """A bordered panel showing a few lines of text."""

    DEFAULT_CSS = """
    Panel {
        border: round $panel-lighten-2;
        border-title-color: $text-muted;
        padding: 0 1;
        height: auto;
    }
    """

    def __init__(self, title: str, *, id: str | None = None) -> None:
        super().__init__("", id=id)
        self.border_title = title
        self._last_plain: str | None = None

    def set_text(self, text: Text) -> None:
        key = text.plain + repr(text.spans)
        if key != self._last_plain:
            self._last_plain = key
            self.update(text)


class PosePanel(Panel):
    def __init__(self, *, id: str | None = None) -> None:
        super().__init__("pose", id=id)

    def show(self, pose: PoseView) -> None:
        t = Text()
        t.append(f"x {_num(pose.x_m, '7.3f', ' m')}   σ {_num(pose.sigma_x_m, '.3f', ' m')}\n")
        t.append(f"y {_num(pose.y_m, '7.3f', ' m')}   σ {_num(pose.sigma_y_m, '.3f', ' m')}\n")
        yaw = math.degrees(pose.yaw_rad) if math.isfinite(pose.yaw_rad) else math.nan
        sig = math.degrees(pose.sigma_yaw_rad) if math.isfinite(pose.sigma_yaw_rad) else math.nan
        t.append(f"θ {_num(yaw, '7.1f', '°')}     σ {_num(sig, '.1f', '°')}")
        self.set_text(t)


class MissionPanel(Panel):
    def __init__(self, *, id: str | None = None) -> None:
        super().__init__("mission", id=id)

    def show(self, mission: MissionView, speed_step: int, speed_steps: int) -> None:
        t = Text()
        t.append(f"{mission.mode}: ", style="bold")
        t.append(mission.state)
        if mission.exit_reason:
            t.append(f"\nexit: {mission.exit_reason}", style="bold yellow")
        if mission.mode == "monitor":
            t.append(f"\nteleop speed {speed_step}/{speed_steps}")
        if mission.note:
            t.append(f"\n{mission.note}", style="italic")
        self.set_text(t)


class DevicePanel(Panel):
    def __init__(self, *, id: str | None = None) -> None:
        super().__init__("device", id=id)

    def show(self, device: DeviceView, estop_pending: bool) -> None:
        t = Text()
        t.append(f"battery {_num(device.battery_v, '.2f', ' V')}\n")
        if device.estop:
            t.append(" E-STOP ", style="bold white on red")
        elif estop_pending or device.estop_requested:
            t.append(" E-STOP (sent) ", style="bold white on red")
        elif device.armed:
            t.append(" ARMED ", style="bold black on green")
        else:
            t.append(" DISARMED ", style="bold black on yellow")
        for flag, label in (
            (device.failsafe, "FAILSAFE"),
            (device.collision, "COLLISION"),
            (device.watchdog, "WATCHDOG"),
        ):
            if flag:
                t.append(" ")
                t.append(f" {label} ", style="bold white on dark_red")
        if device.moving:
            t.append(" moving")
        if not device.have_status:
            t.append(" (no STATUS yet)", style="italic")
        t.append(f"\nwheels L {device.left_cmd_rad_s:+5.2f} R {device.right_cmd_rad_s:+5.2f} rad/s")
        self.set_text(t)


class LinkPanel(Panel):
    def __init__(self, *, id: str | None = None) -> None:
        super().__init__("link", id=id)

    def show(self, link: LinkView) -> None:
        t = Text()
        style = "bold green" if link.state is LinkViewState.CONNECTED else "bold white on red"
        t.append(f" {link.state.value.upper()} ", style=style)
        if link.detail:
            t.append(f" {link.detail}")
        t.append(f"\n{link.port}\n" if link.port else "\n")
        t.append(f"{link.frames_per_s:6.1f} frames/s   lost {link.lost_frames}\n")
        bad = ", ".join(f"{k} {v}" for k, v in sorted(link.bad_frames.items()) if v)
        t.append(f"bad {link.bad_total}" + (f" ({bad})" if bad else "") + "\n")
        rtt_ms = link.rtt_s * 1000.0
        t.append(f"RTT {_num(rtt_ms, '.2f', ' ms')}   offset {_offset(link.time_offset_s)}\n")
        t.append(f"last heard {_num(link.last_heard_s, '.1f', ' s')} ago")
        self.set_text(t)


class LogPane(Log):
    """The scrolling log: controller messages, device LOG lines, refusals, user actions."""

    DEFAULT_CSS = """
    LogPane {
        height: 8;
        border: round $panel-lighten-2;
        border-title-color: $text-muted;
    }
    """

    def __init__(self, *, id: str | None = None) -> None:
        super().__init__(max_lines=1000, auto_scroll=True, id=id)
        self.border_title = "log"

    def add(self, line: LogLine) -> None:
        prefix = "" if line.level == "info" else f"{line.level.upper()}: "
        self.write_line(f"{line.t_s:9.2f}  {prefix}{line.text}")
