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
  # mm inside a sphere, the spheres then shrunk and re-centred; 33 spheres in all. Protrusion:
  # how far the union's surface lies outside the link's geometry (PyBullet's closest points).
  points:
    # base_link (mesh): 10 spheres, protrusion median 16.8 mm, max 37.1 mm.
    - {name: base_link_0, frame: base_link, offset: [0.0096, -0.0688, 0.0094], radius: 0.0384}
    - {name: base_link_1, frame: base_link, offset: [-0.0667, 0.0148, 0.0041], radius: 0.0314}
    - {name: base_link_2, frame: base_link, offset: [0.0403, -0.0061, 0.0054], radius: 0.0464}
    - {name: base_link_3, frame: base_link, offset: [0.021, 0.06, 0.0047], radius: 0.0221}
    - {name: base_link_4, frame: base_link, offset: [-0.0403, -0.0296, 0.0057], radius: 0.0403}
    - {name: base_link_5, frame: base_link, offset: [0.0453, 0.0379, 0.0088], radius: 0.0315}
    - {name: base_link_6, frame: base_link, offset: [0.0257, -0.035, 0.009], radius: 0.0387}
    - {name: base_link_7, frame: base_link, offset: [-0.017, -0.0875, 0.0042], radius: 0.0348}
    - {name: base_link_8, frame: base_link, offset: [-0.0174, 0.0393, 0.0051], radius: 0.0465}
    - {name: base_link_9, frame: base_link, offset: [-0.0237, -0.0051, 0.0094], radius: 0.0307}
    # shoulder_link (mesh): 1 spheres, protrusion median 17.3 mm, max 32.4 mm.
    - {name: shoulder_link_0, frame: shoulder_link, offset: [-0.0, 0.0061, -0.0036], radius: 0.0925}
    # upper_arm_link (mesh): 10 spheres, protrusion median 24.2 mm, max 77.2 mm.
    - {name: upper_arm_link_0, frame: upper_arm_link, offset: [0.0017, -0.0035, -0.0008], radius: 0.0887}
    - {name: upper_arm_link_1, frame: upper_arm_link, offset: [-0.006, -0.0596, 0.3991], radius: 0.0844}
    - {name: upper_arm_link_2, frame: upper_arm_link, offset: [0.0041, 0.0007, 0.1283], radius: 0.0942}
    - {name: upper_arm_link_3, frame: upper_arm_link, offset: [0.0451, -0.0003, 0.3401], radius: 0.0699}
    - {name: upper_arm_link_4, frame: upper_arm_link, offset: [-0.012, 0.0153, 0.4012], radius: 0.0990}
    - {name: upper_arm_link_5, frame: upper_arm_link, offset: [-0.0001, -0.0532, 0.2991], radius: 0.0746}
    - {name: upper_arm_link_6, frame: upper_arm_link, offset: [0.0004, -0.0131, 0.2003], radius: 0.1002}
    - {name: upper_arm_link_7, frame: upper_arm_link, offset: [0.014, -0.0416, 0.4647], radius: 0.0449}
    - {name: upper_arm_link_8, frame: upper_arm_link, offset: [-0.0027, 0.0192, 0.2811], radius: 0.0854}
    - {name: upper_arm_link_9, frame: upper_arm_link, offset: [-0.0085, -0.0102, 0.05], radius: 0.1012}
    # forearm_link (mesh): 8 spheres, protrusion median 21.4 mm, max 54.3 mm.
    - {name: forearm_link_0, frame: forearm_link, offset: [-0.0105, 0.0182, 0.1134], radius: 0.0907}
    - {name: forearm_link_1, frame: forearm_link, offset: [-0.0016, -0.0461, 0.3238], radius: 0.0391}
    - {name: forearm_link_2, frame: forearm_link, offset: [0.0075, 0.0091, 0.2139], radius: 0.0779}
    - {name: forearm_link_3, frame: forearm_link, offset: [0.0175, 0.0202, 0.0144], radius: 0.0752}
    - {name: forearm_link_4, frame: forearm_link, offset: [0.011, 0.0006, 0.3718], radius: 0.0801}
    - {name: forearm_link_5, frame: forearm_link, offset: [-0.0068, 0.0067, 0.291], radius: 0.0747}
    - {name: forearm_link_6, frame: forearm_link, offset: [-0.0536, 0.0364, 0.0133], radius: 0.0400}
    - {name: forearm_link_7, frame: forearm_link, offset: [-0.0105, 0.0368, -0.0321], radius: 0.0517}
    # wrist_1_link (mesh): 1 spheres, protrusion median 12.4 mm, max 26.5 mm.
    - {name: wrist_1_link_0, frame: wrist_1_link, offset: [0.0, 0.0929, -0.0026], radius: 0.0660}
    # wrist_2_link (mesh): 1 spheres, protrusion median 13.0 mm, max 26.7 mm.
    - {name: wrist_2_link_0, frame: wrist_2_link, offset: [-0.0, -0.0027, 0.0944], radius: 0.0662}
    # wrist_3_link (mesh): 1 spheres, protrusion median 7.0 mm, max 29.9 mm.
    - {name: wrist_3_link_0, frame: wrist_3_link, offset: [-0.0, 0.061, 0.0017], radius: 0.0449}
    # ee_link (box): 1 spheres, protrusion median 4.3 mm, max 5.8 mm.
    - {name: ee_link_0, frame: ee_link, offset: [-0.01, 0.0, 0.0], radius: 0.0109}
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
