"""dani-hil: hardware-in-the-loop bridge and serial driver for sonar robots (NI DaNI 2.0)."""

__version__ = "0.1.0"
