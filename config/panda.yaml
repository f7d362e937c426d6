# ROS 2 parameters of panda (made by make_robot; the robot is described in robots/panda.yaml).
# See config/lwr.yaml for how this file is used; only what differs from the defaults is
# listed, so every law parameter is at its default.
/**/reldist_controller:
  ros__parameters:
    robot: panda

/**/reldist_sim:
  ros__parameters:
    robot: panda
