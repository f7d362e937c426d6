"""The PyBullet clearance of a bench run, every step.

The clearance of a core run is PyBullet's at every step, with an exact shortcut (see
:class:`ClearanceMeter`); for Baxter the arm <-> arm clearance (World.self_clearance) is
sampled every 10 ms as well (core mode only).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from reldist_ros.bench.robot import Robot
from reldist_ros.core.shapes import ShapeSet

FloatArray = npt.NDArray[np.float64]


CLEARANCE_CAP = 1.0  # [m] clearances above this are reported as this
SELF_EVERY = 5  # arm <-> arm clearance (robots with self_collision groups) every 5 steps (10 ms)
ENCLOSURE_SLACK = 0.01  # [m] allowance on the collision spheres' enclosure of the link geometry


def sphere_distances(
    points: FloatArray, point_radii: FloatArray, centres: FloatArray, radii: FloatArray
) -> FloatArray:
    """Surface distances (..., M, E) [m] of the robot's spheres to the obstacle spheres.

    ``points`` (..., M, 3) [m] the collision spheres' centres (any leading batch axes),
    ``point_radii`` (M,), ``centres`` (E, 3), ``radii`` (E,) [m]; < 0: overlap.
    """
    diff = points[..., :, None, :] - centres  # (..., M, E, 3)
    return np.sqrt(np.einsum("...mei,...mei->...me", diff, diff)) - point_radii[:, None] - radii


def shape_distances(points: FloatArray, point_radii: FloatArray, shapes: ShapeSet) -> FloatArray:
    """Surface distances (M, S) [m] of the robot's spheres to the shapes; < 0: overlap.

    ``points`` (M, 3), ``point_radii`` (M,) [m]; the exact signed distances of core/shapes.py.
    """
    sd, _ = shapes.signed_distances(points)
    return sd - point_radii[:, None]


class ClearanceMeter:
    """PyBullet clearance of one run, every step, exact where it matters and cheap elsewhere.

    The collision spheres enclose the geometry of the moving links (test_robots checks it), so
    the sphere-model distance minus ENCLOSURE_SLACK is a lower bound of the clearance of the
    moving links. A step whose bound exceeds both zero and the smallest clearance measured so
    far can neither lower the run's minimum nor be a collision; it gets the bound, or the
    clearance of the fixed links (base, torso: what no joint moves) if that is smaller, which
    is exact then. Every
    other step is measured by PyBullet on all links. So the minimum and the collision samples
    of a run are PyBullet's, capped at CLEARANCE_CAP. The fixed links' clearance depends on the
    obstacles only: it is cached per case step and shared by the runs of a case.
    """

    def __init__(self, robot: Robot, fixed_cache: dict[int, float], exact: bool = False) -> None:
        """A meter on ``robot``'s world; ``fixed_cache`` maps step -> fixed-link clearance [m].

        ``exact``: ask PyBullet at every step (the check of the shortcut).
        """
        self.robot = robot
        self.exact = exact
        self.fixed_cache = fixed_cache
        self.best = CLEARANCE_CAP
        self.radii = robot.model.radii[robot.collision]
        self.queries = 0

    def sample(
        self,
        k: int,
        q: FloatArray,
        positions: FloatArray,
        centres: FloatArray,
        radii: FloatArray,
        shapes: ShapeSet | None = None,
    ) -> float:
        """Clearance [m] at step ``k`` (the world's obstacles are the step's ``centres``, ``radii``).

        ``shapes``: the step's boxes and cylinders as well (the world holds them as PyBullet
        bodies: World.upsert_shape), bounded by their exact distances.
        """
        with_shapes = shapes is not None and len(shapes) > 0
        if not len(radii) and not with_shapes:
            return CLEARANCE_CAP
        world = self.robot.world
        p = positions[self.robot.collision]
        bound = float(sphere_distances(p, self.radii, centres, radii).min()) if len(radii) else np.inf
        if shapes is not None and with_shapes:
            bound = min(bound, float(shape_distances(p, self.radii, shapes).min()))
        bound -= ENCLOSURE_SLACK
        if bound > max(self.best, 0.0) and not self.exact:
            fixed = self.fixed_cache.get(k)
            if fixed is None:
                fixed = world.clearance(max_distance=CLEARANCE_CAP, links=self.robot.fixed_links)
                self.fixed_cache[k] = fixed
            value = min(bound, fixed, CLEARANCE_CAP)
        else:
            world.reset(q)
            value = world.clearance(max_distance=CLEARANCE_CAP)
            self.queries += 1
        self.best = min(self.best, value)
        return value
