"""Terminal UI (textual): live grid, telemetry panels, teleop, e-stop.

``create_app(controller, mode=...)`` builds the app; a Controller (dani_hil.tui.controller)
owns the robot in a worker thread and publishes ViewModel snapshots (dani_hil.tui.model).
"""
