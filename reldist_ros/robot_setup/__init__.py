"""Robot setup: a robot file from any URDF (``make_robot``), and the checks of a robot file."""
