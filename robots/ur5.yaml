# ur5: made by make_robot from example-robot-data://robots/ur_description/urdf/ur5_robot.urdf (chain world -> tool0).
#
#   make_robot --urdf example-robot-data://robots/ur_description/urdf/ur5_robot.urdf --tip tool0 --tool 0 0 0.15 --name ur5 --joint-limits robots/joint_limits/ur5.yaml --limits-source 'Universal Robots publishes none: our own conservative choice, see the file' -o robots --config-dir config
#
# The task is the LWR's (robots/lwr.yaml, Sec. IV-A): a virtual pen on the tip frame, its tip
# (pen_tip, at the tool offset) on the target and a second point (pen_back, 10 cm back along
# the tip frame's z axis) 10 cm behind it, so that the pen keeps the target's z axis. The pen
# is not in the URDF: it has no collision geometry and no collision spheres.
#
# Units: metres, radians, seconds. The world frame is the URDF's root link frame.
robot:
  name: ur5
  urdf: example-robot-data://robots/ur_description/urdf/ur5_robot.urdf

  # Controlled joints: the movable joints of the URDF chain world -> tool0, base first.
  joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]
  # Every other movable joint of the URDF, held at 0 (inside its limits).
  locked_joints: {}

  # Home [rad]: chosen by make_robot, the largest smallest singular value of the 6-D tip
  # Jacobian (tool point) found in the joint box 0.1 of each range away from the limits (256
  # seeds, the best 8 refined by Nelder-Mead), with the pen within 30 degrees of straight down
  # and its tip 15 cm above z = 0 and 30 cm out from the base's z axis (the task), free of
  # self-collision (non-adjacent links 1 cm apart) and above z = 0: 0.260; tip at (0.159,
  # -0.337, 0.157) m.
  home: [-3.7906, -1.493, -1.9417, -1.7295, -4.9866, 2.3991]

  # Acceleration [rad/s^2] and jerk [rad/s^3] limits, in the layout of a MoveIt / ros2_control
  # joint_limits.yaml (a user's own file overrides them: parameter joint_limits_file). Velocity
  # limits are the URDF's. From robots/joint_limits/ur5.yaml (Universal Robots publishes none:
  # our own conservative choice, see the file).
  joint_limits:
    shoulder_pan_joint: {has_acceleration_limits: true, max_acceleration: 15.0, has_jerk_limits: true, max_jerk: 7500.0}
    shoulder_lift_joint: {has_acceleration_limits: true, max_acceleration: 15.0, has_jerk_limits: true, max_jerk: 7500.0}
    elbow_joint: {has_acceleration_limits: true, max_acceleration: 15.0, has_jerk_limits: true, max_jerk: 7500.0}
    wrist_1_joint: {has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}
    wrist_2_joint: {has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}
    wrist_3_joint: {has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}

  # Collision spheres (offsets [m] in the link frames) enclose PyBullet's collision geometry of
  # each link: meshes as the convex hull of their vertices plus PyBullet's 1 mm margin, boxes,
  # spheres and (implicit) cylinders exactly, in the link frame with the collision origin.
  # Fitted per link by make_robot (reldist_ros/robot_setup/fit.py): samples at most 3 mm apart
  # on that geometry, a greedy set cover of candidate spheres inside it, each sample at least 2
  # mm inside a sphere, then Lloyd-like rounds moving each sphere to where it protrudes least,
  # then each shrunk to what only it covers; 59 spheres in all. Protrusion: how far the union's
  # surface lies outside the link's geometry (PyBullet's closest points).
  points:
    # base_link (mesh): 13 spheres, protrusion median 14.7 mm, max 27.4 mm.
    - {name: base_link_0, frame: base_link, offset: [-0.0166, 0.0413, 0.0052], radius: 0.0366}
    - {name: base_link_1, frame: base_link, offset: [-0.0077, -0.0449, 0.0088], radius: 0.0255}
    - {name: base_link_2, frame: base_link, offset: [-0.0499, -0.0089, 0.0052], radius: 0.0341}
    - {name: base_link_3, frame: base_link, offset: [0.0104, 0.0564, 0.0071], radius: 0.0323}
    - {name: base_link_4, frame: base_link, offset: [-0.0208, -0.0267, 0.0082], radius: 0.0182}
    - {name: base_link_5, frame: base_link, offset: [0.0115, -0.0701, 0.0053], radius: 0.0309}
    - {name: base_link_6, frame: base_link, offset: [-0.0486, 0.0292, 0.005], radius: 0.0344}
    - {name: base_link_7, frame: base_link, offset: [-0.0413, -0.0441, 0.0062], radius: 0.0297}
    - {name: base_link_8, frame: base_link, offset: [0.0527, 0.0118, 0.007], radius: 0.0375}
    - {name: base_link_9, frame: base_link, offset: [-0.0036, -0.0058, 0.0119], radius: 0.0342}
    - {name: base_link_10, frame: base_link, offset: [0.0413, -0.0332, 0.0077], radius: 0.0393}
    - {name: base_link_11, frame: base_link, offset: [0.0307, 0.0347, 0.0055], radius: 0.0336}
    - {name: base_link_12, frame: base_link, offset: [-0.0087, -0.082, 0.0064], radius: 0.0354}
    # shoulder_link (mesh): 13 spheres, protrusion median 10.8 mm, max 21.9 mm.
    - {name: shoulder_link_0, frame: shoulder_link, offset: [-0.0015, -0.0005, 0.009], radius: 0.0719}
    - {name: shoulder_link_1, frame: shoulder_link, offset: [0.0149, 0.0224, -0.0238], radius: 0.0631}
    - {name: shoulder_link_2, frame: shoulder_link, offset: [-0.0101, 0.021, 0.0188], radius: 0.0673}
    - {name: shoulder_link_3, frame: shoulder_link, offset: [-0.0095, 0.018, -0.017], radius: 0.0713}
    - {name: shoulder_link_4, frame: shoulder_link, offset: [0.01, 0.0213, 0.0188], radius: 0.0663}
    - {name: shoulder_link_5, frame: shoulder_link, offset: [0.0068, -0.0265, -0.0401], radius: 0.0467}
    - {name: shoulder_link_6, frame: shoulder_link, offset: [-0.0246, -0.0063, -0.0356], radius: 0.0502}
    - {name: shoulder_link_7, frame: shoulder_link, offset: [0.026, -0.0073, -0.0386], radius: 0.0488}
    - {name: shoulder_link_8, frame: shoulder_link, offset: [-0.0199, 0.0346, 0.0006], radius: 0.0581}
    - {name: shoulder_link_9, frame: shoulder_link, offset: [0.0207, 0.0362, 0.0017], radius: 0.0573}
    - {name: shoulder_link_10, frame: shoulder_link, offset: [-0.0215, -0.0348, -0.0504], radius: 0.0285}
    - {name: shoulder_link_11, frame: shoulder_link, offset: [-0.0381, -0.0087, 0.042], radius: 0.0258}
    - {name: shoulder_link_12, frame: shoulder_link, offset: [0.0126, -0.0044, 0.0232], radius: 0.0577}
    # upper_arm_link (mesh): 8 spheres, protrusion median 22.1 mm, max 45.2 mm.
    - {name: upper_arm_link_0, frame: upper_arm_link, offset: [0.0082, -0.0046, 0.3646], radius: 0.0973}
    - {name: upper_arm_link_1, frame: upper_arm_link, offset: [0.0066, -0.0026, 0.0332], radius: 0.0961}
    - {name: upper_arm_link_2, frame: upper_arm_link, offset: [-0.0004, 0.0215, 0.2063], radius: 0.0893}
    - {name: upper_arm_link_3, frame: upper_arm_link, offset: [-0.0022, -0.0085, 0.0024], radius: 0.0871}
    - {name: upper_arm_link_4, frame: upper_arm_link, offset: [-0.0035, -0.01, 0.4122], radius: 0.0935}
    - {name: upper_arm_link_5, frame: upper_arm_link, offset: [0.0029, -0.0235, 0.2009], radius: 0.0832}
    - {name: upper_arm_link_6, frame: upper_arm_link, offset: [-0.004, -0.0065, 0.1151], radius: 0.1004}
    - {name: upper_arm_link_7, frame: upper_arm_link, offset: [-0.0062, -0.0108, 0.2891], radius: 0.0996}
    # forearm_link (mesh): 12 spheres, protrusion median 15.8 mm, max 43.6 mm.
    - {name: forearm_link_0, frame: forearm_link, offset: [-0.0006, 0.0166, 0.145], radius: 0.0744}
    - {name: forearm_link_1, frame: forearm_link, offset: [-0.0138, 0.023, 0.0152], radius: 0.0640}
    - {name: forearm_link_2, frame: forearm_link, offset: [-0.0088, 0.0082, 0.265], radius: 0.0747}
    - {name: forearm_link_3, frame: forearm_link, offset: [-0.0042, -0.0212, 0.3752], radius: 0.0627}
    - {name: forearm_link_4, frame: forearm_link, offset: [0.0069, 0.0074, 0.3274], radius: 0.0681}
    - {name: forearm_link_5, frame: forearm_link, offset: [0.0043, 0.0107, 0.2042], radius: 0.0717}
    - {name: forearm_link_6, frame: forearm_link, offset: [0.0133, 0.0174, 0.0293], radius: 0.0681}
    - {name: forearm_link_7, frame: forearm_link, offset: [0.0009, 0.036, -0.0049], radius: 0.0632}
    - {name: forearm_link_8, frame: forearm_link, offset: [-0.002, 0.0211, 0.3801], radius: 0.0601}
    - {name: forearm_link_9, frame: forearm_link, offset: [-0.0055, -0.017, 0.2971], radius: 0.0574}
    - {name: forearm_link_10, frame: forearm_link, offset: [-0.0033, 0.0216, 0.0826], radius: 0.0737}
    - {name: forearm_link_11, frame: forearm_link, offset: [-0.0434, 0.0449, -0.0182], radius: 0.0183}
    # wrist_1_link (mesh): 5 spheres, protrusion median 9.0 mm, max 22.0 mm.
    - {name: wrist_1_link_0, frame: wrist_1_link, offset: [0.0001, 0.0907, -0.0258], radius: 0.0479}
    - {name: wrist_1_link_1, frame: wrist_1_link, offset: [-0.0057, 0.0912, 0.0133], radius: 0.0556}
    - {name: wrist_1_link_2, frame: wrist_1_link, offset: [0.0087, 0.0785, 0.0089], radius: 0.0496}
    - {name: wrist_1_link_3, frame: wrist_1_link, offset: [-0.0022, 0.0763, -0.0053], radius: 0.0509}
    - {name: wrist_1_link_4, frame: wrist_1_link, offset: [0.0049, 0.0962, 0.0257], radius: 0.0435}
    # wrist_2_link (mesh): 6 spheres, protrusion median 9.5 mm, max 21.7 mm.
    - {name: wrist_2_link_0, frame: wrist_2_link, offset: [-0.0002, -0.0273, 0.0923], radius: 0.0465}
    - {name: wrist_2_link_1, frame: wrist_2_link, offset: [0.0057, 0.0136, 0.0927], radius: 0.0552}
    - {name: wrist_2_link_2, frame: wrist_2_link, offset: [-0.0091, 0.0133, 0.0874], radius: 0.0490}
    - {name: wrist_2_link_3, frame: wrist_2_link, offset: [-0.0074, -0.006, 0.0781], radius: 0.0479}
    - {name: wrist_2_link_4, frame: wrist_2_link, offset: [0.0055, -0.0104, 0.0774], radius: 0.0504}
    - {name: wrist_2_link_5, frame: wrist_2_link, offset: [-0.0046, 0.0279, 0.1024], radius: 0.0410}
    # wrist_3_link (mesh): 1 spheres, protrusion median 7.0 mm, max 30.1 mm.
    - {name: wrist_3_link_0, frame: wrist_3_link, offset: [-0.0004, 0.0609, 0.0016], radius: 0.0450}
    # ee_link (box): 1 spheres, protrusion median 4.8 mm, max 7.1 mm.
    - {name: ee_link_0, frame: ee_link, offset: [-0.0108, 0.0, -0.0001], radius: 0.0114}
    # No spheres (no collision geometry, or left out: --moving-only): base, tool0, world.
    # Task points (radius 0: not collision spheres): the tool tip, and 10 cm back on its axis.
    - {name: pen_tip, frame: tool0, offset: [0.0, 0.0, 0.15], radius: 0.0}
    - {name: pen_back, frame: tool0, offset: [0.0, 0.0, 0.05], radius: 0.0}

  # The target is the tip frame's pose at home (its z axis is the pen direction, back -> tip).
  targets:
    - {name: target, topic: target, position: [0.158926, -0.33653, 0.157035], orientation: [0.62739413, 0.73443826, -0.15253387, -0.20907048]}
  goals:
    - {name: tip, point: pen_tip, target: target, offset: [0.0, 0.0, 0.0], weight: 1.0, k: 10.0}
    - {name: pen_axis, point: pen_back, target: target, offset: [0.0, 0.0, -0.10], weight: 0.1, k: 10.0}
  link_edges: none
  report: {tip_goal: tip, axis_goal: pen_axis}
