"""The algorithm, free of ROS: virtual points, edges, the relative distance space, the controller.

Nothing under ``reldist_ros.core`` imports rclpy or any message package; it sees numpy arrays
and Pinocchio objects only.
"""
