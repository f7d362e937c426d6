# The LWR's welding table (issue #20): a static scene, loaded with `scene:=lwr_table`.
#
# Its top lies 4 cm below the pen tip at home (tip at (0.55, 0, 0.25), top at z = 0.21), under
# the weld target and every point lwr_s2_moving sends it to; the pen's last collision sphere
# ends 4.5 mm past the tip, so it clears the top by 3.55 cm at home. Poses in the world frame;
# `size` is a Marker's scale (a box's edges; a cylinder's diameter x = y and height z).
frame: world
obstacles:
  - {name: table_top, type: box, position: [0.55, 0.0, 0.19], size: [0.5, 0.8, 0.04]}
  - {name: leg_0, type: cylinder, position: [0.33, -0.37, 0.085], size: [0.04, 0.04, 0.17]}
  - {name: leg_1, type: cylinder, position: [0.33, 0.37, 0.085], size: [0.04, 0.04, 0.17]}
  - {name: leg_2, type: cylinder, position: [0.77, -0.37, 0.085], size: [0.04, 0.04, 0.17]}
  - {name: leg_3, type: cylinder, position: [0.77, 0.37, 0.085], size: [0.04, 0.04, 0.17]}
