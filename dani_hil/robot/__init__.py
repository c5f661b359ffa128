"""The robot model: configuration, odometry, pose filter and odometry calibration math.

``config`` and ``odometry`` import only numpy and the standard library; ``pose_filter`` imports
filterpy (about 1.3 s, with scipy.stats) only when a filter first fuses an absolute pose.
"""
