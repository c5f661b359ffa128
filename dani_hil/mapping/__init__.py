"""Occupancy mapping: sonar inverse sensor model, log-odds grid, map files, evaluation.

Pure numpy; no I/O in the algorithms (``files`` is the only module that touches the disk).
"""
