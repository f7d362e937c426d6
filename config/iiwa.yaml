# KUKA LBR iiwa 14 from pybullet_data: proves that a robot is configuration only.
# Same task as the LWR (a laser pen on the flange, its tip on a weld target, a second point
# along the pen kept above the tip so that the pen stays orthogonal to the surface).
robot:
  name: iiwa
  urdf: pybullet_data://kuka_iiwa/model.urdf
  joints: [lbr_iiwa_joint_1, lbr_iiwa_joint_2, lbr_iiwa_joint_3, lbr_iiwa_joint_4,
           lbr_iiwa_joint_5, lbr_iiwa_joint_6, lbr_iiwa_joint_7]
  home: [0.0, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0]
  points:
    - {name: link2, frame: lbr_iiwa_link_2, offset: [0.0, 0.0, 0.0], radius: 0.09}
    - {name: link3, frame: lbr_iiwa_link_3, offset: [0.0, 0.0, 0.1], radius: 0.09}
    - {name: link4, frame: lbr_iiwa_link_4, offset: [0.0, 0.0, 0.0], radius: 0.09}
    - {name: link5, frame: lbr_iiwa_link_5, offset: [0.0, 0.0, 0.1], radius: 0.09}
    - {name: link6, frame: lbr_iiwa_link_6, offset: [0.0, 0.0, 0.0], radius: 0.08}
    - {name: pen_back, frame: lbr_iiwa_link_7, offset: [0.0, 0.0, 0.05], radius: 0.0}
    - {name: pen_tip, frame: lbr_iiwa_link_7, offset: [0.0, 0.0, 0.15], radius: 0.0}
  targets:
    - {name: target, topic: target, position: [0.55, 0.0, 0.35], orientation: [1.0, 0.0, 0.0, 0.0]}
  goals:
    - {name: tip, point: pen_tip, target: target, offset: [0.0, 0.0, 0.0], weight: 1.0, k: 10.0}
    - {name: pen_axis, point: pen_back, target: target, offset: [0.0, 0.0, -0.1], weight: 0.1, k: 10.0}
  link_edges: none
  report: {tip_goal: tip, axis_goal: pen_axis}
controller: {}
sim: {}
