"""Thin command-line entry points: the only code in dani_hil that prints."""
