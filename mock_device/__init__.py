"""The emulated DaNI 2.0 robot: scenes, physics, sonar model, firmware behaviour, pty server."""
