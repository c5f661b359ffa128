"""The robot model: configuration, odometry, pose filter and odometry calibration math.

``config`` and ``odometry`` import only numpy and the standard library; ``pose_filter`` imports
filterpy lazily (about 1.3 s) when the first filter is built.
"""
