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
  are active. ``centre=True`` puts psi on the centre distance instead (the paper as written).
  Boxes and cylinders (core/shapes.py) give obstacle edges of the same form on their exact
  signed distance and normal (:func:`shape_edges`), appended to the spheres' block in the
  compact layout (:func:`merge_obstacle_blocks`); without shapes nothing of it runs.

Coincident points (d = 0) have no defined direction: the difference vector is 0 there, so the
value is exact, the Jacobian row is 0 and nothing becomes NaN.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from reldist_ros.core import kernels
from reldist_ros.core.robot import PointState
from reldist_ros.core.shapes import ShapePairs

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

EPS_DISTANCE = 1e-12  # [m] below this two points count as coincident
COMPACT_MIN_PAIRS = 512  # obstacle pairs beyond which only the active ones may be kept ...
COMPACT_FRACTION = 0.25  # ... when fewer than this fraction of them is active
PREFILTER_MIN_OBSTACLES = 32  # beyond this many obstacles, far ones are dropped first (O(E) test)
PREFILTER_GROUP = 5  # collision points per bounding sphere of the prefilter


class EdgeKind(enum.StrEnum):
    """The three kinds of edge (Sec. II); a str enum, so ``kind == "goal"`` still reads."""

    LINK = "link"  # robot point to robot point, psi = d (Eq. 4)
    GOAL = "goal"  # robot point to a goal vertex, psi = 1 - exp(-k d) (Eq. 6)
    OBSTACLE = "obstacle"  # collision point to an obstacle vertex, phi* = w_safe (Eq. 18)


KIND_LINK = EdgeKind.LINK
KIND_GOAL = EdgeKind.GOAL
KIND_OBSTACLE = EdgeKind.OBSTACLE


@kernels.quick_init
@dataclass(frozen=True)
class EdgeBlock:
    """Values, targets and Jacobian rows of one kind of edge (n edges, nv dofs).

    ``active`` marks the edges in influence; an inactive edge has phi = phi* and a zero row,
    so it adds nothing to the cost or the step (obstacle edges keep a dense layout).
    """

    kind: EdgeKind
    phi: FloatArray  # (n,) current weighted values Phi
    phi_star: FloatArray  # (n,) desired values Phi*
    distance: FloatArray  # (n,) [m] d of each edge
    jacobian: FloatArray  # (n, nv) dPhi/dq; (0, nv) for obstacle edges evaluated without rows
    active: npt.NDArray[np.bool_] | None = None  # (n,) None = all active
    direction: FloatArray | None = None  # (n, 3) unit vectors p_j - p_l (goal edges), 0 if d = 0
    point_jacobian: FloatArray | None = None  # (n, 3, nv) J_j - J_l of the two ends (goal edges)
    # (n,) dPhi/dt caused by the motion of the non-robot ends (moving targets and obstacles),
    # None when none of them moves: the controller cancels it (velocity feedforward).
    phi_dot: FloatArray | None = None
    # Obstacle edges in the compact layout: (collision point index, obstacle slot) per row;
    # None in the dense layout, where row j * E + e is that pair.
    pairs: tuple[IntArray, IntArray] | None = None

    @property
    def size(self) -> int:
        """Number of edges in the block (active or not)."""
        return self.phi.shape[0]

    @property
    def active_count(self) -> int:
        """Number of active edges."""
        return self.size if self.active is None else int(np.count_nonzero(self.active))


def empty_block(kind: EdgeKind, nv: int) -> EdgeBlock:
    """A block with no edges."""
    z = np.zeros(0)
    return EdgeBlock(kind, z, z, z, np.zeros((0, nv)))


def norms(diff: FloatArray) -> FloatArray:
    """Euclidean norms over the last axis of an (n, 3) or (m, n, 3) array."""
    if diff.ndim == 2:
        return np.sqrt(np.einsum("ni,ni->n", diff, diff))
    return np.sqrt(np.einsum("mni,mni->mn", diff, diff))


@dataclass(frozen=True)
class LinkEdges:
    """Edges between pairs of robot points, psi = d (Eq. 4, 11)."""

    a: IntArray  # (n,) point indices
    b: IntArray  # (n,) point indices
    weight: FloatArray  # (n,) w_jl

    def evaluate(self, state: PointState, phi_star: FloatArray) -> EdgeBlock:
        """The block at ``state``; ``phi_star`` (n,) are the desired (demonstrated) values."""
        diff = state.positions[self.a] - state.positions[self.b]
        d = norms(diff)
        # Eq. 11: dphi/dq = w (p_a - p_b) . (J_a - J_b) / d  (0 for coincident points)
        coef = diff * (self.weight / np.maximum(d, EPS_DISTANCE))[:, None]
        jac = state.jacobians
        rows = np.einsum("ni,nik->nk", coef, jac[self.a]) - np.einsum("ni,nik->nk", coef, jac[self.b])
        return EdgeBlock(KIND_LINK, self.weight * d, phi_star, d, rows)


@dataclass(frozen=True)
class GoalEdges:
    """Edges from robot points to goal vertices, psi = 1 - exp(-k d) (Eq. 5, 6, 12, 13).

    ``attach[i] >= 0`` makes edge i a robot-robot edge: its goal vertex is robot point
    ``attach[i]`` and moves with the robot, and its Jacobian row is the difference of the two
    points' rows. Otherwise the goal vertex is a world point.
    """

    point: IntArray  # (n,) robot point of each edge
    attach: IntArray  # (n,) robot point of the goal vertex, or -1 for a world goal
    weight: FloatArray  # (n,)
    k: FloatArray  # (n,) [1/m]
    desired: FloatArray  # (n,) phi*_goal
    attached_rows: IntArray = field(init=False)  # rows whose goal vertex is a robot point
    attached_points: IntArray = field(init=False)  # ... and that robot point

    def __post_init__(self) -> None:
        """Precompute the rows whose goal vertex is a robot point."""
        rows = np.nonzero(self.attach >= 0)[0]
        object.__setattr__(self, "attached_rows", rows)
        object.__setattr__(self, "attached_points", self.attach[rows])

    def evaluate(
        self, state: PointState, world_goals: FloatArray, goal_velocities: FloatArray | None = None
    ) -> EdgeBlock:
        """The block at ``state``; ``world_goals`` (n, 3) [m] is used where attach < 0.

        ``goal_velocities`` (n, 3) [m/s] of the world goals (rows of attached goals are
        ignored) give ``phi_dot`` = -w k exp(-k d) u . v_goal.
        """
        pos, jac = state.positions, state.jacobians
        if kernels.ACTIVE.numba:
            moving = goal_velocities is not None
            phi, d, unit, jrel, rows, dot = kernels.goal_edges(
                pos,
                jac,
                self.point,
                self.attach,
                self.weight,
                self.k,
                world_goals,
                goal_velocities if goal_velocities is not None else world_goals,
                moving,
                EPS_DISTANCE,
            )
            return EdgeBlock(
                KIND_GOAL,
                phi,
                self.desired,
                d,
                rows,
                direction=unit,
                point_jacobian=jrel,
                phi_dot=dot if moving else None,
            )
        att_rows, att_points = self.attached_rows, self.attached_points
        goal_pos = world_goals
        if att_rows.size:
            goal_pos = world_goals.copy()
            goal_pos[att_rows] = pos[att_points]
        diff = pos[self.point] - goal_pos
        d = norms(diff)
        e = np.exp(-self.k * d)
        unit = diff / np.maximum(d, EPS_DISTANCE)[:, None]
        jrel = jac[self.point]  # (n, 3, nv) J_j - J_l
        if att_rows.size:
            jrel[att_rows] -= jac[att_points]
        # Eq. 12-13: dphi/dq = w k exp(-k d) (p_j - p_l) . (J_j - J_l) / d
        slope = self.weight * self.k * e  # dphi/dd
        rows = np.einsum("ni,nik->nk", unit * slope[:, None], jrel)
        phi_dot = None
        if goal_velocities is not None:
            phi_dot = -slope * np.einsum("ni,ni->n", unit, goal_velocities)
            if att_rows.size:
                phi_dot[att_rows] = 0.0  # both ends are robot points: all in the Jacobian
        return EdgeBlock(
            KIND_GOAL,
            self.weight * (1.0 - e),
            self.desired,
            d,
            rows,
            direction=unit,
            point_jacobian=jrel,
            phi_dot=phi_dot,
        )


@dataclass(frozen=True)
class ObstacleEdges:
    """Edges from the collision points (radius > 0) to every obstacle vertex.

    Dense layout: row ``j * E + e`` is the edge between collision point j and obstacle slot e,
    active while its surface distance is below the influence distance (inactive rows are 0).
    A big scene of which little is near (more than COMPACT_MIN_PAIRS pairs, fewer than
    COMPACT_FRACTION of them active) keeps only the active rows, listed in ``pairs``; so does
    a scene of more than PREFILTER_MIN_OBSTACLES obstacles of which the prefilter (see
    :meth:`_near`) rules out any: the active edges and their values are the same either way.
    """

    points: IntArray  # (Mc,) indices of the collision points
    radii: FloatArray  # (Mc,) [m]
    k: float  # [1/m]
    influence: float  # [m] an edge is active while its surface distance is below this
    lookahead: float  # [s] also use the obstacle centre predicted this far ahead
    # psi on the centre distance |p_j - c_e| (paper-literal) instead of the surface distance;
    # the activation (influence) and the reported distance stay on the surface distance.
    centre: bool = False
    rows_of: slice | IntArray = field(init=False)  # how to take the collision points' rows
    radii_column: FloatArray = field(init=False)  # (Mc, 1) [m]
    # The prefilter's bounding spheres: runs of PREFILTER_GROUP consecutive collision points.
    group_starts: IntArray = field(init=False)  # (G,) first collision point of each
    group_sizes: FloatArray = field(init=False)  # (G, 1) points in each
    group_of: IntArray = field(init=False)  # (Mc,) group of each collision point
    group_radii: FloatArray = field(init=False)  # (G,) [m] largest point radius in each

    def __post_init__(self) -> None:
        """Take the collision points by a slice (a view, no copy) when they are contiguous."""
        pts = self.points
        contiguous = pts.size > 0 and bool(np.all(np.diff(pts) == 1))
        object.__setattr__(self, "rows_of", slice(int(pts[0]), int(pts[-1]) + 1) if contiguous else pts)
        object.__setattr__(self, "radii_column", self.radii[:, None])
        starts = np.arange(0, pts.size, PREFILTER_GROUP, dtype=np.intp)
        sizes = np.diff(np.append(starts, pts.size))
        object.__setattr__(self, "group_starts", starts)
        object.__setattr__(self, "group_sizes", sizes.astype(float)[:, None])
        object.__setattr__(self, "group_of", np.repeat(np.arange(starts.size, dtype=np.intp), sizes))
        radii = np.maximum.reduceat(self.radii, starts) if pts.size else np.zeros(0)
        object.__setattr__(self, "group_radii", radii)

    def evaluate(
        self,
        state: PointState,
        centres: FloatArray,
        radii: FloatArray,
        velocities: FloatArray | None,
        w_safe: FloatArray,
        obstacle_norms: tuple[FloatArray, float, FloatArray | None] | None = None,
        with_rows: bool = True,
    ) -> EdgeBlock:
        """The block of all (collision point, obstacle) pairs.

        ``centres`` (E, 3) [m], ``radii`` (E,) [m], ``velocities`` (E, 3) [m/s] or None when
        no obstacle moves, and ``w_safe`` (E,) describe the obstacle vertices (Eq. 18:
        phi*_k = w_safe). ``obstacle_norms`` is what ObstacleSet.norms gives for them (the
        prefilter computes it when it is not given). ``with_rows`` False: the same pairs,
        distances and activity without the edges' values and Jacobian rows (phi = phi*,
        phi_dot 0, ``jacobian`` (0, nv)), for a law whose step leaves the obstacle edges out
        (measured: 400 spheres through the LWR made 8000 rows of which none was used, most of
        a dense step's time; the values, an exp per active pair, were half of the rest: 400
        spheres at Baxter, the kernel 173 -> 82 us).
        """
        nv = state.jacobians.shape[2]
        if centres.shape[0] == 0 or self.points.shape[0] == 0:
            return empty_block(KIND_OBSTACLE, nv)
        rows_of = self.rows_of
        if centres.shape[0] > PREFILTER_MIN_OBSTACLES:
            near = self._near(state, centres, radii, velocities, obstacle_norms)
            if near.shape[0] < centres.shape[0]:
                return self._subset(state, near, centres, radii, velocities, w_safe, with_rows)
        if kernels.ACTIVE.numba:
            return self._compiled(state, centres, radii, velocities, w_safe, with_rows=with_rows)
        diff = state.positions[rows_of][:, None, :] - centres  # (Mc, E, 3)
        centre_dist = norms(diff)  # (Mc, E)
        if self.lookahead > 0.0 and velocities is not None:
            diff_ahead = diff - self.lookahead * velocities[None, :, :]
            dist_ahead = norms(diff_ahead)
            ahead = dist_ahead < centre_dist
            diff = np.where(ahead[:, :, None], diff_ahead, diff)
            centre_dist = np.minimum(dist_ahead, centre_dist)
        surface = centre_dist - self.radii_column - radii  # (Mc, E) [m]
        active = surface < self.influence
        if surface.size > COMPACT_MIN_PAIRS:
            jj, ee = np.nonzero(active)
            if jj.size < COMPACT_FRACTION * surface.size:  # a big scene, mostly far away
                return self._compact(
                    state, jj, ee, diff, centre_dist, surface, velocities, w_safe, None, with_rows
                )
        if with_rows:
            e = np.exp((centre_dist if self.centre else surface) * -self.k)
            e *= active  # an inactive pair: psi = 1 (phi = phi* = w_safe) and a zero row
        else:  # no values either (see evaluate)
            e = np.zeros_like(surface)
        # Eq. 12-13 on the surface distance (radii are constant).
        scale = e * (w_safe * self.k) / np.maximum(centre_dist, EPS_DISTANCE)
        n = surface.size
        rows = np.zeros((0, nv))
        if with_rows:
            rows = ((diff * scale[:, :, None]) @ state.jacobians[rows_of]).reshape(n, nv)  # (Mc E, nv)
        phi_dot = None
        if velocities is not None:  # a moving obstacle changes phi by -w k e^(-kd) u . v_e
            phi_dot = (
                (-scale * np.einsum("mei,ei->me", diff, velocities)).reshape(n) if with_rows else np.zeros(n)
            )
        return EdgeBlock(
            KIND_OBSTACLE,
            (w_safe - w_safe * e).reshape(n),
            (w_safe + 0.0 * surface).reshape(n),  # phi* = w_safe (Eq. 18), one per pair
            surface.reshape(n),
            rows,
            active.reshape(n),
            phi_dot=phi_dot,
        )

    def _near(
        self,
        state: PointState,
        centres: FloatArray,
        radii: FloatArray,
        velocities: FloatArray | None,
        obstacle_norms: tuple[FloatArray, float, FloatArray | None] | None = None,
    ) -> IntArray:
        """Slots of the obstacles that may come within the influence distance of any point.

        One test per obstacle against a few spheres, each around a run of consecutive
        collision spheres: exact as a filter (it never drops an obstacle that has an active
        edge), O(G E) instead of O(Mc E). An obstacle e may have an active edge with a point
        of sphere g (centre m_g, radius reach_g) only if |c_e - m_g| < influence + reach_g +
        r_e + lookahead |v_e|; the squares are compared, |c_e - m_g|^2 as
        |c_e|^2 - 2 c_e . m_g + |m_g|^2 (one matrix product), with margins far above the
        rounding errors.
        """
        sq, sq_max, speeds = self._norms_of(centres, velocities) if obstacle_norms is None else obstacle_norms
        if kernels.ACTIVE.numba:
            bound = radii if speeds is None or self.lookahead == 0.0 else radii + self.lookahead * speeds
            bound.flags.writeable = False  # as the set's radii: one compiled variant
            return kernels.near_slots(
                state.positions,
                self.points,
                self.group_starts,
                self.group_radii,
                centres,
                bound,
                sq,
                sq_max,
                self.influence,
            )
        p = state.positions[self.rows_of]  # (Mc, 3)
        starts = self.group_starts
        mid = np.add.reduceat(p, starts, axis=0) / self.group_sizes  # (G, 3)
        dp = p - mid[self.group_of]
        reach = np.sqrt(np.maximum.reduceat(np.einsum("mi,mi->m", dp, dp), starts)) + self.group_radii
        mid2 = np.einsum("gi,gi->g", mid, mid)  # (G,)
        d2 = mid @ centres.T  # (G, E)
        d2 *= -2.0
        d2 += sq
        d2 += mid2[:, None]
        bound = radii if speeds is None or self.lookahead == 0.0 else radii + self.lookahead * speeds
        # The margins: 1 nm on the distance covers the rounding of the bound itself (and of
        # mid, reach), 1e-12 of the squares that of d2 (~1e-15 of |c|^2 + |m|^2).
        bound = bound + (reach + (self.influence + 1e-9))[:, None]  # (G, E) [m]
        bound *= bound
        bound += 1e-12 * (sq_max + float(mid2.max()))
        return np.nonzero(np.logical_or.reduce(d2 < bound, axis=0))[0]

    def near_slots(
        self,
        state: PointState,
        centres: FloatArray,
        radii: FloatArray,
        velocities: FloatArray | None,
        obstacle_norms: tuple[FloatArray, float, FloatArray | None] | None = None,
    ) -> IntArray:
        """Slots of the obstacles that may come within ``influence + lookahead |v|`` of a point.

        The prefilter of :meth:`_near` (exact as a filter): the safety layer uses it with its
        own influence and speed time.
        """
        return self._near(state, centres, radii, velocities, obstacle_norms)

    @staticmethod
    def _norms_of(
        centres: FloatArray, velocities: FloatArray | None
    ) -> tuple[FloatArray, float, FloatArray | None]:
        """(|c|^2 (E,), its maximum, |v| (E,) or None), as ObstacleSet.norms gives them."""
        sq = np.einsum("ni,ni->n", centres, centres)
        speeds = None if velocities is None else np.sqrt(np.einsum("ni,ni->n", velocities, velocities))
        return sq, float(sq.max()) if sq.size else 0.0, speeds

    def _subset(
        self,
        state: PointState,
        near: IntArray,
        centres: FloatArray,
        radii: FloatArray,
        velocities: FloatArray | None,
        w_safe: FloatArray,
        with_rows: bool = True,
    ) -> EdgeBlock:
        """The compact block of the obstacles in ``near`` (slots of the full arrays)."""
        nv = state.jacobians.shape[2]
        if near.shape[0] == 0:
            none = np.zeros(0, dtype=np.intp)
            z = np.zeros(0)
            return EdgeBlock(KIND_OBSTACLE, z, z, z, np.zeros((0, nv)), None, pairs=(none, none))
        c, r = centres[near], radii[near]
        v = None if velocities is None else velocities[near]
        if kernels.ACTIVE.numba:
            w = w_safe[near]
            for x in (c, r, v, w):  # read-only like the set's own views: one compiled variant
                if x is not None:
                    x.flags.writeable = False
            return self._compiled(state, c, r, v, w, slots=near, with_rows=with_rows)
        diff = state.positions[self.rows_of][:, None, :] - c  # (Mc, n, 3)
        centre_dist = norms(diff)
        ahead = None
        if self.lookahead > 0.0 and v is not None:
            diff_ahead = diff - self.lookahead * v[None, :, :]
            dist_ahead = norms(diff_ahead)
            ahead = dist_ahead < centre_dist
            centre_dist = np.minimum(dist_ahead, centre_dist)
        surface = centre_dist - self.radii_column - r
        jj, ee = np.nonzero(surface < self.influence)
        if ahead is not None and jj.shape[0]:  # only the active pairs need the difference vectors
            diff = np.where(ahead[:, :, None], diff_ahead, diff)
        if jj.shape[0] == 0:  # near enough for the filter, but no pair in influence
            z = np.zeros(0)
            return EdgeBlock(
                KIND_OBSTACLE,
                z,
                z,
                z,
                np.zeros((0, nv)),
                None,
                phi_dot=None if v is None else z,
                pairs=(jj, ee),
            )
        return self._compact(state, jj, ee, diff, centre_dist, surface, v, w_safe[near], near[ee], with_rows)

    def _compiled(
        self,
        state: PointState,
        centres: FloatArray,
        radii: FloatArray,
        velocities: FloatArray | None,
        w_safe: FloatArray,
        slots: IntArray | None = None,
        with_rows: bool = True,
    ) -> EdgeBlock:
        """The block by kernels.obstacle_edges: dense, or compact as evaluate/_subset decide.

        ``slots`` (the prefilter's subset of obstacle slots): always the compact layout.
        """
        moving = velocities is not None
        phi, phi_star, surface, rows, active, phi_dot, count = kernels.obstacle_edges(
            state.positions,
            state.jacobians,
            self.points,
            self.radii,
            centres,
            radii,
            velocities if velocities is not None else centres,
            moving,
            w_safe,
            self.k,
            self.influence,
            self.lookahead,
            self.centre,
            EPS_DISTANCE,
            with_rows,
        )
        n = surface.shape[0]
        if slots is None and not (n > COMPACT_MIN_PAIRS and count < COMPACT_FRACTION * n):
            return EdgeBlock(
                KIND_OBSTACLE, phi, phi_star, surface, rows, active, phi_dot=phi_dot if moving else None
            )
        idx = np.nonzero(active)[0]
        ne = centres.shape[0]
        jj, ee = idx // ne, idx % ne
        return EdgeBlock(
            KIND_OBSTACLE,
            phi[idx],
            phi_star[idx],
            surface[idx],
            rows[idx] if with_rows else rows,
            None,
            phi_dot=phi_dot[idx] if moving else None,
            pairs=(jj, ee if slots is None else slots[ee]),
        )

    def _compact(
        self,
        state: PointState,
        jj: IntArray,
        ee: IntArray,
        diff: FloatArray,
        centre_dist: FloatArray,
        surface: FloatArray,
        velocities: FloatArray | None,
        w_safe: FloatArray,
        slots: IntArray | None = None,
        with_rows: bool = True,
    ) -> EdgeBlock:
        """Only the active pairs, for scenes of many obstacles of which few are near.

        ``slots`` are the obstacle slots of the pairs in ``pairs`` when ``ee`` indexes a subset.
        """
        nv = state.jacobians.shape[2]
        d = surface[jj, ee]
        dv = diff[jj, ee]  # (n, 3)
        w = w_safe[ee]
        dc = centre_dist[jj, ee]
        e = np.exp((dc if self.centre else d) * -self.k) if with_rows else np.zeros_like(d)
        scale = e * (w * self.k) / np.maximum(dc, EPS_DISTANCE)
        rows = np.zeros((0, nv))
        if with_rows:
            rows = np.einsum("ni,nik->nk", dv * scale[:, None], state.jacobians[self.points[jj]]).reshape(
                -1, nv
            )
        phi_dot = None
        if velocities is not None:
            phi_dot = -scale * np.einsum("ni,ni->n", dv, velocities[ee]) if with_rows else np.zeros_like(d)
        return EdgeBlock(
            KIND_OBSTACLE,
            w - w * e,
            w.copy(),
            d,
            rows,
            None,
            phi_dot=phi_dot,
            pairs=(jj, ee if slots is None else slots),
        )


def shape_edges(edges: ObstacleEdges, state: PointState, pairs: ShapePairs, slot_offset: int) -> EdgeBlock:
    """The obstacle edges of the (collision point, shape) pairs in influence, compact layout.

    The rows of :class:`ObstacleEdges` with each pair's exact geometry (core/shapes.py):
    d = sd - r_j, the row ``w k e^(-k d) n^T J_j`` with the shape's normal n; the lookahead
    takes the shape moved on by its velocity when that is nearer (``pairs.ahead_*``). psi is
    always on the surface distance (a shape has no centre distance). ``pairs`` name the
    obstacle slot ``slot_offset + shape``.
    """
    nv = state.jacobians.shape[2]
    d, n, v = pairs.distance, pairs.normal, pairs.velocities
    if kernels.ACTIVE.numba:
        ahead = pairs.ahead_distance is not None and pairs.ahead_normal is not None
        keep, phi, dist, rows, dot = kernels.shape_edges(
            state.jacobians, edges.points[pairs.point], d, n,
            pairs.ahead_distance if pairs.ahead_distance is not None else d,
            pairs.ahead_normal if pairs.ahead_normal is not None else n, ahead,
            v if v is not None else n, v is not None, pairs.w_safe, edges.k, edges.influence,
        )  # fmt: skip
        return EdgeBlock(
            KIND_OBSTACLE, phi, pairs.w_safe[keep], dist, rows, None, phi_dot=dot if v is not None else None,
            pairs=(pairs.point[keep], slot_offset + pairs.shape[keep]),
        )  # fmt: skip
    if pairs.ahead_distance is not None and pairs.ahead_normal is not None:
        nearer = pairs.ahead_distance < d
        d = np.where(nearer, pairs.ahead_distance, d)
        n = np.where(nearer[:, None], pairs.ahead_normal, n)
    keep = np.flatnonzero(d < edges.influence)
    jj = pairs.point[keep]
    d, n, w = d[keep], n[keep], pairs.w_safe[keep]
    e = np.exp(d * -edges.k)
    scale = e * (w * edges.k)
    rows = np.einsum("ni,nik->nk", n * scale[:, None], state.jacobians[edges.points[jj]])
    phi_dot = None if v is None else -scale * np.einsum("ni,ni->n", n, v[keep])
    return EdgeBlock(
        KIND_OBSTACLE, w - w * e, w.copy(), d, rows.reshape(-1, nv), None, phi_dot=phi_dot,
        pairs=(jj, slot_offset + pairs.shape[keep]),
    )  # fmt: skip


def merge_obstacle_blocks(spheres: EdgeBlock, shapes: EdgeBlock, n_spheres: int) -> EdgeBlock:
    """One compact obstacle block: the sphere block's active rows, then the shapes' rows.

    ``n_spheres`` is the number E of sphere obstacles (the dense layout's row j * E + e).
    """
    if shapes.size == 0:
        return spheres
    if spheres.pairs is not None:
        jj, ee = spheres.pairs
        idx: IntArray | slice = slice(None)
    else:
        idx = np.arange(spheres.size) if spheres.active is None else np.flatnonzero(spheres.active)
        jj, ee = idx // max(n_spheres, 1), idx % max(n_spheres, 1)
    # (a sphere block without rows: the merged block has none either)
    with_rows = spheres.size == 0 or spheres.jacobian.shape[0] == spheres.size
    jac = np.concatenate((spheres.jacobian[idx], shapes.jacobian)) if with_rows else shapes.jacobian[:0]
    phi_dot = None
    if spheres.phi_dot is not None or shapes.phi_dot is not None:
        a = np.zeros(len(jj)) if spheres.phi_dot is None else spheres.phi_dot[idx]
        b = np.zeros(shapes.size) if shapes.phi_dot is None else shapes.phi_dot
        phi_dot = np.concatenate((a, b))
    assert shapes.pairs is not None
    return EdgeBlock(
        KIND_OBSTACLE,
        np.concatenate((spheres.phi[idx], shapes.phi)),
        np.concatenate((spheres.phi_star[idx], shapes.phi_star)),
        np.concatenate((spheres.distance[idx], shapes.distance)),
        jac,
        None,
        phi_dot=phi_dot,
        pairs=(
            np.concatenate((jj, shapes.pairs[0])).astype(np.intp),
            np.concatenate((ee, shapes.pairs[1])).astype(np.intp),
        ),
    )
