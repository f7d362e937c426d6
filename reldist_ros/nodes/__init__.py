"""ROS 2 nodes: thin glue between topics and the core."""
