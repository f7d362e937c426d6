# UR5 joint limits, MoveIt / ros2_control joint_limits.yaml layout. Universal Robots publishes no
# joint acceleration or jerk limits for the UR5, so these are our own conservative choice, at
# most 20 rad/s^2 as issue #17 asks (the LWR's and iiwa's): 15 rad/s^2 on the base, shoulder
# and elbow, 20 on the wrists, each reached in 2 ms. Velocities are the URDF's (3.15 / 3.2
# rad/s). make_robot reads it (--joint-limits) to write robots/ur5.yaml.
joint_limits:
  shoulder_pan_joint: {has_acceleration_limits: true, max_acceleration: 15.0, has_jerk_limits: true, max_jerk: 7500.0}
  shoulder_lift_joint: {has_acceleration_limits: true, max_acceleration: 15.0, has_jerk_limits: true, max_jerk: 7500.0}
  elbow_joint: {has_acceleration_limits: true, max_acceleration: 15.0, has_jerk_limits: true, max_jerk: 7500.0}
  wrist_1_joint: {has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}
  wrist_2_joint: {has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}
  wrist_3_joint: {has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}
