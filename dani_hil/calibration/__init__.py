"""Calibration procedures run on a live robot through the driver (odometry square, sonar sweep).

The math lives in ``dani_hil.robot.umbmark`` and ``dani_hil.calibration.sonar_analysis`` (pure);
the modules here only drive the robot and collect what it reports. Printing and prompting belong
to ``dani_hil.cli.calibrate``, which passes callbacks in.
"""
