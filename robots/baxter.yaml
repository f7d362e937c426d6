# Rethink Baxter (14 DOF, example-robot-data): the liquid pouring task of the paper (Sec. IV-B).
#
# The left hand holds a cup, the right hand a bottle. One relative distance space encodes
# both hands: the cup follows its target pose and stays upright; the bottle tip is kept
# directly above the cup (a robot-robot goal edge: both ends move with the robot) and the
# bottle centre above that, on the cup axis, so that the bottle stays orthogonal to the cup
# (phi*_goal(centre) = d_c = 0, Sec. IV-B). w_tip > w_obstacle >> w_virtual, as for the LWR.
#
# Units: metres, radians, seconds. The world frame is Baxter's `base` frame (z up, x forward;
# the base sits on the pedestal about 0.93 m above the floor).
robot:
  name: baxter
  urdf: example-robot-data://robots/baxter_description/urdf/baxter.urdf

  # Controlled joints, in command order: left arm then right arm, shoulder to wrist.
  joints: [left_s0, left_s1, left_e0, left_e1, left_w0, left_w1, left_w2,
           right_s0, right_s1, right_e0, right_e1, right_w0, right_w1, right_w2]
  # Held still: the head and the (closed) grippers.
  locked_joints:
    head_pan: 0.0
    l_gripper_l_finger_joint: 0.0
    l_gripper_r_finger_joint: 0.0
    r_gripper_l_finger_joint: 0.0
    r_gripper_r_finger_joint: 0.0

  # Home [rad]: both arms bent in front of the torso. The left gripper is horizontal, pointing
  # inwards (its z axis ~ -y), its x axis up: it holds the cup by the wall, the cup upright,
  # the cup centre at (0.620, -0.030, -0.020) m, about table height. The right gripper points
  # straight down above it with the bottle tip 10 cm above the cup centre: every goal below
  # is met at home (errors < 1 mm). Joint limits are at least 0.8 rad away.
  home: [0.192, 0.238, -0.67, 1.546, -0.699, 0.945, -0.329,
         0.797, -1.186, 0.53, 1.563, -0.201, 1.248, 0.0]

  # Acceleration [rad/s^2] and jerk [rad/s^3] limits, in the layout of a MoveIt / ros2_control
  # joint_limits.yaml (a user's own file overrides them: parameter joint_limits_file). Rethink
  # publishes no joint acceleration or jerk limits for Baxter's series-elastic arms, so these
  # are our own conservative choice, at most 20 rad/s^2 as issue #17 asks: 10 on the
  # shoulder and elbow joints (URDF velocity 1.5 rad/s), 20 on the wrist (4 rad/s); each
  # reaches its full acceleration in 2 ms (Franka publishes 7500 rad/s^3 with 15 rad/s^2 for its big
  # axes: the same order). Velocity limits are the URDF's. Chosen by measurement: at 1/5 of
  # these (10 ms to full acceleration) the gain-20 loop overshoots and settles slowly.
  joint_limits:
    left_s0: {has_acceleration_limits: true, max_acceleration: 10.0, has_jerk_limits: true, max_jerk: 5000.0}
    left_s1: {has_acceleration_limits: true, max_acceleration: 10.0, has_jerk_limits: true, max_jerk: 5000.0}
    left_e0: {has_acceleration_limits: true, max_acceleration: 10.0, has_jerk_limits: true, max_jerk: 5000.0}
    left_e1: {has_acceleration_limits: true, max_acceleration: 10.0, has_jerk_limits: true, max_jerk: 5000.0}
    left_w0: {has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}
    left_w1: {has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}
    left_w2: {has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}
    right_s0: {has_acceleration_limits: true, max_acceleration: 10.0, has_jerk_limits: true, max_jerk: 5000.0}
    right_s1: {has_acceleration_limits: true, max_acceleration: 10.0, has_jerk_limits: true, max_jerk: 5000.0}
    right_e0: {has_acceleration_limits: true, max_acceleration: 10.0, has_jerk_limits: true, max_jerk: 5000.0}
    right_e1: {has_acceleration_limits: true, max_acceleration: 10.0, has_jerk_limits: true, max_jerk: 5000.0}
    right_w0: {has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}
    right_w1: {has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}
    right_w2: {has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}

  # Virtual points. Collision spheres fitted by make_robot (`make_robot --refit baxter --rename
  # left_=l_ right_=r_ --max-spheres 3`, issue #21): 27 on the left arm, 29 on the right (its
  # fingertips are cylinders, the left's boxes), enclosing PyBullet's collision geometry (the
  # URDF's cylinders and boxes) of every link moved by an arm joint, at most 3 a link; median
  # protrusion beyond that geometry 12.2 mm (the hand-made 32 spheres of 9 and 6 cm: 24.7 mm;
  # the default 16 a link: 7.3 mm with 142 spheres, most of them on the fingers). The fixed
  # torso, head and pedestal are NOT modelled: no joint moves them, so their edges would have
  # zero Jacobian rows. test/core/test_robots.py (check_robot) checks the enclosure against
  # PyBullet.
  points:
    # --- left arm ---
    - {name: l_upper_shoulder_0, frame: left_upper_shoulder, offset: [0.0, 0.0, 0.2087], radius: 0.0897}
    - {name: l_upper_shoulder_1, frame: left_upper_shoulder, offset: [0.0, 0.0, 0.0447], radius: 0.0771}
    - {name: l_upper_shoulder_2, frame: left_upper_shoulder, offset: [0.0, 0.0, 0.1171], radius: 0.0676}
    - {name: l_lower_shoulder_0, frame: left_lower_shoulder, offset: [0.0, 0.0, 0.0], radius: 0.0871}
    - {name: l_upper_elbow_0, frame: left_upper_elbow, offset: [0.0, 0.0, -0.0535], radius: 0.0826}
    - {name: l_lower_elbow_0, frame: left_lower_elbow, offset: [-0.0, 0.0001, -0.001], radius: 0.0811}
    - {name: l_upper_forearm_0, frame: left_upper_forearm, offset: [0.0, 0.0, -0.044], radius: 0.0766}
    - {name: l_lower_forearm_0, frame: left_lower_forearm, offset: [-0.0, 0.0001, -0.001], radius: 0.0811}
    - {name: l_wrist_0, frame: left_wrist, offset: [-0.0, -0.0001, -0.001], radius: 0.1051}
    - {name: l_hand_link_0, frame: left_hand_link, offset: [0.0, 0.0, -0.0232], radius: 0.0485}
    - {name: l_gripper_base_link_0, frame: left_gripper_base_link, offset: [0.002, -0.0042, 0.0024], radius: 0.0380}
    - {name: l_gripper_base_link_1, frame: left_gripper_base_link, offset: [0.0, -0.0357, -0.0], radius: 0.0346}
    - {name: l_gripper_base_link_2, frame: left_gripper_base_link, offset: [-0.0001, 0.0321, -0.001], radius: 0.0372}
    - {name: l_gripper_l_finger_0, frame: l_gripper_l_finger, offset: [0.0006, 0.0032, 0.0286], radius: 0.0387}
    - {name: l_gripper_l_finger_1, frame: l_gripper_l_finger, offset: [-0.0002, 0.0171, 0.0894], radius: 0.0331}
    - {name: l_gripper_l_finger_2, frame: l_gripper_l_finger, offset: [-0.0074, -0.0241, -0.0001], radius: 0.0150}
    - {name: l_gripper_l_finger_tip_0, frame: l_gripper_l_finger_tip, offset: [-0.0002, -0.005, -0.0164], radius: 0.0315}
    - {name: l_gripper_r_finger_0, frame: l_gripper_r_finger, offset: [-0.0001, -0.017, 0.0333], radius: 0.0222}
    - {name: l_gripper_r_finger_1, frame: l_gripper_r_finger, offset: [-0.0002, -0.0175, 0.0852], radius: 0.0360}
    - {name: l_gripper_r_finger_2, frame: l_gripper_r_finger, offset: [0.0024, 0.0025, 0.0093], radius: 0.0305}
    - {name: l_gripper_r_finger_tip_0, frame: l_gripper_r_finger_tip, offset: [0.0, 0.0025, -0.0159], radius: 0.0313}
    - {name: l_upper_forearm_visual_0, frame: left_upper_forearm_visual, offset: [0.0, 0.0, 0.208], radius: 0.0900}
    - {name: l_upper_forearm_visual_1, frame: left_upper_forearm_visual, offset: [0.0, 0.0, 0.0441], radius: 0.0767}
    - {name: l_upper_forearm_visual_2, frame: left_upper_forearm_visual, offset: [0.0, 0.0, 0.1158], radius: 0.0677}
    - {name: l_upper_elbow_visual_0, frame: left_upper_elbow_visual, offset: [0.0, 0.0, 0.2093], radius: 0.0898}
    - {name: l_upper_elbow_visual_1, frame: left_upper_elbow_visual, offset: [0.0, 0.0, 0.0449], radius: 0.0772}
    - {name: l_upper_elbow_visual_2, frame: left_upper_elbow_visual, offset: [0.0, 0.0, 0.1174], radius: 0.0677}
    # --- right arm ---
    - {name: r_upper_shoulder_0, frame: right_upper_shoulder, offset: [0.0, 0.0, 0.2087], radius: 0.0897}
    - {name: r_upper_shoulder_1, frame: right_upper_shoulder, offset: [0.0, 0.0, 0.0447], radius: 0.0771}
    - {name: r_upper_shoulder_2, frame: right_upper_shoulder, offset: [0.0, 0.0, 0.1171], radius: 0.0676}
    - {name: r_lower_shoulder_0, frame: right_lower_shoulder, offset: [0.0, 0.0, 0.0], radius: 0.0871}
    - {name: r_upper_elbow_0, frame: right_upper_elbow, offset: [0.0, 0.0, -0.0535], radius: 0.0826}
    - {name: r_lower_elbow_0, frame: right_lower_elbow, offset: [-0.0, 0.0001, -0.001], radius: 0.0811}
    - {name: r_upper_forearm_0, frame: right_upper_forearm, offset: [0.0, 0.0, -0.044], radius: 0.0766}
    - {name: r_lower_forearm_0, frame: right_lower_forearm, offset: [-0.0, 0.0001, -0.001], radius: 0.0811}
    - {name: r_wrist_0, frame: right_wrist, offset: [-0.0, -0.0001, -0.001], radius: 0.1051}
    - {name: r_hand_link_0, frame: right_hand_link, offset: [0.0, 0.0, -0.0232], radius: 0.0485}
    - {name: r_gripper_base_link_0, frame: right_gripper_base_link, offset: [0.002, -0.0042, 0.0024], radius: 0.0380}
    - {name: r_gripper_base_link_1, frame: right_gripper_base_link, offset: [0.0, -0.0357, -0.0], radius: 0.0346}
    - {name: r_gripper_base_link_2, frame: right_gripper_base_link, offset: [-0.0001, 0.0321, -0.001], radius: 0.0372}
    - {name: r_gripper_l_finger_0, frame: r_gripper_l_finger, offset: [0.0006, 0.0032, 0.0286], radius: 0.0387}
    - {name: r_gripper_l_finger_1, frame: r_gripper_l_finger, offset: [-0.0002, 0.0171, 0.0894], radius: 0.0331}
    - {name: r_gripper_l_finger_2, frame: r_gripper_l_finger, offset: [-0.0074, -0.0241, -0.0001], radius: 0.0150}
    - {name: r_gripper_l_finger_tip_0, frame: r_gripper_l_finger_tip, offset: [0.0, -0.0045, -0.0246], radius: 0.0156}
    - {name: r_gripper_l_finger_tip_1, frame: r_gripper_l_finger_tip, offset: [-0.0, -0.0044, -0.0043], radius: 0.0135}
    - {name: r_gripper_r_finger_0, frame: r_gripper_r_finger, offset: [-0.0001, -0.017, 0.0333], radius: 0.0222}
    - {name: r_gripper_r_finger_1, frame: r_gripper_r_finger, offset: [-0.0002, -0.0175, 0.0852], radius: 0.0360}
    - {name: r_gripper_r_finger_2, frame: r_gripper_r_finger, offset: [0.0024, 0.0025, 0.0093], radius: 0.0305}
    - {name: r_gripper_r_finger_tip_0, frame: r_gripper_r_finger_tip, offset: [0.0003, 0.0045, -0.0248], radius: 0.0158}
    - {name: r_gripper_r_finger_tip_1, frame: r_gripper_r_finger_tip, offset: [-0.0, 0.0045, -0.0043], radius: 0.0134}
    - {name: r_upper_forearm_visual_0, frame: right_upper_forearm_visual, offset: [0.0, 0.0, 0.208], radius: 0.0900}
    - {name: r_upper_forearm_visual_1, frame: right_upper_forearm_visual, offset: [0.0, 0.0, 0.0441], radius: 0.0767}
    - {name: r_upper_forearm_visual_2, frame: right_upper_forearm_visual, offset: [0.0, 0.0, 0.1158], radius: 0.0677}
    - {name: r_upper_elbow_visual_0, frame: right_upper_elbow_visual, offset: [0.0, 0.0, 0.2093], radius: 0.0898}
    - {name: r_upper_elbow_visual_1, frame: right_upper_elbow_visual, offset: [0.0, 0.0, 0.0449], radius: 0.0772}
    - {name: r_upper_elbow_visual_2, frame: right_upper_elbow_visual, offset: [0.0, 0.0, 0.1174], radius: 0.0677}
    # --- task points (radius 0) ---
    # The cup, held by its wall: its centre 5 cm beyond the left fingertips (left_gripper
    # frame, along z). The cup axis is the gripper's x axis (up at home).
    - {name: cup, frame: left_gripper, offset: [0.0, 0.0, 0.05], radius: 0.0}
    # 10 cm below the cup centre on the cup axis: kept 10 cm below the target = cup upright.
    - {name: cup_axis, frame: left_gripper, offset: [-0.1, 0.0, 0.05], radius: 0.0}
    # The goal vertices of the bottle, on the cup axis: d = 10 cm and 20 cm above the cup centre.
    - {name: above_cup, frame: left_gripper, offset: [0.1, 0.0, 0.05], radius: 0.0}
    - {name: above_above_cup, frame: left_gripper, offset: [0.2, 0.0, 0.05], radius: 0.0}
    # The bottle in the right hand, along right_gripper z: its tip 12 cm beyond the
    # fingertips, its centre 10 cm behind the tip.
    - {name: bottle_tip, frame: right_gripper, offset: [0.0, 0.0, 0.12], radius: 0.0}
    - {name: bottle_centre, frame: right_gripper, offset: [0.0, 0.0, 0.02], radius: 0.0}

  # The cup's desired pose (PoseStamped, world frame); z up = cup upright. Initially the
  # home cup pose.
  targets:
    - {name: target, topic: target, position: [0.62, -0.03, -0.02], orientation: [0.0, 0.0, 0.0, 1.0]}

  goals:
    # The cup follows its target...
    - {name: cup, point: cup, target: target, offset: [0.0, 0.0, 0.0], weight: 1.0, k: 10.0}
    # ...and stays upright: cup_axis 10 cm below the target along the target's z axis.
    - {name: cup_up, point: cup_axis, target: target, offset: [0.0, 0.0, -0.1], weight: 0.1, k: 10.0}
    # Robot-robot goal edges: the bottle tip directly above the cup (phi*(tip) = 0)...
    - {name: bottle_tip, point: bottle_tip, attach: above_cup, weight: 2.0, k: 20.0}
    # ...and the bottle centre above that on the cup axis: bottle orthogonal to the cup
    # (phi*(centre) = d_c = 0).
    - {name: bottle_centre, point: bottle_centre, attach: above_above_cup, weight: 0.1, k: 10.0, desired: 0.0}

  link_edges: none
  # The two arms keep clear of each other: every collision sphere of one group against every
  # one of the other (the safety layer's robot-robot rows; the sim's sim/self_clearance).
  self_collision: [["l_*"], ["r_*"]]
  # Tip error: bottle tip to above_cup; orientation offset: bottle axis vs the cup axis.
  report: {tip_goal: bottle_tip, axis_goal: bottle_centre}
