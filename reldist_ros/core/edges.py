"""The three edge kinds of the relative distance space (Sec. II), vectorised over edges.

Each kind turns the per-tick :class:`~reldist_ros.core.robot.PointState` into an
:class:`EdgeBlock`: current values Phi, desired values Phi*, distances d and the rows of the
relative-distance Jacobian (Eq. 9-13). The controller only stacks blocks and solves.

* link edges (Eq. 4, 11): ``phi = w d``, ``d = |p_a - p_b|``; both ends are robot points.
* goal edges (Eq. 5, 6, 12, 13): ``phi = w (1 - exp(-k d))``; the other end is a world
  point or another robot point (then the Jacobian is the difference ``J_a - J_b``).
* obstacle edges (Eq. 5, 6, 12, 13, 16-18): as goal edges with the surface distance
  ``d = |p_j - c_e| - r_j - r_e`` (centre distance minus both radii, negative when the
  spheres overlap) and ``phi* = w_safe``. Only pairs closer than the influence distance
  are active.

Coincident points (d = 0) have no defined direction: their unit vector is taken as 0, so the
value is exact, the Jacobian row is 0 and nothing becomes NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from reldist_ros.core.robot import PointState

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

EPS_DISTANCE = 1e-12  # [m] below this two points count as coincident

KIND_LINK = "link"
KIND_GOAL = "goal"
KIND_OBSTACLE = "obstacle"


@dataclass(frozen=True)
class EdgeBlock:
    """Values, targets and Jacobian rows of one kind of edge (n edges, nv dofs)."""

    kind: str
    phi: FloatArray  # (n,) current weighted values Phi
    phi_star: FloatArray  # (n,) desired values Phi*
    distance: FloatArray  # (n,) [m] d of each edge
    jacobian: FloatArray  # (n, nv) dPhi/dq

    @property
    def size(self) -> int:
        """Number of edges in the block."""
        return int(self.phi.shape[0])


def empty_block(kind: str, nv: int) -> EdgeBlock:
    """A block with no edges."""
    z = np.zeros(0)
    return EdgeBlock(kind, z, z, z, np.zeros((0, nv)))


def unit_and_norm(diff: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Unit vectors (n, 3) and norms (n,) of ``diff`` (n, 3); zero vectors stay zero."""
    norm = np.sqrt(np.einsum("ni,ni->n", diff, diff))
    safe = np.where(norm > EPS_DISTANCE, norm, 1.0)
    unit = diff / safe[:, None]
    unit[norm <= EPS_DISTANCE] = 0.0
    return unit, norm


def exp_growth(d: FloatArray, k: FloatArray) -> tuple[FloatArray, FloatArray]:
    """psi = 1 - exp(-k d) (Eq. 6) and its derivative dpsi/dd = k exp(-k d) (Eq. 12)."""
    e = np.exp(-k * d)
    return 1.0 - e, k * e


@dataclass(frozen=True)
class LinkEdges:
    """Edges between pairs of robot points, psi = d (Eq. 4, 11)."""

    a: IntArray  # (n,) point indices
    b: IntArray  # (n,) point indices
    weight: FloatArray  # (n,) w_jl

    def evaluate(self, state: PointState, phi_star: FloatArray) -> EdgeBlock:
        """The block at ``state``; ``phi_star`` (n,) are the desired (demonstrated) values."""
        diff = state.positions[self.a] - state.positions[self.b]
        unit, d = unit_and_norm(diff)
        jdiff = state.jacobians[self.a] - state.jacobians[self.b]  # (n, 3, nv)
        rows = np.einsum("ni,nik->nk", unit * self.weight[:, None], jdiff)
        return EdgeBlock(KIND_LINK, self.weight * d, phi_star, d, rows)


@dataclass(frozen=True)
class GoalEdges:
    """Edges from robot points to goal vertices, psi = 1 - exp(-k d) (Eq. 5, 6, 12, 13).

    ``attach[i] >= 0`` makes edge i a robot-robot edge: its goal vertex is robot point
    ``attach[i]`` and moves with the robot. Otherwise the goal vertex is a world point.
    """

    point: IntArray  # (n,) robot point of each edge
    attach: IntArray  # (n,) robot point of the goal vertex, or -1 for a world goal
    weight: FloatArray  # (n,)
    k: FloatArray  # (n,) [1/m]
    desired: FloatArray  # (n,) phi*_goal

    def evaluate(self, state: PointState, world_goals: FloatArray) -> EdgeBlock:
        """The block at ``state``; ``world_goals`` (n, 3) [m] is used where attach < 0."""
        attached = self.attach >= 0
        goal_pos = np.where(attached[:, None], state.positions[np.maximum(self.attach, 0)], world_goals)
        unit, d = unit_and_norm(state.positions[self.point] - goal_pos)
        psi, dpsi = exp_growth(d, self.k)
        jac = state.jacobians[self.point]
        if attached.any():
            jac = jac - state.jacobians[np.maximum(self.attach, 0)] * attached[:, None, None]
        coef = unit * (self.weight * dpsi)[:, None]
        rows = np.einsum("ni,nik->nk", coef, jac)
        return EdgeBlock(KIND_GOAL, self.weight * psi, self.desired, d, rows)


@dataclass(frozen=True)
class ObstacleEdges:
    """Edges from the collision points (radius > 0) to every obstacle vertex in influence."""

    points: IntArray  # (Mc,) indices of the collision points
    radii: FloatArray  # (Mc,) [m]
    k: float  # [1/m]
    influence: float  # [m] an edge is active while its surface distance is below this
    lookahead: float  # [s] also use the obstacle centre predicted this far ahead

    def evaluate(
        self,
        state: PointState,
        centres: FloatArray,
        radii: FloatArray,
        velocities: FloatArray,
        w_safe: FloatArray,
    ) -> tuple[EdgeBlock, IntArray, IntArray]:
        """The block of active edges, and for each row its (point, obstacle slot) indices.

        ``centres`` (E, 3) [m], ``radii`` (E,) [m], ``velocities`` (E, 3) [m/s] and
        ``w_safe`` (E,) describe the obstacle vertices (Eq. 18: phi*_k = w_safe).
        """
        nv = state.jacobians.shape[2]
        if centres.shape[0] == 0 or self.points.shape[0] == 0:
            none = np.zeros(0, dtype=np.intp)
            return empty_block(KIND_OBSTACLE, nv), none, none
        p = state.positions[self.points]  # (Mc, 3)
        diff = p[:, None, :] - centres[None, :, :]  # (Mc, E, 3)
        centre_dist = np.sqrt(np.einsum("mei,mei->me", diff, diff))
        gap = self.radii[:, None] + radii[None, :]  # (Mc, E)
        if self.lookahead > 0.0:
            diff_ahead = diff - self.lookahead * velocities[None, :, :]
            dist_ahead = np.sqrt(np.einsum("mei,mei->me", diff_ahead, diff_ahead))
            ahead = dist_ahead < centre_dist
            if ahead.any():
                diff = np.where(ahead[:, :, None], diff_ahead, diff)
                centre_dist = np.minimum(dist_ahead, centre_dist)
        surface = centre_dist - gap
        jj, ee = np.nonzero(surface < self.influence)
        if jj.shape[0] == 0:
            return empty_block(KIND_OBSTACLE, nv), jj, ee
        d = surface[jj, ee]
        cd = centre_dist[jj, ee]
        safe = np.where(cd > EPS_DISTANCE, cd, 1.0)
        unit = diff[jj, ee] / safe[:, None]
        unit[cd <= EPS_DISTANCE] = 0.0
        w = w_safe[ee]
        psi, dpsi = exp_growth(d, np.full(d.shape, self.k))
        rows = np.einsum("ni,nik->nk", unit * (w * dpsi)[:, None], state.jacobians[self.points[jj]])
        return EdgeBlock(KIND_OBSTACLE, w * psi, w.copy(), d, rows), self.points[jj], ee
