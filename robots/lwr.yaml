# KUKA LWR 4+ with a laser pen: the mock-up welding task of the paper (Sec. IV-A, Fig. 5).
#
# The pen tip (pen_tip) reaches the weld target; a second, virtual point on the pen axis
# (pen_back, 10 cm behind the tip) is pulled to a virtual target 10 cm above the weld target
# along the target's z axis, so that the pen stays orthogonal to the surface. The weights
# follow w_tip > w_obstacle >> w_virtual (Sec. IV-A): when an obstacle is close, the pen's
# orientation gives way first, then the tip.
#
# Units: metres, radians, seconds. Frames: every position is in the world frame, which is
# the robot base frame (the base is mounted at the world origin, z up).
robot:
  name: lwr
  # Our own simplified URDF (primitive geometry, published kinematics): see its header.
  urdf: package://reldist_ros/urdf/lwr.urdf

  # Controlled joints, in the order of every command, state and Jacobian column.
  joints: [lwr_joint_1, lwr_joint_2, lwr_joint_3, lwr_joint_4, lwr_joint_5, lwr_joint_6, lwr_joint_7]
  locked_joints: {}  # the LWR has no other movable joint

  # Home [rad]: elbow up in the x-z plane, the pen pointing straight down with its tip at
  # (0.550, 0.000, 0.250) m, 25 cm above a table in front of the robot. Smallest singular
  # value of the 6-D tip Jacobian here: 0.21 (well away from singularities).
  home: [0.0, 0.5313, 0.0, -1.5116, 0.0, 1.0987, 0.0]

  # Acceleration [rad/s^2] and jerk [rad/s^3] limits, in the layout of a MoveIt / ros2_control
  # joint_limits.yaml (a user's own file overrides them: parameter joint_limits_file). KUKA
  # publishes no joint acceleration or jerk limits for the LWR 4+ (FRI faults on commands its
  # drives cannot follow), so these are our own conservative choice, at most 20 rad/s^2 as
  # issue #17 asks: 15 on the big axes A1-A4, 20 on the wrist; each reaches its full
  # acceleration in 2 ms (Franka publishes 7500 rad/s^3 with 15 rad/s^2 for its big
  # axes: the same order). Velocity limits are the URDF's. Chosen by measurement: at 1/5 of
  # these (10 ms to full acceleration) the gain-20 loop overshoots and settles slowly.
  joint_limits:
    lwr_joint_1: {has_acceleration_limits: true, max_acceleration: 15.0, has_jerk_limits: true, max_jerk: 7500.0}
    lwr_joint_2: {has_acceleration_limits: true, max_acceleration: 15.0, has_jerk_limits: true, max_jerk: 7500.0}
    lwr_joint_3: {has_acceleration_limits: true, max_acceleration: 15.0, has_jerk_limits: true, max_jerk: 7500.0}
    lwr_joint_4: {has_acceleration_limits: true, max_acceleration: 15.0, has_jerk_limits: true, max_jerk: 7500.0}
    lwr_joint_5: {has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}
    lwr_joint_6: {has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}
    lwr_joint_7: {has_acceleration_limits: true, max_acceleration: 20.0, has_jerk_limits: true, max_jerk: 10000.0}

  # Virtual points p_j (Sec. II). radius > 0: a collision sphere. The paper models the LWR
  # links with spheres of radius 7 cm. They sit on the link axes, spaced so that their union
  # encloses the URDF collision geometry (cylinders of radius 6 cm): a 7 cm sphere covers a
  # 6 cm cylinder over +-3.6 cm along the axis, so the centres are at most 7.2 cm apart, and
  # every 2-dof joint (A2, A4, A6) has a sphere at its centre, which covers both links
  # whatever the joint angle. test/core/test_robots.py checks the enclosure against PyBullet.
  # offset [m] is in the frame; the link frames sit on the joint axes (see urdf/lwr.urdf).
  points:
    # Base (fixed) and link 1: world z 0.035 ... 0.3105 (A2), 6.9 cm apart.
    - {name: base_0, frame: lwr_link_0, offset: [0.0, 0.0, 0.035], radius: 0.07}
    - {name: base_1, frame: lwr_link_0, offset: [0.0, 0.0, 0.104], radius: 0.07}
    - {name: link1_0, frame: lwr_link_1, offset: [0.0, 0.0, 0.063], radius: 0.07}
    - {name: link1_1, frame: lwr_link_1, offset: [0.0, 0.0, 0.132], radius: 0.07}
    # Upper arm, A2 (shoulder) to A4 (elbow), 0.4 m: 7 spheres 6.67 cm apart.
    - {name: shoulder, frame: lwr_link_2, offset: [0.0, 0.0, 0.0], radius: 0.07}
    - {name: link2_0, frame: lwr_link_2, offset: [0.0, 0.0, 0.0667], radius: 0.07}
    - {name: link2_1, frame: lwr_link_2, offset: [0.0, 0.0, 0.1333], radius: 0.07}
    - {name: link3_0, frame: lwr_link_3, offset: [0.0, 0.0, 0.0], radius: 0.07}
    - {name: link3_1, frame: lwr_link_3, offset: [0.0, 0.0, 0.0667], radius: 0.07}
    - {name: link3_2, frame: lwr_link_3, offset: [0.0, 0.0, 0.1333], radius: 0.07}
    - {name: elbow, frame: lwr_link_3, offset: [0.0, 0.0, 0.2], radius: 0.07}
    # Forearm, A4 (elbow) to A6 (wrist), 0.39 m: 6.5 cm apart.
    - {name: link4_0, frame: lwr_link_4, offset: [0.0, 0.0, 0.065], radius: 0.07}
    - {name: link4_1, frame: lwr_link_4, offset: [0.0, 0.0, 0.13], radius: 0.07}
    - {name: link5_0, frame: lwr_link_5, offset: [0.0, 0.0, 0.0], radius: 0.07}
    - {name: link5_1, frame: lwr_link_5, offset: [0.0, 0.0, 0.065], radius: 0.07}
    - {name: link5_2, frame: lwr_link_5, offset: [0.0, 0.0, 0.13], radius: 0.07}
    - {name: wrist, frame: lwr_link_5, offset: [0.0, 0.0, 0.195], radius: 0.07}
    # Flange (7.8 cm beyond A6): covers the wrist, the flange disc and the pen's first 6.8 cm.
    - {name: flange, frame: lwr_link_7, offset: [0.0, 0.0, 0.0], radius: 0.07}
    # The pen (radius 1.5 cm) from 6.8 cm to its tip at 15 cm: two 3 cm spheres.
    - {name: pen_0, frame: lwr_pen, offset: [0.0, 0.0, 0.094], radius: 0.03}
    - {name: pen_1, frame: lwr_pen, offset: [0.0, 0.0, 0.1245], radius: 0.03}
    # Task points (radius 0: not collision spheres).
    - {name: pen_tip, frame: lwr_pen_tip, offset: [0.0, 0.0, 0.0], radius: 0.0}
    # 10 cm behind the tip on the pen axis (the pen axis is the flange z axis).
    - {name: pen_back, frame: lwr_pen_tip, offset: [0.0, 0.0, -0.10], radius: 0.0}

  # Targets arrive as geometry_msgs/PoseStamped on `topic` (world frame). The target's z
  # axis is the desired pen direction, from the pen back to the tip: (1, 0, 0, 0) (x, y, z, w),
  # a half turn about x, points it down. The initial pose is where the home tip is.
  targets:
    - {name: target, topic: target, position: [0.55, 0.0, 0.25], orientation: [1.0, 0.0, 0.0, 0.0]}

  # Goal edges (Eq. 5-6): psi = 1 - exp(-k d), phi = weight * psi, phi* = desired (0 = reach).
  goals:
    # The laser tip on the weld point: the main task.
    - {name: tip, point: pen_tip, target: target, offset: [0.0, 0.0, 0.0], weight: 1.0, k: 10.0}
    # The virtual end-effector: pen_back to 10 cm above the tip along the target axis
    # (offset in the target frame; its z points down, so -z is up). Low weight: the
    # orientation is sacrificed first when an obstacle comes close.
    - {name: pen_axis, point: pen_back, target: target, offset: [0.0, 0.0, -0.10], weight: 0.1, k: 10.0}

  # Reaching and avoiding only: no pose re-targeting edges (phi_link* = phi_link = 0, Sec. IV-A).
  link_edges: none

  # The tip error is measured on `tip`; the orientation offset is the angle between the pen
  # axis (pen_back -> pen_tip) and the target axis.
  report: {tip_goal: tip, axis_goal: pen_axis}
