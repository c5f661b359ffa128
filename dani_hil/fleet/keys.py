"""The fleet's key space: everything under ``dani/<fleet>/<robot>/``.

| key | kind | payload (``codec.py``) |
| --- | --- | --- |
| ``dani/<fleet>/<robot>/pose`` | put, >= 10 Hz | JSON pose in the building frame |
| ``dani/<fleet>/<robot>/map/delta`` | put, <= 2 Hz | changed cells since the last map put |
| ``dani/<fleet>/<robot>/map`` | queryable | the full map snapshot |
| ``dani/<fleet>/<robot>/state`` | put, on change and every second | JSON mission state |
| ``dani/<fleet>/<robot>/summary`` | put, once at the end; queryable | JSON run summary |

Fleet and robot names are words of letters, digits, ``_`` and ``-`` (no Zenoh wildcards).
"""

from __future__ import annotations

import re

from dani_hil.errors import ConfigError

ROOT = "dani"
POSE = "pose"
MAP = "map"
MAP_DELTA = "map/delta"
STATE = "state"
SUMMARY = "summary"
_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")


def check_name(name: str, what: str) -> str:
    """``name`` if it is a valid fleet or robot name; ConfigError otherwise."""
    if not _NAME.fullmatch(name):
        raise ConfigError(f"{what} {name!r} must be 1-64 letters, digits, '_' or '-'")
    return name


def robot_key(fleet: str, robot: str, leaf: str) -> str:
    return f"{ROOT}/{fleet}/{robot}/{leaf}"


def fleet_key(fleet: str, leaf: str) -> str:
    """``leaf`` of every robot of the fleet (``dani/<fleet>/*/<leaf>``)."""
    return f"{ROOT}/{fleet}/*/{leaf}"


def split_key(fleet: str, key: str) -> tuple[str, str] | None:
    """(robot, leaf) of a key under ``dani/<fleet>/``; None for any other key."""
    prefix = f"{ROOT}/{fleet}/"
    if not key.startswith(prefix):
        return None
    robot, sep, leaf = key[len(prefix) :].partition("/")
    if not sep or not _NAME.fullmatch(robot) or not leaf:
        return None
    return robot, leaf
