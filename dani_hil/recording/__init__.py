"""Session recording to MCAP and replay through the same decoder.

``Recorder`` (recorder.py) is a driver listener that writes an MCAP file incrementally;
``read_recording`` (reader.py) reads one back, finished or not (a recorder killed mid-session
leaves no summary: the reader walks the records up to the torn end); ``replay:FILE.mcap``
(dani_hil.transport.replay) feeds the recorded received bytes to the driver again, paced by the
recorded host receive times; session.py runs them through the mission's pose -> map steps.
"""

from dani_hil.recording.reader import Recording, read_recording
from dani_hil.recording.recorder import Recorder

__all__ = ["Recorder", "Recording", "read_recording"]
