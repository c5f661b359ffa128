"""Many robots, one map: each robot's host publishes over Zenoh, a merger builds one map.

``keys`` is the key-space contract (docs/fleet.md), ``codec`` the payloads, ``merge`` the pure
numpy merge in the building frame, ``zsession`` opens a Zenoh session (the optional
``eclipse-zenoh`` dependency, ``pip install dani-hil[fleet]``), ``publisher`` is the mission
observer of a robot's host, ``merger`` the process that merges a fleet's maps.
"""
