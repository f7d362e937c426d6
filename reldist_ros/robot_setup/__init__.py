"""Setting up a robot: checking a robot file (check) against PyBullet, finite differences and the loop."""
