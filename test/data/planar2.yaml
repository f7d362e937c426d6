# Test robot: planar 2R arm (test/data/planar2.urdf); the URDF path is filled in by the tests.
robot:
  name: planar2
  urdf: planar2.urdf
  joints: [j1, j2]
  home: [0.0, 0.5]
  joint_limits:  # (a test robot: round numbers)
    j1: {max_acceleration: 10.0, max_jerk: 5000.0}
    j2: {max_acceleration: 10.0, max_jerk: 5000.0}
  points:
    - {name: elbow, frame: link2, offset: [0.0, 0.0, 0.0], radius: 0.1}
    - {name: mid, frame: link2, offset: [0.25, 0.0, 0.0], radius: 0.05}
    - {name: tip, frame: link2, offset: [0.5, 0.0, 0.0], radius: 0.0}
  targets:
    - {name: target, topic: target, position: [1.2, 0.3, 0.0]}
  goals:
    - {name: tip, point: tip, target: target, weight: 2.0, k: 4.0}
    - {name: fold, point: elbow, attach: tip, weight: 0.5, k: 3.0, desired: 0.1}
  link_edges: [[elbow, tip]]
  report: {tip_goal: tip}
