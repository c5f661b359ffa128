"""``atomic_write_text`` for the config and calibration savers (re-exported from
``dani_hil.atomic_file``); configs themselves are edited with tomlkit, which keeps a file's
comments and order (``dani_hil.robot.config.save_robot_config``)."""

from __future__ import annotations

from dani_hil.atomic_file import atomic_write_text as atomic_write_text  # re-exported
