"""The main screen (grid, panels, log, footer) and the help overlay."""

from __future__ import annotations

from typing import ClassVar

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, VerticalScroll
from textual.screen import ModalScreen, Screen
from textual.widgets import Footer, Static

from dani_hil.tui.grid_view import GridView
from dani_hil.tui.model import LinkViewState, LogLine, ViewModel
from dani_hil.tui.panels import DevicePanel, LinkPanel, LogPane, MissionPanel, PosePanel

HELP_TEXT = """\
[b]dani-hil terminal UI[/b]

[b]space[/b]      emergency stop (latched on the device until [b]a[/b])
[b]a[/b]          arm: clear a latched e-stop / failsafe, allow motion
[b]g[/b]          go / pause the mission (run mode)
[b]s[/b]          save the map files
[b]c[/b]          centre the view on the robot     [b]f[/b]  follow the robot
[b]q[/b]          quit (the motors are stopped first)
[b]?[/b]          this help (escape closes it)

[b]monitor mode (teleop)[/b]
[b]↑ ↓ ← →[/b]    drive / turn while the key repeats (or [b]W A S D[/b] with shift:
           a and s are arm and save)
[b]1..5[/b]       speed step (fraction of the robot's limits)
[b]x[/b]          stop the wheels

[b]map view[/b]
[b]+ -[/b] or the mouse wheel   zoom          [b]h j k l[/b] or shift+arrows   pan
[b]m[/b]          colours: blue free / red occupied / green unknown, or grey shading
click a cell   set the goal there
"""


class ConnectionBanner(Static):
    """One line at the top: link state (DISCONNECTED in red), e-stop, mode, zoom."""

    DEFAULT_CSS = """
    ConnectionBanner {
        dock: top;
        height: 1;
        background: $panel;
        padding: 0 1;
    }
    ConnectionBanner.-alert {
        background: $error;
        color: $text;
        text-style: bold;
    }
    """

    def show(self, model: ViewModel, estop_pending: bool, zoom: str, stale_s: float | None) -> None:
        link = model.link
        t = Text()
        alert = link.state is not LinkViewState.CONNECTED
        if alert:
            t.append(f"{link.state.value.upper()}", style="bold")
            if link.detail:
                t.append(f" · {link.detail}")
        else:
            t.append("● connected", style="bold green")
        if link.port:
            t.append(f"  {link.port}")
        if model.device.estop or estop_pending or model.device.estop_requested:
            t.append("  ")
            t.append(" E-STOP ", style="bold white on red")
        t.append(f"  {model.mission.mode}: {model.mission.state}")
        t.append(f"  zoom {zoom}")
        if stale_s is not None:
            alert = True
            t.append(f"  controller silent for {stale_s:.0f} s", style="bold")
        self.set_class(alert, "-alert")
        self.update(t)


class MainScreen(Screen[None]):
    """Grid on the left, panels on the right, log below, keys in the footer."""

    def compose(self) -> ComposeResult:
        yield ConnectionBanner("starting…", id="banner")
        with Horizontal(id="body"):
            yield GridView(id="grid")
            with VerticalScroll(id="side"):
                yield PosePanel(id="pose")
                yield MissionPanel(id="mission")
                yield DevicePanel(id="device")
                yield LinkPanel(id="link")
        yield LogPane(id="log")
        yield Footer()

    def on_mount(self) -> None:
        self.query_one(GridView).focus()

    def show(
        self,
        model: ViewModel,
        *,
        estop_pending: bool,
        speed_step: int,
        speed_steps: int,
        stale_s: float | None,
    ) -> None:
        grid = self.query_one(GridView)
        grid.show(model.map, model.pose, model.overlays)
        self.query_one(ConnectionBanner).show(model, estop_pending, grid.zoom_label, stale_s)
        self.query_one(PosePanel).show(model.pose)
        self.query_one(MissionPanel).show(model.mission, speed_step, speed_steps)
        self.query_one(DevicePanel).show(model.device, estop_pending)
        self.query_one(LinkPanel).show(model.link)

    def add_log(self, line: LogLine) -> None:
        self.query_one(LogPane).add(line)


class HelpScreen(ModalScreen[None]):
    """The key overview, over the main screen."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("escape,question_mark,q", "dismiss", "Close help"),
    ]

    DEFAULT_CSS = """
    HelpScreen {
        align: center middle;
    }
    HelpScreen > Static {
        width: auto;
        max-width: 90%;
        height: auto;
        border: round $accent;
        background: $surface;
        padding: 1 2;
    }
    """

    def compose(self) -> ComposeResult:
        yield Static(HELP_TEXT)

    async def action_dismiss(self, result: None = None) -> None:
        self.dismiss(result)
