"""The bench robot: a model, its home state, a PyBullet probe world, the generators' point sets.

The case generators (:mod:`reldist_ros.bench.cases`) aim at its movable collision points.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import numpy.typing as npt

from reldist_ros.analysis.quiet import quiet_stdout
from reldist_ros.bench.errors import GeneratorError
from reldist_ros.core.config import RobotSpec, load_robot, quaternion_matrix
from reldist_ros.core.robot import RobotModel
from reldist_ros.sim.world import World

FloatArray = npt.NDArray[np.float64]

MIN_MOBILITY = 0.25  # [m/rad] largest singular value of a pushed point's position Jacobian
FIXED_CLEARANCE = 0.02  # [m] paths keep this far from the fixed geometry


class Robot:
    """One robot's model, home state, PyBullet world and the point sets the generators use."""

    def __init__(self, name: str) -> None:
        """Load ``config/<name>.yaml``, build the model and a PyBullet world (closed by close())."""
        self.name = name
        self.spec: RobotSpec = load_robot(name)
        self.model = RobotModel(self.spec)
        self.home = self.model.home.copy()
        self.state = self.model.compute(self.home)
        with quiet_stdout():  # PyBullet's C code prints URDF warnings on fd 1 (would spoil --json)
            self.world = World.from_spec(self.spec)
        self.collision = np.nonzero(self.model.radii > 0)[0]  # (Mc,) point indices
        self.target = self.spec.targets[0]
        self.rotation = quaternion_matrix(self.target.orientation)
        tip_goal = next(g for g in self.spec.goals if g.name == self.spec.report.tip_goal)
        self.tip_goal = tip_goal
        self.tip_point = self.model.point_index(tip_goal.point)
        # Baxter: the link groups whose mutual (arm <-> arm) clearance is measured too.
        self.self_groups = self.world.self_collision_groups(self.spec) if self.spec.self_collision else ()
        self.fixed_links = [self.world.base_link] + [
            n for n in self.world.link_names if n not in self.world.moving_links
        ]
        p = self.state.positions
        task = [i for i in range(self.model.num_points) if self.model.radii[i] == 0]
        mobility = {
            int(i): float(np.linalg.svd(self.state.jacobians[i], compute_uv=False)[0]) for i in self.collision
        }
        self.movable = [
            int(i)
            for i in self.collision
            if mobility[int(i)] >= MIN_MOBILITY and min(np.linalg.norm(p[i] - p[j]) for j in task) > 0.1
        ]
        if not self.movable:
            raise GeneratorError(f"{name}: no collision point with mobility >= {MIN_MOBILITY} m/rad")
        # The tool: the collision point nearest the tip among those its own joints move.
        moved_by = np.abs(self.state.jacobians).sum(axis=1) > 0  # (M, nv)
        same = [int(i) for i in self.collision if not np.any(moved_by[i] & ~moved_by[self.tip_point])]
        self.tool = min(same, key=lambda i: float(np.linalg.norm(p[i] - p[self.tip_point])))

    def close(self) -> None:
        """Release the PyBullet world."""
        self.world.close()

    def axis(self, i: int) -> FloatArray:
        """Unit direction of the link at collision point ``i``.

        From its neighbours on the chain (the points before and after it, within 15 cm), as the
        hand-made robot files order them; else (a fitted file's spheres in any order) the
        principal direction of the collision points on its own link, or the direction to the
        nearest collision point of another link.
        """
        p = self.state.positions
        order = [int(j) for j in self.collision]
        k = order.index(int(i))
        near = [order[j] for j in (k - 1, k + 1) if 0 <= j < len(order)]
        near = [j for j in near if np.linalg.norm(p[j] - p[i]) < 0.15]
        if near:
            a = p[near[-1]] - p[near[0]] if len(near) == 2 else p[near[0]] - p[i]
            return a / np.linalg.norm(a)
        frames = [pt.frame for pt in self.spec.points]
        same = [j for j in order if frames[j] == frames[i]]
        if len(same) >= 2:
            centred = p[same] - p[same].mean(axis=0)
            a = np.linalg.svd(centred)[2][0]
            if np.linalg.norm(centred @ a) > 1e-3:
                return a / np.linalg.norm(a)
        others = [j for j in order if frames[j] != frames[i]]
        if not others:
            raise GeneratorError(
                f"{self.name}: point {self.model.point_names[i]} has no neighbour on its link"
            )
        j = min(others, key=lambda j: float(np.linalg.norm(p[j] - p[i])))
        a = p[j] - p[i]
        return a / np.linalg.norm(a)

    def probe(self, centre: npt.ArrayLike, radius: float, links: Sequence[str] | None = None) -> float:
        """PyBullet clearance [m] of a sphere at ``centre`` against the arm at home (``links``: a subset)."""
        w = self.world
        w.clear_obstacles()
        w.reset(self.home)
        w.upsert_obstacle(("probe", 0), np.asarray(centre, dtype=float), radius)
        d = w.clearance(max_distance=2.0, links=links)
        w.clear_obstacles()
        return d

    def path_clear(self, points: Iterable[FloatArray], radius: float) -> bool:
        """Whether a sphere along ``points`` keeps FIXED_CLEARANCE from the fixed geometry."""
        return all(self.probe(c, radius, self.fixed_links) > FIXED_CLEARANCE for c in points)

    def contact(self, start: FloatArray, end: FloatArray, radius: float, depth: float) -> FloatArray:
        """The point on start -> end where the sphere overlaps the arm at home by ``depth`` [m]."""
        if self.probe(end, radius) > -depth:
            raise GeneratorError(f"{self.name}: the path end overlaps the arm by less than {depth} m")
        lo, hi = 0.0, 1.0  # clearance > -depth at lo, <= -depth at hi
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if self.probe(start + mid * (end - start), radius) > -depth:
                lo = mid
            else:
                hi = mid
        return start + hi * (end - start)
