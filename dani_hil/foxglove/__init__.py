"""Foxglove's live view of a session (the recordings' Foxglove channels are in
dani_hil.recording.foxglove_channels): ``live`` serves them over Foxglove's WebSocket protocol
with foxglove-sdk (the optional extra ``dani-hil[foxglove]``), ``replay`` streams a recording."""
