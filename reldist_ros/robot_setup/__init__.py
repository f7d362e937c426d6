"""Setting up a robot: a robot file from any URDF (make_robot: fit, home, writer, make) and its checks."""
