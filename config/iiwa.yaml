# ROS 2 parameters of the KUKA LBR iiwa (pybullet_data's model; no task of the paper).
# See config/lwr.yaml for how this file is used; the robot is described in robots/iiwa.yaml.
/**/reldist_controller:
  ros__parameters:
    robot: iiwa

/**/reldist_sim:
  ros__parameters:
    robot: iiwa
