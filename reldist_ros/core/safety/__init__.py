"""The safety layer: velocity-damper constraints on the step, solved as a small QP.

Obstacle edges in the cost (Eq. 18) trade clearance for the task: the step is a compromise
between goal and obstacle rows. Here clearance is never traded. Each near pair, a collision
sphere j and an obstacle sphere e (or two collision spheres of different arms) at surface
distance ``d < d_i``, becomes one inequality on the joint velocity dq (the velocity damper of
Faverjon and Tournassoud, as in Kanoun et al.)::

    d_dot = n^T (J_j dq - v_e) >= -xi (d - d_s)                                    (1)

with ``n`` the unit vector from the obstacle centre to the point, ``v_e`` the obstacle
velocity (0 if unknown) and ``J_j`` the point's position Jacobian: the distance may shrink
at most at the rate ``xi`` times its excess over the safety distance ``d_s``, so it never
goes below ``d_s`` (exactly so in continuous time). For a robot-robot pair (a, b) the row is
``n^T (J_a - J_b)`` with ``n`` from b to a, and no velocity term.

Two obstacles closing on one point from opposite sides (a pinch) cannot both be met by
motion along their normals, and to first order a motion across the gap changes neither
distance: the pinch rows add a row (1) on the hull of the pair (the segment between their
centres, swept by the spheres), whose normal points out of the gap.

The margins grow with the speed at which the obstacle approaches the point,
``s = max(0, n^T v_e)`` (the paper, after Eq. 18: "these distances may vary based on ...
their velocities"): ``d_s + tau s`` and ``d_i + tau s``. A slow hand gets the small margin,
a fast one an early reaction.

The QP (2) finds the dq closest to the task step in the metric of the task, subject to the
rows and the box of the joint velocity, acceleration, jerk and position limits of one period.

One concept per module:

* :mod:`~reldist_ros.core.safety.rows`: the rows (1) of obstacle and robot-robot pairs
  (DamperRows, SafetyParams), stacking, their tightening to the stopping distance, and the
  rows of a cloud that bind (those no other row implies on the QP's box);
* :mod:`~reldist_ros.core.safety.pinch`: the pinch rows;
* :mod:`~reldist_ros.core.safety.qp`: the QP (2), its slack and escape fallbacks, its metric;
* :mod:`~reldist_ros.core.safety.compiled_rows`, :mod:`~reldist_ros.core.safety.compiled_qp`:
  the numba twins of the above (and of core/limits.py's box);
* :mod:`~reldist_ros.core.safety.backend`: numpy or numba, chosen in one place;
* :mod:`~reldist_ros.core.safety.layer`: SafetyLayer, what the controller holds.
"""
