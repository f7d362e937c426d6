"""reldist_ros: real-time motion adaptation in relative distance space for ROS 2 Jazzy."""

__version__ = "0.1.0"
