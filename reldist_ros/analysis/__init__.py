"""Analyses of recorded runs that need nothing but numpy (no ROS, no plotting).

- :mod:`reldist_ros.analysis.motion`: the commanded joint motion of a run (accelerations,
  jerks, chatter) against the robot's limits.
"""
