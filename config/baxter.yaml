# ROS 2 parameters of the Baxter cell (the liquid pouring task, Sec. IV-B).
# See config/lwr.yaml for how this file is used; the robot is described in robots/baxter.yaml.
/**/reldist_controller:
  ros__parameters:
    robot: baxter
    # Two arms that must move together when one is pushed: a stiffer loop than the LWR's.
    # (Replays of baxter_s1/s2/s3: 2.9 / 3.4 / 3.2 mm mean bottle-tip error at gain 40 without
    # lookahead, against 3.8 / 4.9 / 3.8 mm at the LWR's gain 20 with 0.1 s of lookahead.)
    gain: 40.0
    obstacle_lookahead: 0.0  # [s] the velocity feedforward alone: marker velocities are noisy

/**/reldist_sim:
  ros__parameters:
    robot: baxter
    # Baxter's joint controllers compensate gravity (its s1 motors alone cannot hold a
    # stretched arm): the sim cancels gravity on the arm links, the servos carry the rest.
    gravity_compensation: true
