"""Perception without ROS: depth-camera point clouds into obstacle spheres (issue #20).

:mod:`~reldist_ros.perception.cloud` reads the points of a PointCloud2's bytes (its layout as
plain numbers) and writes sphere clouds; :mod:`~reldist_ros.perception.pipeline` crops,
removes the robot itself, voxelizes and turns the rest into spheres that enclose every kept
point; :mod:`~reldist_ros.perception.history` interpolates joint states at a cloud's stamp.
Imports only :mod:`reldist_ros.core`; the node (nodes/perception_node.py) converts messages.
"""
