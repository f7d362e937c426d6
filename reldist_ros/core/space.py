"""The relative distance space: vertices, edges, Phi, Phi* and the Jacobian (Sec. II-III).

:class:`RelativeDistanceSpace` holds the vertices (robot points of a
:class:`~reldist_ros.core.robot.RobotModel`, goal vertices, obstacle vertices) and the edge
kinds between them, and evaluates, for one :class:`~reldist_ros.core.robot.PointState`,

    Phi = [phi_link, phi_goal, phi_obs],   Phi* = [phi*_link, phi*_goal, phi*_obs]   (Eq. 7)

with the stacked Jacobian dPhi/dq (Eq. 9). The incremental planning structure (Eq. 14-18)
is :class:`~reldist_ros.core.obstacles.ObstacleSet`: obstacle vertices are added, moved and
removed at any step in O(1) (swap-remove in preallocated buffers); adding one appends its row
of w_safe entries to Phi* and leaves the existing plan untouched. No replanning happens anywhere.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from reldist_ros.core import kernels
from reldist_ros.core.config import GoalSpec
from reldist_ros.core.edges import (
    KIND_GOAL,
    KIND_LINK,
    KIND_OBSTACLE,
    EdgeBlock,
    EdgeKind,
    GoalEdges,
    LinkEdges,
    ObstacleEdges,
    empty_block,
    merge_obstacle_blocks,
    shape_edges,
)
from reldist_ros.core.exceptions import ConfigError, InvalidInput
from reldist_ros.core.obstacles import MAX_OBSTACLE_RADIUS, Obstacle, ObstacleSet
from reldist_ros.core.params import CORE
from reldist_ros.core.robot import PointState, RobotModel
from reldist_ros.core.shapes import ShapePairs, ShapeSet

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]


def validate_obstacle_params(k: float, influence: float, lookahead: float, w_safe: float) -> None:
    """Raise ConfigError naming the first obstacle parameter out of range."""
    if not (k > 0 and np.isfinite(k)):
        raise ConfigError(f"obstacle k must be > 0, got {k}")
    if not influence > 0:  # inf = every obstacle edge always active
        raise ConfigError(f"obstacle influence distance must be > 0, got {influence}")
    if not (lookahead >= 0 and np.isfinite(lookahead)):
        raise ConfigError(f"obstacle lookahead must be >= 0, got {lookahead}")
    if not (w_safe > 0 and np.isfinite(w_safe)):
        raise ConfigError(f"w_safe must be > 0, got {w_safe}")


@kernels.quick_init
@dataclass(frozen=True)
class SpaceEvaluation:
    """Phi, Phi* and J of all active edges at one configuration, with per-kind slices."""

    phi: FloatArray  # (X,)
    phi_star: FloatArray  # (X,)
    jacobian: FloatArray  # (X, nv); without obstacle rows (evaluate's obstacle_rows) the link and goal rows
    blocks: tuple[EdgeBlock, ...]  # link, goal, obstacle: see the properties of the same names
    obstacle_points: IntArray  # (Mc,) robot point index of each row group of the obstacle block
    goal_distances: FloatArray  # (G,) [m], one per goal edge, in config order
    phi_dot: FloatArray | None = None  # (X,) dPhi/dt from moving targets and obstacles, if any
    obstacle_centres: FloatArray | None = None  # (E, 3) [m] the obstacle vertices evaluated
    goal_vertices: FloatArray | None = None  # (G, 3) [m] the world goal vertices evaluated
    goal_velocities: FloatArray | None = None  # (G, 3) [m/s] of the world goal vertices, if any moves
    # The (collision point, shape) pairs evaluated (core/shapes.py), None without shapes: the
    # obstacle block is then compact and its slots E + s are shape s of these pairs.
    shape_pairs: ShapePairs | None = None
    static_rows: int = 0  # obstacle edges of a static scene's shapes (always there: no obstacle came)

    @property
    def link(self) -> EdgeBlock:
        """The link edges' block (Eq. 4, 11)."""
        return self.blocks[0]

    @property
    def goal(self) -> EdgeBlock:
        """The goal edges' block (Eq. 5, 6, 12, 13), one row per goal in config order."""
        return self.blocks[1]

    @property
    def obstacle(self) -> EdgeBlock:
        """The obstacle edges' block (Eq. 16-18): dense (point x obstacle) or compact (``pairs``)."""
        return self.blocks[2]

    @property
    def error(self) -> FloatArray:
        """Phi* - Phi (X,)."""
        return self.phi_star - self.phi

    @property
    def cost(self) -> float:
        """c_D = ||Phi* - Phi|| (Sec. II).

        Without the sphere obstacles' edges where the evaluation left their values out
        (``evaluate(obstacle_rows=False)``).
        """
        return float(np.linalg.norm(self.phi_star - self.phi))

    def count(self, kind: EdgeKind | str) -> int:
        """Number of active edges of ``kind``."""
        return sum(b.active_count for b in self.blocks if b.kind == kind)

    @property
    def size(self) -> int:
        """Number of active edges of every kind (the controlled part of X)."""
        return sum(b.active_count for b in self.blocks)

    def obstacle_pairs(self) -> tuple[IntArray, IntArray, IntArray]:
        """(row, robot point, obstacle slot) of each active obstacle edge (E + s: shape s)."""
        obs = self.obstacle
        if obs.pairs is not None:  # compact layout: every row is an active pair
            jj, ee = obs.pairs
            return np.arange(jj.shape[0]), self.obstacle_points[jj], ee
        if obs.size == 0 or obs.active is None:
            none = np.zeros(0, dtype=np.intp)
            return none, none, none
        n_obs = obs.size // max(1, self.obstacle_points.shape[0])
        rows = np.nonzero(obs.active)[0]
        return rows, self.obstacle_points[rows // n_obs], rows % n_obs

    @property
    def min_obstacle_distance(self) -> float:
        """Smallest surface distance [m] over obstacle edges (inf if none).

        With the lookahead: a moving obstacle's edge takes the nearer of its present and its
        predicted position, so this is below the present clearance while obstacles approach
        (see :meth:`RelativeDistanceSpace.clearance` for the present one).
        """
        d = self.obstacle.distance
        return float(d.min()) if d.size else float("inf")


class RelativeDistanceSpace:
    """Vertices and edges of one robot's task; evaluates Phi, Phi* and J (Eq. 7, 9)."""

    def __init__(
        self,
        model: RobotModel,
        goals: tuple[GoalSpec, ...] | None = None,
        link_pairs: tuple[tuple[str, str], ...] | None = None,
        link_weight: float = 1.0,
        obstacle_k: float = CORE.number("obstacle_k"),
        obstacle_influence: float = CORE.number("obstacle_influence"),
        obstacle_lookahead: float = CORE.number("obstacle_lookahead"),
        w_safe: float = CORE.number("w_safe"),
        obstacle_distance: str = "surface",
    ) -> None:
        """Build the edges of ``model``; goals and link pairs default to the robot spec's.

        ``obstacle_distance``: ``"surface"`` (psi on the spheres' surface distance) or
        ``"centre"`` (psi on the centre distance, the paper as written).
        """
        self.model = model
        spec = model.spec
        goals = spec.goals if goals is None else goals
        link_pairs = spec.link_edges if link_pairs is None else link_pairs
        self.goal_specs = goals
        self.goal_names = tuple(g.name for g in goals)
        self.goals = GoalEdges(
            point=np.array([model.point_index(g.point) for g in goals], dtype=np.intp),
            attach=np.array([model.point_index(g.attach) if g.attach else -1 for g in goals], dtype=np.intp),
            weight=np.array([g.weight for g in goals], dtype=float),
            k=np.array([g.k for g in goals], dtype=float),
            desired=np.array([g.desired for g in goals], dtype=float),
        )
        # World positions of the goal vertices (rows of attached goals are unused).
        self.world_goals = np.zeros((len(goals), 3))
        self.goal_velocities = np.zeros((len(goals), 3))  # [m/s] of the world goal vertices
        self._goals_moving = False
        # target name -> (goal rows, their offsets (k, 3) in the target frame)
        self._target_goals = {
            t: (
                np.array([i for i, g in enumerate(goals) if g.target == t], dtype=np.intp),
                np.array([g.offset for g in goals if g.target == t], dtype=float).reshape(-1, 3),
            )
            for t in {g.target for g in goals}
        }
        self.link_pairs = link_pairs
        self.links = LinkEdges(
            a=np.array([model.point_index(a) for a, _ in link_pairs], dtype=np.intp),
            b=np.array([model.point_index(b) for _, b in link_pairs], dtype=np.intp),
            weight=np.full(len(link_pairs), float(link_weight)),
        )
        self.link_targets = np.zeros(len(link_pairs))  # phi*_link, set from a demonstration
        collision = np.nonzero(model.radii > 0)[0].astype(np.intp)
        self.obstacle_edges = ObstacleEdges(
            points=collision,
            radii=model.radii[collision],
            k=float(obstacle_k),
            influence=float(obstacle_influence),
            lookahead=float(obstacle_lookahead),
        )
        self.set_obstacle_distance(obstacle_distance)
        # Robot-robot collision pairs (the safety layer's self-collision rows): every
        # collision point of one self_collision group with every one of the other.
        groups = getattr(spec, "self_collision", ())
        pairs = [
            (model.point_index(a), model.point_index(b))
            for g, first in enumerate(groups)
            for second in groups[g + 1 :]
            for a in first
            for b in second
            if model.radii[model.point_index(a)] > 0 and model.radii[model.point_index(b)] > 0
        ]
        self.self_pairs: tuple[IntArray, IntArray] = (
            np.array([a for a, _ in pairs], dtype=np.intp),
            np.array([b for _, b in pairs], dtype=np.intp),
        )
        self.w_safe = float(w_safe)
        self.obstacles = ObstacleSet()
        self.shapes = ShapeSet()  # boxes, cylinders, a scene's spheres: exact distances (core/shapes.py)
        self._empty_link = empty_block(KIND_LINK, model.nv)
        self._empty_goal = empty_block(KIND_GOAL, model.nv)
        self._validate()

    def _validate(self) -> None:
        e = self.obstacle_edges
        validate_obstacle_params(e.k, e.influence, e.lookahead, self.w_safe)

    def set_obstacle_params(self, k: float, influence: float, lookahead: float, w_safe: float) -> None:
        """Change the obstacle edges' k, influence, lookahead and the w_safe of new obstacles.

        Existing obstacle vertices keep their w_safe (the plan for them is kept, Eq. 16).
        """
        validate_obstacle_params(k, influence, lookahead, w_safe)
        self.obstacle_edges = replace(
            self.obstacle_edges, k=float(k), influence=float(influence), lookahead=float(lookahead)
        )
        self.w_safe = float(w_safe)

    def set_obstacle_distance(self, mode: str) -> None:
        """Put psi of the obstacle edges on the ``"surface"`` or the ``"centre"`` distance."""
        if mode not in ("surface", "centre"):
            raise ConfigError(f"obstacle distance {mode!r} is not 'surface' or 'centre'")
        if self.obstacle_edges.centre != (mode == "centre"):
            self.obstacle_edges = replace(self.obstacle_edges, centre=mode == "centre")

    def goal_index(self, name: str) -> int:
        """Row of goal ``name`` among the goal edges."""
        try:
            return self.goal_names.index(name)
        except ValueError:
            raise ConfigError(f"no goal {name!r}; goals are {list(self.goal_names)}") from None

    def set_goal(self, name: str, position: npt.ArrayLike) -> None:
        """Move the world goal vertex of goal ``name`` to ``position`` [m]."""
        p = np.asarray(position, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InvalidInput(f"goal {name!r}: position must be 3 finite numbers, got {p.tolist()}")
        i = self.goal_index(name)
        if self.goals.attach[i] >= 0:
            raise ConfigError(f"goal {name!r} is attached to a robot point; it has no world position")
        self.world_goals[i] = p

    def set_target_pose(
        self,
        target: str,
        position: npt.ArrayLike,
        rotation: npt.ArrayLike,
        velocity: npt.ArrayLike | None = None,
        angular_velocity: npt.ArrayLike | None = None,
    ) -> None:
        """Place every goal bound to ``target`` at position + rotation @ offset (target frame).

        ``velocity`` [m/s] and ``angular_velocity`` [rad/s] of the target (world frame), when
        known, move the goal vertices at v + omega x (rotation @ offset): the controller then
        follows a moving target without lag.
        """
        p = np.asarray(position, dtype=float).reshape(3)
        r = np.asarray(rotation, dtype=float).reshape(3, 3)
        v = np.zeros(3) if velocity is None else np.asarray(velocity, dtype=float).reshape(3)
        w = np.zeros(3) if angular_velocity is None else np.asarray(angular_velocity, dtype=float).reshape(3)
        # One check for all: a sum is finite only if every term is (and is not ~1e308).
        if not math.isfinite(p.sum() + r.sum() + v.sum() + w.sum()):
            raise InvalidInput(f"target {target!r}: pose and velocity must be finite")
        bound = self._target_goals.get(target)
        if bound is None:
            return  # no goal follows this target
        rows, offsets = bound
        arms = offsets @ r.T  # (k, 3) rotation @ offset of each goal
        self.world_goals[rows] = p + arms
        self.goal_velocities[rows] = v + np.cross(w, arms)
        self._goals_moving = bool(self.goal_velocities.any())

    def set_link_targets(self, values: npt.ArrayLike) -> None:
        """Set phi*_link (one value per link edge, already weighted)."""
        v = np.asarray(values, dtype=float).reshape(-1)
        if v.shape != self.link_targets.shape or not np.all(np.isfinite(v)):
            raise InvalidInput(f"link targets must be {self.link_targets.shape[0]} finite numbers")
        self.link_targets[:] = v

    def link_values(self, state: PointState) -> FloatArray:
        """phi_link at ``state`` (for recording a demonstration)."""
        return self.links.evaluate(state, self.link_targets).phi

    def add_obstacle(
        self,
        key: Hashable,
        centre: npt.ArrayLike,
        radius: float,
        velocity: npt.ArrayLike = (0.0, 0.0, 0.0),
        w_safe: float | None = None,
    ) -> bool:
        """Add or move obstacle vertex ``key`` (Eq. 16); True if it is new."""
        return self.obstacles.upsert(key, centre, radius, self.w_safe if w_safe is None else w_safe, velocity)

    def remove_obstacle(self, key: Hashable) -> bool:
        """Remove obstacle vertex ``key`` (a sphere or a shape); False if unknown."""
        return self.obstacles.remove(key) or self.shapes.remove(key)

    def shape_pairs(self, state: PointState) -> ShapePairs | None:
        """The (collision point, shape) pairs at ``state`` (once per state), None without shapes."""
        if not len(self.shapes):
            return None
        e = self.obstacle_edges
        return self.shapes.resolve(state, e.points, e.radii, e.lookahead)

    def clearance(self, state: PointState) -> float:
        """[m] The present clearance of the sphere model at ``state`` (inf without obstacles).

        The smallest surface distance between the collision spheres and the obstacles where they
        are now (no lookahead, no influence cut). For the status, not the step (one dense pass).
        """
        centres, radii, _, _ = self.obstacles.arrays()
        e = self.obstacle_edges
        pairs = self.shape_pairs(state)
        shapes = math.inf if pairs is None or pairs.size == 0 else float(pairs.distance.min())
        if centres.shape[0] == 0 or e.points.shape[0] == 0:
            return shapes
        diff = state.positions[e.points][:, None, :] - centres  # (Mc, E, 3)
        surface = np.sqrt(np.einsum("mei,mei->me", diff, diff)) - e.radii[:, None] - radii
        return min(float(surface.min()), shapes)

    def evaluate(self, state: PointState, obstacle_rows: bool = True) -> SpaceEvaluation:
        """Phi, Phi* and the Jacobian (Eq. 7, 9) at ``state``.

        ``obstacle_rows`` False: the obstacle edges' pairs, distances and activity without
        their values and Jacobian rows (for a law whose step leaves them out: phi = phi*,
        phi_dot 0, so they add nothing to :attr:`SpaceEvaluation.cost`); ``jacobian`` then
        holds the link and goal rows only. The shapes' edges keep their values.
        """
        link = self.links.evaluate(state, self.link_targets) if self.links.a.size else self._empty_link
        goal = (
            self.goals.evaluate(state, self.world_goals, self.goal_velocities if self._goals_moving else None)
            if self.goals.point.size
            else self._empty_goal
        )
        centres, radii, velocities, w_safe = self.obstacles.arrays()
        obs = self.obstacle_edges.evaluate(
            state, centres, radii, velocities, w_safe, self.obstacles.norms(), obstacle_rows
        )
        pairs = self.shape_pairs(state) if self.shapes.keys else None
        static_rows = 0
        if pairs is not None:  # shapes: their pairs' rows after the spheres', one compact block
            shape_block = shape_edges(self.obstacle_edges, state, pairs, centres.shape[0])
            obs = merge_obstacle_blocks(obs, shape_block, centres.shape[0])
            if shape_block.pairs is not None:
                static_rows = int(
                    np.count_nonzero(self.shapes.static[shape_block.pairs[1] - centres.shape[0]])
                )
        blocks = (link, goal, obs)
        phi_dot: FloatArray | None = None
        # (without obstacle rows the stacked phi are three copies: numpy's concatenate is faster)
        if kernels.ACTIVE.numba and (link.size or obs.size) and obstacle_rows:
            has_dot = (link.phi_dot is not None, goal.phi_dot is not None, obs.phi_dot is not None)
            phi, phi_star, jac, dot = kernels.stack_blocks(
                (link.phi, goal.phi, obs.phi),
                (link.phi_star, goal.phi_star, obs.phi_star),
                (link.jacobian, goal.jacobian, obs.jacobian),
                (
                    link.phi if link.phi_dot is None else link.phi_dot,
                    goal.phi if goal.phi_dot is None else goal.phi_dot,
                    obs.phi if obs.phi_dot is None else obs.phi_dot,
                ),
                has_dot,
                self.model.nv,
            )
            if has_dot[1] or has_dot[2]:
                phi_dot = dot
        else:
            if not link.size and not obs.size:
                phi, phi_star, jac = goal.phi, goal.phi_star, goal.jacobian
            elif not link.size:
                phi = np.concatenate((goal.phi, obs.phi))
                phi_star = np.concatenate((goal.phi_star, obs.phi_star))
                jac = np.concatenate((goal.jacobian, obs.jacobian))
            else:
                phi = np.concatenate([b.phi for b in blocks])
                phi_star = np.concatenate([b.phi_star for b in blocks])
                jac = np.concatenate([b.jacobian for b in blocks])
            if goal.phi_dot is not None or obs.phi_dot is not None:
                phi_dot = np.concatenate(
                    [b.phi_dot if b.phi_dot is not None else np.zeros(b.size) for b in blocks]
                )
        return SpaceEvaluation(
            phi=phi,
            phi_star=phi_star,
            jacobian=jac,
            blocks=blocks,
            obstacle_points=self.obstacle_edges.points,
            goal_distances=goal.distance,
            phi_dot=phi_dot,
            obstacle_centres=centres.copy(),  # the buffers change in place when obstacles go
            goal_vertices=self.world_goals.copy(),
            goal_velocities=self.goal_velocities.copy() if self._goals_moving else None,
            shape_pairs=pairs,
            static_rows=static_rows,
        )


__all__ = [
    "KIND_GOAL",
    "KIND_LINK",
    "KIND_OBSTACLE",
    "MAX_OBSTACLE_RADIUS",
    "EdgeKind",
    "Obstacle",
    "ObstacleSet",
    "RelativeDistanceSpace",
    "SpaceEvaluation",
]
