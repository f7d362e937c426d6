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
  # of meshes/link_<i>.stl plus PyBullet's 1 mm collision margin). Fitted per link by
  # make_robot's fit (reldist_ros/robot_setup/fit.py: samples at most 3 mm apart, each at
  # least 2 mm inside a sphere; a greedy set cover, Lloyd-like rounds that move each sphere to
  # where it protrudes least, then each shrunk to what only it covers), printed by
  #   make_robot --refit iiwa
  # 65 spheres; median protrusion at home 13.2 mm (the hand-made 19 spheres: 30.7 mm; measure
  # with make_robot --report-only iiwa). test/core/test_robots.py checks the enclosure against
  # PyBullet at random configurations. Offsets [m] are in the link frames.
  points:
    # lbr_iiwa_link_0 (mesh): 14 spheres, protrusion median 20.1 mm, max 48.2 mm.
    - {name: lbr_iiwa_link_0_0, frame: lbr_iiwa_link_0, offset: [0.0009, -0.0046, 0.0989], radius: 0.1083}
    - {name: lbr_iiwa_link_0_1, frame: lbr_iiwa_link_0, offset: [-0.0572, 0.0182, 0.0938], radius: 0.1004}
    - {name: lbr_iiwa_link_0_2, frame: lbr_iiwa_link_0, offset: [0.0426, 0.0595, 0.0329], radius: 0.0706}
    - {name: lbr_iiwa_link_0_3, frame: lbr_iiwa_link_0, offset: [-0.0673, -0.0445, 0.0377], radius: 0.0724}
    - {name: lbr_iiwa_link_0_4, frame: lbr_iiwa_link_0, offset: [0.0397, -0.0457, 0.0383], radius: 0.0858}
    - {name: lbr_iiwa_link_0_5, frame: lbr_iiwa_link_0, offset: [-0.0144, 0.0637, 0.0392], radius: 0.0807}
    - {name: lbr_iiwa_link_0_6, frame: lbr_iiwa_link_0, offset: [-0.094, 0.0196, 0.0402], radius: 0.0736}
    - {name: lbr_iiwa_link_0_7, frame: lbr_iiwa_link_0, offset: [-0.078, -0.014, 0.0897], radius: 0.0892}
    - {name: lbr_iiwa_link_0_8, frame: lbr_iiwa_link_0, offset: [0.0099, 0.0194, 0.0965], radius: 0.0965}
    - {name: lbr_iiwa_link_0_9, frame: lbr_iiwa_link_0, offset: [0.0641, 0.008, 0.0374], radius: 0.0805}
    - {name: lbr_iiwa_link_0_10, frame: lbr_iiwa_link_0, offset: [-0.0118, -0.0694, 0.0357], radius: 0.0727}
    - {name: lbr_iiwa_link_0_11, frame: lbr_iiwa_link_0, offset: [-0.1161, -0.0447, 0.0207], radius: 0.0359}
    - {name: lbr_iiwa_link_0_12, frame: lbr_iiwa_link_0, offset: [-0.0798, 0.0609, 0.0268], radius: 0.0492}
    - {name: lbr_iiwa_link_0_13, frame: lbr_iiwa_link_0, offset: [-0.1106, 0.0158, 0.127], radius: 0.0438}
    # lbr_iiwa_link_1 (mesh): 6 spheres, protrusion median 16.6 mm, max 42.4 mm.
    - {name: lbr_iiwa_link_1_0, frame: lbr_iiwa_link_1, offset: [-0.0, -0.0255, 0.1326], radius: 0.1125}
    - {name: lbr_iiwa_link_1_1, frame: lbr_iiwa_link_1, offset: [-0.0, -0.0258, 0.2032], radius: 0.0930}
    - {name: lbr_iiwa_link_1_2, frame: lbr_iiwa_link_1, offset: [-0.0, -0.0194, 0.0468], radius: 0.0939}
    - {name: lbr_iiwa_link_1_3, frame: lbr_iiwa_link_1, offset: [-0.0001, 0.0112, 0.0378], radius: 0.0916}
    - {name: lbr_iiwa_link_1_4, frame: lbr_iiwa_link_1, offset: [-0.0359, 0.0005, 0.0332], radius: 0.0696}
    - {name: lbr_iiwa_link_1_5, frame: lbr_iiwa_link_1, offset: [0.0328, -0.0002, 0.0356], radius: 0.0738}
    # lbr_iiwa_link_2 (mesh): 10 spheres, protrusion median 15.3 mm, max 40.3 mm.
    - {name: lbr_iiwa_link_2_0, frame: lbr_iiwa_link_2, offset: [0.0003, 0.0351, 0.0362], radius: 0.1054}
    - {name: lbr_iiwa_link_2_1, frame: lbr_iiwa_link_2, offset: [0.0003, 0.1458, 0.0176], radius: 0.0922}
    - {name: lbr_iiwa_link_2_2, frame: lbr_iiwa_link_2, offset: [0.0003, 0.0016, 0.0397], radius: 0.0979}
    - {name: lbr_iiwa_link_2_3, frame: lbr_iiwa_link_2, offset: [0.0003, 0.1724, -0.0198], radius: 0.0665}
    - {name: lbr_iiwa_link_2_4, frame: lbr_iiwa_link_2, offset: [0.0003, 0.0928, 0.0189], radius: 0.0854}
    - {name: lbr_iiwa_link_2_5, frame: lbr_iiwa_link_2, offset: [-0.0308, 0.1776, -0.0097], radius: 0.0537}
    - {name: lbr_iiwa_link_2_6, frame: lbr_iiwa_link_2, offset: [0.0301, 0.1754, -0.0113], radius: 0.0554}
    - {name: lbr_iiwa_link_2_7, frame: lbr_iiwa_link_2, offset: [0.0004, -0.0139, 0.0401], radius: 0.0912}
    - {name: lbr_iiwa_link_2_8, frame: lbr_iiwa_link_2, offset: [-0.0517, -0.0234, 0.0177], radius: 0.0393}
    - {name: lbr_iiwa_link_2_9, frame: lbr_iiwa_link_2, offset: [0.0485, -0.0251, 0.0186], radius: 0.0425}
    # lbr_iiwa_link_3 (mesh): 5 spheres, protrusion median 13.7 mm, max 30.5 mm.
    - {name: lbr_iiwa_link_3_0, frame: lbr_iiwa_link_3, offset: [-0.0001, 0.0058, 0.0478], radius: 0.0897}
    - {name: lbr_iiwa_link_3_1, frame: lbr_iiwa_link_3, offset: [-0.0, 0.0369, 0.1786], radius: 0.0898}
    - {name: lbr_iiwa_link_3_2, frame: lbr_iiwa_link_3, offset: [-0.0, 0.0362, 0.2165], radius: 0.0801}
    - {name: lbr_iiwa_link_3_3, frame: lbr_iiwa_link_3, offset: [-0.0, -0.0159, 0.0306], radius: 0.0689}
    - {name: lbr_iiwa_link_3_4, frame: lbr_iiwa_link_3, offset: [-0.0001, 0.0209, 0.1193], radius: 0.0816}
    # lbr_iiwa_link_4 (mesh): 9 spheres, protrusion median 15.4 mm, max 35.2 mm.
    - {name: lbr_iiwa_link_4_0, frame: lbr_iiwa_link_4, offset: [-0.0, 0.1237, 0.022], radius: 0.0854}
    - {name: lbr_iiwa_link_4_1, frame: lbr_iiwa_link_4, offset: [-0.0, 0.0011, 0.0453], radius: 0.0873}
    - {name: lbr_iiwa_link_4_2, frame: lbr_iiwa_link_4, offset: [-0.0, 0.0644, 0.0262], radius: 0.0842}
    - {name: lbr_iiwa_link_4_3, frame: lbr_iiwa_link_4, offset: [-0.0, 0.1581, -0.0267], radius: 0.0581}
    - {name: lbr_iiwa_link_4_4, frame: lbr_iiwa_link_4, offset: [-0.0212, 0.1523, 0.001], radius: 0.0659}
    - {name: lbr_iiwa_link_4_5, frame: lbr_iiwa_link_4, offset: [0.0173, 0.1508, 0.0002], radius: 0.0700}
    - {name: lbr_iiwa_link_4_6, frame: lbr_iiwa_link_4, offset: [-0.0382, 0.1759, -0.0423], radius: 0.0192}
    - {name: lbr_iiwa_link_4_7, frame: lbr_iiwa_link_4, offset: [-0.0, 0.0258, 0.0273], radius: 0.0781}
    - {name: lbr_iiwa_link_4_8, frame: lbr_iiwa_link_4, offset: [0.0393, 0.1798, -0.0491], radius: 0.0113}
    # lbr_iiwa_link_5 (mesh): 11 spheres, protrusion median 10.4 mm, max 34.7 mm.
    - {name: lbr_iiwa_link_5_0, frame: lbr_iiwa_link_5, offset: [0.0001, 0.006, 0.0562], radius: 0.0705}
    - {name: lbr_iiwa_link_5_1, frame: lbr_iiwa_link_5, offset: [0.0001, 0.0415, 0.1452], radius: 0.0658}
    - {name: lbr_iiwa_link_5_2, frame: lbr_iiwa_link_5, offset: [0.0001, -0.0077, 0.0282], radius: 0.0742}
    - {name: lbr_iiwa_link_5_3, frame: lbr_iiwa_link_5, offset: [0.0001, 0.0226, 0.0946], radius: 0.0738}
    - {name: lbr_iiwa_link_5_4, frame: lbr_iiwa_link_5, offset: [0.0001, 0.0147, 0.0363], radius: 0.0751}
    - {name: lbr_iiwa_link_5_5, frame: lbr_iiwa_link_5, offset: [-0.017, 0.0653, 0.2193], radius: 0.0458}
    - {name: lbr_iiwa_link_5_6, frame: lbr_iiwa_link_5, offset: [0.0172, 0.0658, 0.2195], radius: 0.0453}
    - {name: lbr_iiwa_link_5_7, frame: lbr_iiwa_link_5, offset: [-0.0264, 0.0019, 0.0291], radius: 0.0588}
    - {name: lbr_iiwa_link_5_8, frame: lbr_iiwa_link_5, offset: [0.0295, 0.0003, 0.0268], radius: 0.0544}
    - {name: lbr_iiwa_link_5_9, frame: lbr_iiwa_link_5, offset: [0.0001, 0.0533, 0.1807], radius: 0.0602}
    - {name: lbr_iiwa_link_5_10, frame: lbr_iiwa_link_5, offset: [0.0001, 0.0674, 0.241], radius: 0.0351}
    # lbr_iiwa_link_6 (mesh): 9 spheres, protrusion median 9.5 mm, max 23.0 mm.
    - {name: lbr_iiwa_link_6_0, frame: lbr_iiwa_link_6, offset: [0.0006, -0.0006, 0.0001], radius: 0.0833}
    - {name: lbr_iiwa_link_6_1, frame: lbr_iiwa_link_6, offset: [-0.0084, 0.0295, -0.0132], radius: 0.0687}
    - {name: lbr_iiwa_link_6_2, frame: lbr_iiwa_link_6, offset: [-0.0016, -0.0335, 0.0155], radius: 0.0621}
    - {name: lbr_iiwa_link_6_3, frame: lbr_iiwa_link_6, offset: [0.0106, 0.0455, 0.0072], radius: 0.0595}
    - {name: lbr_iiwa_link_6_4, frame: lbr_iiwa_link_6, offset: [-0.027, 0.058, 0.0143], radius: 0.0377}
    - {name: lbr_iiwa_link_6_5, frame: lbr_iiwa_link_6, offset: [0.0098, 0.0314, -0.0105], radius: 0.0675}
    - {name: lbr_iiwa_link_6_6, frame: lbr_iiwa_link_6, offset: [0.0126, -0.0414, 0.0239], radius: 0.0466}
    - {name: lbr_iiwa_link_6_7, frame: lbr_iiwa_link_6, offset: [-0.0362, 0.0636, -0.0041], radius: 0.0282}
    - {name: lbr_iiwa_link_6_8, frame: lbr_iiwa_link_6, offset: [-0.0071, 0.0548, 0.0249], radius: 0.0436}
    # lbr_iiwa_link_7 (mesh): 1 spheres, protrusion median 6.4 mm, max 37.1 mm.
    - {name: lbr_iiwa_link_7_0, frame: lbr_iiwa_link_7, offset: [0.0001, -0.0001, 0.0076], radius: 0.0559}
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
