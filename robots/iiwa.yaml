# KUKA LBR iiwa 14 from pybullet_data: proves that a robot is configuration only.
#
# Same task as the LWR (robots/lwr.yaml, Sec. IV-A): a laser pen on the flange, its tip on a
# weld target, a second point along the pen kept 10 cm above the tip so that the pen stays
# orthogonal to the surface. The pen is virtual here: it is not in the URDF, so it has no
# collision geometry and no collision spheres.
#
# Units: metres, radians, seconds. The world frame is the robot base frame (z up).
robot:
  name: iiwa
  urdf: pybullet_data://kuka_iiwa/model.urdf
  joints: [lbr_iiwa_joint_1, lbr_iiwa_joint_2, lbr_iiwa_joint_3, lbr_iiwa_joint_4,
           lbr_iiwa_joint_5, lbr_iiwa_joint_6, lbr_iiwa_joint_7]
  locked_joints: {}

  # Home [rad]: elbow up in the x-z plane, pen pointing down, tip at (0.550, 0.000, 0.350) m.
  # Smallest singular value of the 6-D flange Jacobian here: 0.22.
  home: [0.0, 0.4117, 0.0, -1.4609, 0.0, 1.269, 0.0]

  # Acceleration [rad/s^2] and jerk [rad/s^3] limits, in the layout of a MoveIt / ros2_control
  # joint_limits.yaml (a user's own file overrides them: parameter joint_limits_file). KUKA
  # publishes no joint acceleration or jerk limits for the LBR iiwa in its data sheet (FRI faults on commands
  # its drives cannot follow), so these are our own conservative choice, at most 20 rad/s^2 as
  # issue #17 asks: 15 on the big axes A1-A4, 20 on the wrist; each reaches its full
  # acceleration in 2 ms (Franka publishes 7500 rad/s^3 with 15 rad/s^2 for its big
  # axes: the same order). Velocity limits are the URDF's. Chosen by measurement: at 1/5 of
  # these (10 ms to full acceleration) the gain-20 loop overshoots and settles slowly.
  joint_limits:
    lbr_iiwa_joint_1: {has_acceleration_limits: true, max_acceleration: 15.0, has_jerk_limits: true, max_jerk: 7500.0}
    lbr_iiwa_joint_2: {has_acceleration_limits: true, max_acceleration: 15.0, has_jerk_limits: true, max_jerk: 7500.0}
    lbr_iiwa_joint_3: {has_acceleration_limits: true, max_acceleration: 15.0, has_jerk_limits: true, max_jerk: 7500.0}
    lbr_iiwa_joint_4: {has_acceleration_limits: true, max_acceleration: 15.0, has_jerk_limits: true, max_jerk: 7500.0}
    lbr_iiwa_joint_5: {has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}
    lbr_iiwa_joint_6: {has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}
    lbr_iiwa_joint_7: {has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}

  # Collision spheres enclose PyBullet's collision geometry of each link (the convex hulls
  # of meshes/link_<i>.stl plus PyBullet's 1 mm collision margin). They were fitted per link
  # by a greedy set cover of ray-cast surface samples (centres on a 1 cm grid in the link
  # frame, at least 2 mm of slack on every sample); test/core/test_robots.py checks the enclosure
  # against PyBullet at random configurations. Offsets [m] are in the link frames.
  points:
    # Base (fixed): a 0.25 m truncated cone with a connector box at -x.
    - {name: link0_0, frame: lbr_iiwa_link_0, offset: [0.03, 0.0, 0.06], radius: 0.15}
    - {name: link0_1, frame: lbr_iiwa_link_0, offset: [-0.05, 0.0, 0.07], radius: 0.15}
    # Shoulder (A1-A2 housing).
    - {name: link1_0, frame: lbr_iiwa_link_1, offset: [0.0, -0.02, 0.09], radius: 0.11}
    - {name: link1_1, frame: lbr_iiwa_link_1, offset: [0.0, -0.04, 0.19], radius: 0.11}
    - {name: link1_2, frame: lbr_iiwa_link_1, offset: [0.0, 0.0, 0.05], radius: 0.11}
    # Link 2 (along its y axis).
    - {name: link2_0, frame: lbr_iiwa_link_2, offset: [0.0, 0.02, 0.04], radius: 0.11}
    - {name: link2_1, frame: lbr_iiwa_link_2, offset: [0.01, 0.14, 0.01], radius: 0.11}
    - {name: link2_2, frame: lbr_iiwa_link_2, offset: [-0.01, 0.01, 0.03], radius: 0.11}
    # Link 3 (upper arm, along z).
    - {name: link3_0, frame: lbr_iiwa_link_3, offset: [0.0, 0.02, 0.09], radius: 0.10}
    - {name: link3_1, frame: lbr_iiwa_link_3, offset: [0.0, 0.04, 0.20], radius: 0.10}
    - {name: link3_2, frame: lbr_iiwa_link_3, offset: [0.0, 0.0, 0.04], radius: 0.10}
    # Link 4 (elbow, along y).
    - {name: link4_0, frame: lbr_iiwa_link_4, offset: [0.0, 0.03, 0.03], radius: 0.10}
    - {name: link4_1, frame: lbr_iiwa_link_4, offset: [0.0, 0.13, 0.01], radius: 0.10}
    - {name: link4_2, frame: lbr_iiwa_link_4, offset: [0.0, -0.02, 0.08], radius: 0.10}
    # Link 5 (forearm, along z).
    - {name: link5_0, frame: lbr_iiwa_link_5, offset: [0.0, 0.01, 0.07], radius: 0.10}
    - {name: link5_1, frame: lbr_iiwa_link_5, offset: [0.0, 0.08, 0.18], radius: 0.10}
    - {name: link5_2, frame: lbr_iiwa_link_5, offset: [0.0, -0.02, 0.02], radius: 0.10}
    # Wrist (link 6) and flange (link 7).
    - {name: link6_0, frame: lbr_iiwa_link_6, offset: [0.0, 0.0, 0.0], radius: 0.10}
    - {name: link7_0, frame: lbr_iiwa_link_7, offset: [0.0, 0.0, 0.03], radius: 0.08}
    # Task points: the flange face is 4.5 cm above the link 7 frame; a 15 cm pen on it.
    - {name: pen_tip, frame: lbr_iiwa_link_7, offset: [0.0, 0.0, 0.195], radius: 0.0}
    - {name: pen_back, frame: lbr_iiwa_link_7, offset: [0.0, 0.0, 0.095], radius: 0.0}

  # The target's z axis is the desired pen direction (back -> tip): (1, 0, 0, 0) points it down.
  targets:
    - {name: target, topic: target, position: [0.55, 0.0, 0.35], orientation: [1.0, 0.0, 0.0, 0.0]}
  goals:
    - {name: tip, point: pen_tip, target: target, offset: [0.0, 0.0, 0.0], weight: 1.0, k: 10.0}
    - {name: pen_axis, point: pen_back, target: target, offset: [0.0, 0.0, -0.10], weight: 0.1, k: 10.0}
  link_edges: none
  report: {tip_goal: tip, axis_goal: pen_axis}
