# panda: made by make_robot from example-robot-data://robots/panda_description/urdf/panda.urdf (chain panda_link0 -> panda_hand_tcp).
#
#   make_robot --urdf example-robot-data://robots/panda_description/urdf/panda.urdf --tip panda_hand_tcp --name panda --joint-limits robots/joint_limits/panda.yaml --limits-source 'Franka Control Interface docs, robot and interface specifications' -o robots --config-dir config
#
# The task is the LWR's (robots/lwr.yaml, Sec. IV-A): a virtual pen on the tip frame, its tip
# (pen_tip, at the tool offset) on the target and a second point (pen_back, 10 cm back along
# the tip frame's z axis) 10 cm behind it, so that the pen keeps the target's z axis. The pen
# is not in the URDF: it has no collision geometry and no collision spheres.
#
# Units: metres, radians, seconds. The world frame is the URDF's root link frame.
robot:
  name: panda
  urdf: example-robot-data://robots/panda_description/urdf/panda.urdf

  # Controlled joints: the movable joints of the URDF chain panda_link0 -> panda_hand_tcp, base first.
  joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
  # Every other movable joint of the URDF, held at 0 (inside its limits).
  locked_joints:
    panda_finger_joint1: 0.0
    panda_finger_joint2: 0.0

  # Home [rad]: chosen by make_robot, the largest smallest singular value of the 6-D tip
  # Jacobian (tool point) found in the joint box 0.1 of each range away from the limits (256
  # seeds, the best 8 refined by Nelder-Mead), with the pen within 30 degrees of straight down
  # and its tip 15 cm above z = 0 and 30 cm out from the base's z axis (the task), free of
  # self-collision (non-adjacent links 1 cm apart) and above z = 0: 0.228; tip at (0.254,
  # -0.438, 0.376) m.
  home: [-0.993, -0.3713, -0.0323, -2.506, -0.3425, 2.6106, -0.7447]

  # Acceleration [rad/s^2] and jerk [rad/s^3] limits, in the layout of a MoveIt / ros2_control
  # joint_limits.yaml (a user's own file overrides them: parameter joint_limits_file). Velocity
  # limits are the URDF's. From robots/joint_limits/panda.yaml (Franka Control Interface docs,
  # robot and interface specifications).
  joint_limits:
    panda_joint1: {has_velocity_limits: true, max_velocity: 2.175, has_acceleration_limits: true, max_acceleration: 15.0, has_jerk_limits: true, max_jerk: 7500.0}
    panda_joint2: {has_velocity_limits: true, max_velocity: 2.175, has_acceleration_limits: true, max_acceleration: 7.5, has_jerk_limits: true, max_jerk: 3750.0}
    panda_joint3: {has_velocity_limits: true, max_velocity: 2.175, has_acceleration_limits: true, max_acceleration: 10.0, has_jerk_limits: true, max_jerk: 5000.0}
    panda_joint4: {has_velocity_limits: true, max_velocity: 2.175, has_acceleration_limits: true, max_acceleration: 12.5, has_jerk_limits: true, max_jerk: 6250.0}
    panda_joint5: {has_velocity_limits: true, max_velocity: 2.61, has_acceleration_limits: true, max_acceleration: 15.0, has_jerk_limits: true, max_jerk: 7500.0}
    panda_joint6: {has_velocity_limits: true, max_velocity: 2.61, has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}
    panda_joint7: {has_velocity_limits: true, max_velocity: 2.61, has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}

  # Collision spheres (offsets [m] in the link frames) enclose PyBullet's collision geometry of
  # each link: meshes as the convex hull of their vertices plus PyBullet's 1 mm margin, boxes,
  # spheres and (implicit) cylinders exactly, in the link frame with the collision origin.
  # Fitted per link by make_robot (reldist_ros/robot_setup/fit.py): samples at most 3 mm apart
  # on that geometry, a greedy set cover of candidate spheres inside it, each sample at least 2
  # mm inside a sphere, the spheres then shrunk and re-centred; 61 spheres in all. Protrusion:
  # how far the union's surface lies outside the link's geometry (PyBullet's closest points).
  points:
    # panda_link0 (mesh): 12 spheres, protrusion median 19.5 mm, max 45.9 mm.
    - {name: panda_link0_0, frame: panda_link0, offset: [-0.0426, 0.0, 0.0934], radius: 0.0804}
    - {name: panda_link0_1, frame: panda_link0, offset: [-0.1316, -0.0525, 0.0002], radius: 0.0279}
    - {name: panda_link0_2, frame: panda_link0, offset: [0.0407, -0.0595, 0.0012], radius: 0.0218}
    - {name: panda_link0_3, frame: panda_link0, offset: [0.04, 0.0608, 0.0014], radius: 0.0231}
    - {name: panda_link0_4, frame: panda_link0, offset: [-0.0039, -0.076, 0.0107], radius: 0.0397}
    - {name: panda_link0_5, frame: panda_link0, offset: [-0.0638, 0.0621, 0.0272], radius: 0.0373}
    - {name: panda_link0_6, frame: panda_link0, offset: [-0.019, 0.0716, 0.0233], radius: 0.0527}
    - {name: panda_link0_7, frame: panda_link0, offset: [-0.1418, 0.0, 0.0176], radius: 0.0440}
    - {name: panda_link0_8, frame: panda_link0, offset: [0.0523, -0.0001, 0.0102], radius: 0.0507}
    - {name: panda_link0_9, frame: panda_link0, offset: [-0.0658, -0.0249, 0.0314], radius: 0.0787}
    - {name: panda_link0_10, frame: panda_link0, offset: [0.0038, 0.0, 0.0702], radius: 0.0926}
    - {name: panda_link0_11, frame: panda_link0, offset: [-0.1056, 0.0469, 0.0254], radius: 0.0554}
    # panda_link1 (mesh): 7 spheres, protrusion median 16.9 mm, max 41.2 mm.
    - {name: panda_link1_0, frame: panda_link1, offset: [0.0038, -0.0182, -0.1632], radius: 0.0713}
    - {name: panda_link1_1, frame: panda_link1, offset: [-0.0397, 0.0043, -0.0527], radius: 0.0511}
    - {name: panda_link1_2, frame: panda_link1, offset: [0.0074, -0.0309, 0.0026], radius: 0.0711}
    - {name: panda_link1_3, frame: panda_link1, offset: [0.0099, -0.0302, -0.0837], radius: 0.0813}
    - {name: panda_link1_4, frame: panda_link1, offset: [-0.0114, 0.0055, -0.1526], radius: 0.0776}
    - {name: panda_link1_5, frame: panda_link1, offset: [-0.0094, -0.0805, -0.0116], radius: 0.0703}
    - {name: panda_link1_6, frame: panda_link1, offset: [-0.0513, -0.0005, 0.0084], radius: 0.0189}
    # panda_link2 (mesh): 7 spheres, protrusion median 14.3 mm, max 34.9 mm.
    - {name: panda_link2_0, frame: panda_link2, offset: [-0.0041, -0.1614, 0.0186], radius: 0.0690}
    - {name: panda_link2_1, frame: panda_link2, offset: [0.0351, -0.0953, -0.0342], radius: 0.0155}
    - {name: panda_link2_2, frame: panda_link2, offset: [-0.0044, 0.0023, 0.0282], radius: 0.0714}
    - {name: panda_link2_3, frame: panda_link2, offset: [-0.0049, -0.0796, 0.0307], radius: 0.0816}
    - {name: panda_link2_4, frame: panda_link2, offset: [0.0018, -0.149, 0.0005], radius: 0.0758}
    - {name: panda_link2_5, frame: panda_link2, offset: [0.0042, -0.0093, 0.0839], radius: 0.0672}
    - {name: panda_link2_6, frame: panda_link2, offset: [0.0411, -0.032, 0.0137], radius: 0.0424}
    # panda_link3 (mesh): 3 spheres, protrusion median 15.0 mm, max 47.3 mm.
    - {name: panda_link3_0, frame: panda_link3, offset: [0.0204, 0.0053, -0.0683], radius: 0.0774}
    - {name: panda_link3_1, frame: panda_link3, offset: [0.0657, 0.0398, -0.011], radius: 0.0882}
    - {name: panda_link3_2, frame: panda_link3, offset: [-0.0032, 0.0001, -0.1085], radius: 0.0611}
    # panda_link4 (mesh): 3 spheres, protrusion median 15.7 mm, max 50.8 mm.
    - {name: panda_link4_0, frame: panda_link4, offset: [-0.0649, 0.0703, 0.0054], radius: 0.0781}
    - {name: panda_link4_1, frame: panda_link4, offset: [-0.0169, 0.0121, 0.0398], radius: 0.0889}
    - {name: panda_link4_2, frame: panda_link4, offset: [-0.0847, 0.1158, -0.0003], radius: 0.0601}
    # panda_link5 (mesh): 3 spheres, protrusion median 18.2 mm, max 72.7 mm.
    - {name: panda_link5_0, frame: panda_link5, offset: [0.0044, 0.0278, -0.1687], radius: 0.0783}
    - {name: panda_link5_1, frame: panda_link5, offset: [-0.0106, 0.0529, -0.048], radius: 0.1142}
    - {name: panda_link5_2, frame: panda_link5, offset: [-0.003, 0.0039, -0.2313], radius: 0.0694}
    # panda_link6 (mesh): 4 spheres, protrusion median 16.4 mm, max 57.3 mm.
    - {name: panda_link6_0, frame: panda_link6, offset: [0.0057, -0.0012, 0.0097], radius: 0.0625}
    - {name: panda_link6_1, frame: panda_link6, offset: [0.0773, -0.0107, 0.0127], radius: 0.0667}
    - {name: panda_link6_2, frame: panda_link6, offset: [0.0658, 0.0368, -0.0034], radius: 0.0712}
    - {name: panda_link6_3, frame: panda_link6, offset: [0.075, -0.0483, -0.0058], radius: 0.0617}
    # panda_link7 (mesh): 3 spheres, protrusion median 10.7 mm, max 29.5 mm.
    - {name: panda_link7_0, frame: panda_link7, offset: [0.0061, 0.0061, 0.0746], radius: 0.0530}
    - {name: panda_link7_1, frame: panda_link7, offset: [0.0361, 0.0362, 0.083], radius: 0.0487}
    - {name: panda_link7_2, frame: panda_link7, offset: [-0.0048, -0.0046, 0.074], radius: 0.0528}
    # panda_hand (mesh): 12 spheres, protrusion median 10.9 mm, max 22.5 mm.
    - {name: panda_hand_0, frame: panda_hand, offset: [0.0006, -0.0048, 0.0153], radius: 0.0403}
    - {name: panda_hand_1, frame: panda_hand, offset: [0.0048, -0.0763, 0.0342], radius: 0.0345}
    - {name: panda_hand_2, frame: panda_hand, offset: [0.0012, 0.075, 0.0464], radius: 0.0346}
    - {name: panda_hand_3, frame: panda_hand, offset: [-0.003, -0.0693, 0.0004], radius: 0.0311}
    - {name: panda_hand_4, frame: panda_hand, offset: [-0.0065, -0.0382, 0.039], radius: 0.0386}
    - {name: panda_hand_5, frame: panda_hand, offset: [0.0, 0.0321, 0.0137], radius: 0.0448}
    - {name: panda_hand_6, frame: panda_hand, offset: [0.0059, -0.0361, 0.0004], radius: 0.0392}
    - {name: panda_hand_7, frame: panda_hand, offset: [0.001, -0.0738, 0.0536], radius: 0.0356}
    - {name: panda_hand_8, frame: panda_hand, offset: [-0.0001, 0.0758, 0.0161], radius: 0.0429}
    - {name: panda_hand_9, frame: panda_hand, offset: [0.0032, -0.0078, 0.0522], radius: 0.0310}
    - {name: panda_hand_10, frame: panda_hand, offset: [-0.0027, 0.0294, 0.0532], radius: 0.0365}
    - {name: panda_hand_11, frame: panda_hand, offset: [-0.0056, -0.0838, 0.0004], radius: 0.0306}
    # panda_leftfinger (box, box, box, box): 4 spheres, protrusion median 6.8 mm, max 12.7 mm.
    - {name: panda_leftfinger_0, frame: panda_leftfinger, offset: [0.0001, 0.0193, 0.0124], radius: 0.0195}
    - {name: panda_leftfinger_1, frame: panda_leftfinger, offset: [0.0002, 0.0077, 0.0442], radius: 0.0179}
    - {name: panda_leftfinger_2, frame: panda_leftfinger, offset: [0.0, 0.0068, 0.0022], radius: 0.0142}
    - {name: panda_leftfinger_3, frame: panda_leftfinger, offset: [-0.0002, 0.0153, 0.0293], radius: 0.0126}
    # panda_rightfinger (box, box, box, box): 3 spheres, protrusion median 7.8 mm, max 16.5 mm.
    - {name: panda_rightfinger_0, frame: panda_rightfinger, offset: [0.01, -0.0227, 0.0238], radius: 0.0067}
    - {name: panda_rightfinger_1, frame: panda_rightfinger, offset: [-0.0005, -0.0104, 0.0412], radius: 0.0215}
    - {name: panda_rightfinger_2, frame: panda_rightfinger, offset: [-0.0003, -0.0142, 0.0103], radius: 0.0214}
    # No spheres (no collision geometry, or left out: --moving-only): panda_link8, panda_hand_tcp.
    # Task points (radius 0: not collision spheres): the tool tip, and 10 cm back on its axis.
    - {name: pen_tip, frame: panda_hand_tcp, offset: [0.0, 0.0, 0.0], radius: 0.0}
    - {name: pen_back, frame: panda_hand_tcp, offset: [0.0, 0.0, -0.1], radius: 0.0}

  # The target is the tip frame's pose at home (its z axis is the pen direction, back -> tip).
  targets:
    - {name: target, topic: target, position: [0.254488, -0.43799, 0.376471], orientation: [0.8973046, 0.35758093, -0.04049668, 0.25561759]}
  goals:
    - {name: tip, point: pen_tip, target: target, offset: [0.0, 0.0, 0.0], weight: 1.0, k: 10.0}
    - {name: pen_axis, point: pen_back, target: target, offset: [0.0, 0.0, -0.10], weight: 0.1, k: 10.0}
  link_edges: none
  report: {tip_goal: tip, axis_goal: pen_axis}
