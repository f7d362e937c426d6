# ROS 2 parameters of the KUKA LWR cell (the mock-up welding task, Sec. IV-A).
#
#   ros2 run reldist_ros controller --ros-args --params-file $(ros2 pkg prefix reldist_ros)/share/reldist_ros/config/lwr.yaml
#   ros2 launch reldist_ros lwr.launch.py
#
# A node started with `-p robot:=lwr` reads these same values as its defaults, so this file is
# only needed to change them. Every parameter of a node, with its unit, range and whether it
# may change at run time: `ros2 param describe /reldist_controller <name>` (docs/parameters.md).
# Only what differs from those defaults is listed. The robot itself (URDF, joints, virtual
# points, goals) is described in robots/lwr.yaml, which is not a parameter file.
/**/reldist_controller:
  ros__parameters:
    robot: lwr

/**/reldist_sim:
  ros__parameters:
    robot: lwr
