"""Simulated hardware: a PyBullet world (no rclpy here; the ROS glue is nodes/sim_node.py)."""

from reldist_ros.sim.world import World

__all__ = ["World"]
