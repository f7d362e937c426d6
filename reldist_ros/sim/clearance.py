"""Clearance queries of a world: robot <-> obstacle spheres, and between groups of robot links.

:class:`ClearanceQueries` asks PyBullet's ``getClosestPoints`` in the query world (the
kinematic robot copy and the :class:`~reldist_ros.sim.spheres.ObstacleSpheres`), posed as the
physics robot is now by the world's ``pose`` callback before each query. Axis-aligned bounding
boxes filter first: only obstacles (or link pairs) whose bound comes within the distance asked
(or the best found so far) are asked of PyBullet, nearest bound first. No rclpy here.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.core.config import RobotSpec
from reldist_ros.sim.joints import JointTable
from reldist_ros.sim.spheres import ObstacleSpheres

FloatArray = npt.NDArray[np.float64]


class ClearanceQueries:
    """Signed distances [m] in the query world ``client`` (robot copy ``robot``, ``spheres``).

    ``links`` arguments are PyBullet link indices (None: every link); ``pose()`` poses the
    robot copy before a query that needs it (once per physics step).
    """

    def __init__(
        self,
        client: Any,
        robot: int,
        spheres: ObstacleSpheres,
        table: JointTable,
        pose: Callable[[], None],
    ) -> None:
        self._q = client
        self._robot = robot
        self._spheres = spheres
        self._table = table
        self._pose = pose
        self._robot_links = list(range(-1, len(table.link_names)))

    # --- robot <-> obstacles -----------------------------------------------------------------
    def obstacle_distances(self, max_distance: float, links: list[int] | None) -> dict[Hashable, float]:
        """Signed distance [m] from the robot to each obstacle, capped at ``max_distance``."""
        spheres = self._spheres
        near = self._near(max_distance, links)
        out = dict.fromkeys(spheres.keys, float(max_distance))
        for slot in near.tolist():
            out[spheres.keys[slot]] = self._distance(int(spheres.bodies[slot]), max_distance, links)
        return out

    def clearance(self, max_distance: float, links: list[int] | None) -> float:
        """Minimum signed distance [m] robot <-> obstacles, capped at ``max_distance``."""
        d = float(max_distance)
        slots, bound = self._candidates(max_distance, links)
        # Nearest bound first; once a bound is beyond the best distance so far, so are the rest.
        for i in np.argsort(bound, kind="stable").tolist():
            if bound[i] > d:
                break
            self._spheres.sync(slots[i : i + 1])
            d = min(d, self._distance(int(self._spheres.bodies[slots[i]]), max_distance, links))
        return d

    def clearance_brute_force(self, max_distance: float, links: list[int] | None) -> float:
        """:meth:`clearance` without the bounding-box prefilter: every obstacle is queried (a check)."""
        self._spheres.sync(np.arange(len(self._spheres)))
        self._pose()
        d = float(max_distance)
        for body in self._spheres.bodies.tolist():
            d = min(d, self._distance(int(body), max_distance, links))
        return d

    def _near(self, max_distance: float, links: list[int] | None) -> npt.NDArray[np.int_]:
        """Slots of the obstacles that may lie within ``max_distance`` of the robot (synced)."""
        near, _ = self._candidates(max_distance, links)
        self._spheres.sync(near)
        return near

    def _candidates(
        self, max_distance: float, links: list[int] | None
    ) -> tuple[npt.NDArray[np.int_], FloatArray]:
        """Slots of the obstacles that may lie within ``max_distance`` of the robot (not synced).

        With a lower bound [m] of the distance of each.
        """
        spheres = self._spheres
        if len(spheres.keys) == 0:
            return np.zeros(0, dtype=int), np.zeros(0)
        self._pose()
        q, robot = self._q, self._robot
        boxes = [q.getAABB(robot, i) for i in (self._robot_links if links is None else links)]
        box = np.asarray(boxes, dtype=float)  # (L, 2, 3)
        lo, hi = box[:, 0, :], box[:, 1, :]
        # The AABBs hold the geometry (PyBullet pads them by the collision margin); keep a
        # millimetre of slack against rounding so that the filter never drops a true minimum.
        limit = float(max_distance) + 1e-3
        # First against the box around all links (never farther than any link's box; 1 nm of
        # slack for rounding), then the obstacles left against each link's box.
        c = spheres.centres
        gap = np.maximum(np.maximum(lo.min(axis=0) - c, c - hi.max(axis=0)), 0.0)  # (N, 3)
        maybe = np.flatnonzero(np.sqrt(np.einsum("nk,nk->n", gap, gap)) - spheres.radii <= limit + 1e-9)
        c = c[None, maybe, :]  # (1, n, 3)
        gap3 = np.maximum(np.maximum(lo[:, None, :] - c, c - hi[:, None, :]), 0.0)  # (L, n, 3)
        box_gap = np.sqrt(np.einsum("lnk,lnk->ln", gap3, gap3)).min(axis=0)  # (n,)
        surface = box_gap - spheres.radii[maybe]
        inside = surface <= limit
        # A sphere that reaches into a box may penetrate the link by more than its radius:
        # no lower bound then (-inf), so that the nearest-bound-first search never stops early.
        bound = np.where(box_gap[inside] > 0.0, surface[inside] - 1e-3, -np.inf)
        return maybe[inside], bound

    def nearest_link(
        self, key: Hashable, max_distance: float, links: list[int] | None
    ) -> tuple[float, int | None]:
        """(signed distance [m] robot <-> obstacle ``key``, the link index nearest it; None: none within)."""
        slot = self._spheres.keys.index(key)
        self._spheres.sync(np.array([slot]))
        self._pose()
        points = self._closest(int(self._spheres.bodies[slot]), max_distance, links)
        if not points:
            return float(max_distance), None
        nearest = min(points, key=lambda pt: pt[8])
        return float(min(nearest[8], max_distance)), int(nearest[3])

    def _distance(self, body: int, max_distance: float, links: list[int] | None) -> float:
        """PyBullet's distance robot <-> ``body`` in the query world (posed)."""
        points = self._closest(body, max_distance, links)
        if not points:
            return float(max_distance)
        return float(min(min(pt[8] for pt in points), max_distance))

    def _closest(self, body: int, max_distance: float, links: list[int] | None) -> list[Any]:
        """PyBullet's closest points robot <-> ``body`` within ``max_distance`` (posed)."""
        if links is None:
            points = self._q.getClosestPoints(bodyA=self._robot, bodyB=body, distance=float(max_distance))
        else:
            points = [
                pt
                for i in links
                for pt in self._q.getClosestPoints(
                    bodyA=self._robot, bodyB=body, distance=float(max_distance), linkIndexA=i
                )
            ]
        return list(points)

    # --- robot <-> robot ---------------------------------------------------------------------
    def self_clearance(self, groups: Sequence[Sequence[str]], max_distance: float) -> float:
        """Minimum signed distance [m] between links of different ``groups`` (< 0: penetration).

        Link pairs are asked of PyBullet nearest axis-aligned bound first, and no more once a
        bound passes the best distance so far.
        """
        pairs, bound = self._self_pairs(groups)
        d = float(max_distance)
        for k in np.argsort(bound, kind="stable").tolist():
            if bound[k] > d:
                break
            a, b = pairs[k]
            d = min(d, self._link_distance(a, b, d))
        return d

    def self_clearance_brute_force(self, groups: Sequence[Sequence[str]], max_distance: float) -> float:
        """:meth:`self_clearance` asking PyBullet for every link pair (a check)."""
        pairs, _ = self._self_pairs(groups)
        d = float(max_distance)
        for a, b in pairs:
            d = min(d, self._link_distance(a, b, float(max_distance)))
        return d

    def self_collision_groups(self, spec: RobotSpec) -> tuple[tuple[str, ...], ...]:
        """The link names of each of ``spec.self_collision``'s point groups.

        A group's links are those that carry its points' frames and every link below them in
        the URDF tree (hands, grippers, fingers), leaving out the links of another group.
        """
        table = self._table
        children: dict[int, list[int]] = {}
        for i in range(len(table.link_names)):
            children.setdefault(table.parents[i], []).append(i)
        frames = {p.name: p.frame for p in spec.points}
        out: list[set[int]] = []
        for group in spec.self_collision:
            todo = [table.link(frames[n]) for n in group]
            links: set[int] = set()
            while todo:
                i = todo.pop()
                if i not in links:
                    links.add(i)
                    todo += children.get(i, [])
            out.append(links)
        shared = set.intersection(*out) if out else set()
        names = []
        for links in out:
            kept = sorted(i for i in links - shared if i >= 0 and self._has_collision(i))
            names.append(tuple(table.link_names[i] for i in kept))
        return tuple(names)

    def _has_collision(self, link: int) -> bool:
        return bool(self._q.getCollisionShapeData(self._robot, link))

    def _self_pairs(self, groups: Sequence[Sequence[str]]) -> tuple[list[tuple[int, int]], FloatArray]:
        """The link pairs of different groups and a lower bound [m] of each distance (AABBs)."""
        self._pose()
        idx = [[self._table.link(n) for n in g] for g in groups]
        pairs = [
            (a, b) for g, first in enumerate(idx) for second in idx[g + 1 :] for a in first for b in second
        ]
        if not pairs:
            return pairs, np.zeros(0)
        links = sorted({i for pair in pairs for i in pair})
        box = {i: np.asarray(self._q.getAABB(self._robot, i), dtype=float) for i in links}
        lo_a = np.array([box[a][0] for a, _ in pairs])
        hi_a = np.array([box[a][1] for a, _ in pairs])
        lo_b = np.array([box[b][0] for _, b in pairs])
        hi_b = np.array([box[b][1] for _, b in pairs])
        gap3 = np.maximum(np.maximum(lo_a - hi_b, lo_b - hi_a), 0.0)  # (P, 3)
        gap = np.sqrt(np.einsum("pk,pk->p", gap3, gap3))
        # A millimetre of slack against rounding (the boxes hold the padded geometry); boxes
        # that overlap bound nothing (the links may penetrate by any depth).
        return pairs, np.where(gap > 0.0, gap - 1e-3, -np.inf)

    def _link_distance(self, a: int, b: int, max_distance: float) -> float:
        """PyBullet's distance between links ``a`` and ``b`` of the robot (query world, posed)."""
        robot = self._robot
        points = self._q.getClosestPoints(
            bodyA=robot, bodyB=robot, distance=float(max_distance), linkIndexA=a, linkIndexB=b
        )
        if not points:
            return float(max_distance)
        return float(min(min(pt[8] for pt in points), max_distance))
