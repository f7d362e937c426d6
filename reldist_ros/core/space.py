"""The relative distance space: vertices, edges, Phi, Phi* and the Jacobian (Sec. II-III).

:class:`RelativeDistanceSpace` holds the vertices (robot points of a
:class:`~reldist_ros.core.robot.RobotModel`, goal vertices, obstacle vertices) and the edge
kinds between them, and evaluates, for one :class:`~reldist_ros.core.robot.PointState`,

    Phi = [phi_link, phi_goal, phi_obs],   Phi* = [phi*_link, phi*_goal, phi*_obs]   (Eq. 7)

with the stacked Jacobian dPhi/dq (Eq. 9). The incremental planning structure (Eq. 14-18)
is :class:`ObstacleSet`: obstacle vertices are added, moved and removed at any step in O(1)
(swap-remove in preallocated buffers); adding one appends its row of w_safe entries to Phi*
and leaves the existing plan untouched. No replanning happens anywhere.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Iterator
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from reldist_ros.core.config import GoalSpec
from reldist_ros.core.edges import (
    KIND_GOAL,
    KIND_LINK,
    KIND_OBSTACLE,
    EdgeBlock,
    GoalEdges,
    LinkEdges,
    ObstacleEdges,
    empty_block,
)
from reldist_ros.core.exceptions import ConfigError, InvalidInput
from reldist_ros.core.robot import PointState, RobotModel

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

MAX_OBSTACLE_RADIUS = 5.0  # [m] larger spheres are refused as absurd


@dataclass(frozen=True)
class Obstacle:
    """An obstacle vertex p_e: a sphere, optionally moving."""

    key: Hashable
    centre: tuple[float, float, float]  # [m], world frame
    radius: float  # [m]
    velocity: tuple[float, float, float]  # [m/s], world frame
    w_safe: float


class ObstacleSet:
    """Obstacle vertices in contiguous buffers: O(1) add, move and remove (Eq. 16-18).

    Slots ``[0, m)`` hold the obstacles added one key at a time (:meth:`upsert`); slots
    ``[m, n)`` hold the *cloud*: the spheres of a perception pipeline's obstacle cloud, keyed
    ``(namespace, index)``, which :meth:`set_cloud` replaces as a whole with a few numpy
    assignments (no Python work per sphere). Both kinds are obstacles alike: every method
    that takes a key takes the key of a cloud sphere as well.
    """

    def __init__(self, capacity: int = 16) -> None:
        """An empty set with room for ``capacity`` obstacles before the buffers grow."""
        capacity = max(1, int(capacity))
        self._centres = np.zeros((capacity, 3))
        self._radii = np.zeros(capacity)
        self._velocities = np.zeros((capacity, 3))
        self._w_safe = np.zeros(capacity)
        self._moves = np.zeros(capacity, dtype=bool)  # the obstacle of this slot has a velocity
        self._keys: list[Hashable] = []  # keys of the slots [0, m)
        self._slot: dict[Hashable, int] = {}
        self._n = 0  # live slots: m keyed + the cloud's
        # The cloud: the index of the sphere in each slot (-1 = a keyed slot) and the slot of
        # each index (-1 = not in the cloud).
        self._cloud_ns: Hashable = None
        self._cloud_index = np.full(capacity, -1, dtype=np.intp)
        self._cloud_slot = np.zeros(0, dtype=np.intp)
        self._keyed_in_cloud_ns: set[int] = set()  # indices of keyed obstacles named like cloud spheres
        self.cloud_stamp: int | None = None  # what the caller gave :meth:`set_cloud` last
        self._version = 0  # changes with every change of the obstacles
        self._norms: tuple[int, FloatArray, float, FloatArray | None] | None = None  # see norms()
        self._views: tuple[int, FloatArray, FloatArray, FloatArray | None, FloatArray] | None = None

    def __len__(self) -> int:
        """Number of obstacle vertices."""
        return self._n

    def __contains__(self, key: object) -> bool:
        """Whether an obstacle with this key exists."""
        return self._find(key) is not None

    def __iter__(self) -> Iterator[Obstacle]:
        """The obstacles, in slot order."""
        for key in self.keys:
            yield self.get(key)

    @property
    def keys(self) -> tuple[Hashable, ...]:
        """Keys in slot order (row order of the obstacle arrays)."""
        m = len(self._keys)
        ns = self._cloud_ns
        return (*self._keys, *((ns, i) for i in self._cloud_index[m : self._n].tolist()))

    @property
    def cloud_size(self) -> int:
        """Number of cloud spheres (the slots after the keyed obstacles)."""
        return self._n - len(self._keys)

    def get(self, key: Hashable) -> Obstacle:
        """The obstacle called ``key``."""
        i = self._find(key)
        if i is None:
            raise KeyError(key)
        c, v = self._centres[i], self._velocities[i]
        return Obstacle(
            key, (c[0], c[1], c[2]), float(self._radii[i]), (v[0], v[1], v[2]), float(self._w_safe[i])
        )

    def upsert(
        self,
        key: Hashable,
        centre: npt.ArrayLike,
        radius: float,
        w_safe: float,
        velocity: npt.ArrayLike = (0.0, 0.0, 0.0),
    ) -> bool:
        """Add obstacle ``key`` or move it; returns True when it was added.

        Raises InvalidInput (and changes nothing) for a non-finite centre or velocity, or a
        radius that is not in (0, MAX_OBSTACLE_RADIUS].
        """
        c = np.asarray(centre, dtype=float).reshape(-1)
        v = np.asarray(velocity, dtype=float).reshape(-1)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise InvalidInput(f"obstacle {key!r}: centre must be 3 finite numbers, got {c.tolist()}")
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise InvalidInput(f"obstacle {key!r}: velocity must be 3 finite numbers, got {v.tolist()}")
        r = float(radius)
        if not (np.isfinite(r) and 0.0 < r <= MAX_OBSTACLE_RADIUS):
            raise InvalidInput(
                f"obstacle {key!r}: radius must be in (0, {MAX_OBSTACLE_RADIUS}] m, got {radius}"
            )
        if not (np.isfinite(w_safe) and w_safe > 0):
            raise InvalidInput(f"obstacle {key!r}: w_safe must be > 0, got {w_safe}")
        i, added = self._claim(key)
        self._centres[i] = c
        self._radii[i] = r
        self._velocities[i] = v
        self._w_safe[i] = w_safe
        self._moves[i] = v.any()
        self._version += 1
        return added

    def upsert_many(
        self,
        keys: list[Hashable],
        centres: npt.ArrayLike,
        radii: npt.ArrayLike,
        w_safe: float,
        velocities: npt.ArrayLike | None = None,
    ) -> int:
        """Add or move many obstacles at once (vectorised; one message of a big scene).

        Keys must be distinct. Raises InvalidInput, changing nothing, if any value is bad.
        Returns the number of obstacles that were new.
        """
        n = len(keys)
        c, r, v = self._checked(n, centres, radii, w_safe, velocities)
        if len(set(keys)) != n:
            raise InvalidInput("obstacles: keys given twice in one update")
        added = 0
        slots = np.empty(n, dtype=np.intp)
        for i, key in enumerate(keys):
            slots[i], new = self._claim(key)
            added += new
        self._write(slots, c, r, v, w_safe)
        return added

    def set_cloud(
        self,
        namespace: Hashable,
        index: npt.ArrayLike,
        centres: npt.ArrayLike,
        radii: npt.ArrayLike,
        w_safe: float,
        velocities: npt.ArrayLike | None = None,
        stamp: int | None = None,
    ) -> IntArray:
        """Make the cloud exactly these spheres, keyed ``(namespace, index[i])``; vectorised.

        The same obstacle set as upserting each sphere by its key after removing the cloud
        spheres that are not in ``index`` (a keyed obstacle of such a name is taken over),
        in a few numpy assignments; every sphere gets ``w_safe``, as :meth:`upsert_many` gives
        it. ``index`` holds distinct integers >= 0; the first call fixes the namespace. ``stamp`` is kept in
        :attr:`cloud_stamp` (the caller's time of this cloud, for its finite differences).
        Raises InvalidInput, changing nothing, if any value is bad. Returns the indices of
        the spheres that left.
        """
        idx = np.asarray(index).reshape(-1)
        k = idx.shape[0]
        c, r, v = self._checked(k, centres, radii, w_safe, velocities)
        if k and not np.issubdtype(idx.dtype, np.integer):
            raise InvalidInput("obstacle cloud: the indices must be integers")
        idx = idx.astype(np.intp)
        if k and (idx.min() < 0 or (not np.all(idx[1:] > idx[:-1]) and np.unique(idx).shape[0] != k)):
            raise InvalidInput("obstacle cloud: the indices must be distinct integers >= 0")
        if self._cloud_ns is None:
            self._cloud_ns = namespace
            self._keyed_in_cloud_ns = {j for j in map(self._cloud_id, self._keys) if j is not None}
        elif namespace != self._cloud_ns:
            raise InvalidInput(
                f"obstacle cloud: namespace {namespace!r}, but the cloud is {self._cloud_ns!r}"
            )
        if self._keyed_in_cloud_ns:  # keyed obstacles named like spheres of this cloud: taken over
            for i in sorted(self._keyed_in_cloud_ns.intersection(idx.tolist())):
                self.remove((namespace, i))
        m, n = len(self._keys), self._n
        old = self._cloud_index[m:n].copy()
        if k and int(idx.max()) >= self._cloud_slot.shape[0]:
            grown = np.full(max(int(idx.max()) + 1, 2 * self._cloud_slot.shape[0]), -1, dtype=np.intp)
            grown[: self._cloud_slot.shape[0]] = self._cloud_slot
            self._cloud_slot = grown
        while m + k > self._radii.shape[0]:
            self._grow()
        self._cloud_slot[old] = -1
        self._cloud_index[m:n] = -1
        self._n = m + k
        self._cloud_index[m : m + k] = idx
        self._cloud_slot[idx] = np.arange(m, m + k)
        self._centres[m : m + k] = c
        self._radii[m : m + k] = r
        self._velocities[m : m + k] = v
        self._w_safe[m : m + k] = w_safe
        self._moves[m : m + k] = np.any(v != 0.0, axis=1)
        self._version += 1
        self.cloud_stamp = stamp
        return old[self._cloud_slot[old] < 0]

    def cloud_centres(self, index: npt.ArrayLike) -> tuple[npt.NDArray[np.bool_], FloatArray]:
        """Which of the cloud spheres ``index`` exist (mask), and their centres (copies)."""
        idx = np.asarray(index, dtype=np.intp).reshape(-1)
        table = self._cloud_slot
        slots = np.full(idx.shape[0], -1, dtype=np.intp)
        inside = (idx >= 0) & (idx < table.shape[0])
        slots[inside] = table[idx[inside]]
        present = slots >= 0
        return present, self._centres[slots[present]]

    def centre_of(self, key: Hashable) -> FloatArray | None:
        """The centre (3,) [m] of obstacle ``key`` (a copy), or None."""
        i = self._find(key)
        return None if i is None else self._centres[i].copy()

    def remove(self, key: Hashable) -> bool:
        """Remove obstacle ``key`` (swap with the last slot of its kind); False if it does not exist."""
        j = self._cloud_id(key)
        if j is not None and j < self._cloud_slot.shape[0] and self._cloud_slot[j] >= 0:
            s = int(self._cloud_slot[j])
            self._cloud_slot[j] = -1
            last = self._n - 1
            if s != last:
                self._move_cloud_sphere(last, s)
            self._cloud_index[last] = -1
            self._n = last
            self._version += 1
            return True
        i = self._slot.pop(key, None)
        if i is None:
            return False
        if j is not None:
            self._keyed_in_cloud_ns.discard(j)
        last = len(self._keys) - 1
        if i != last:
            moved = self._keys[last]
            self._keys[i] = moved
            self._slot[moved] = i
            self._move(last, i)
        self._keys.pop()
        end = self._n - 1
        if end != last:  # the keyed slots shrank by one: the last cloud sphere fills the gap
            self._move_cloud_sphere(end, last)
        self._cloud_index[end] = -1
        self._n = end
        self._version += 1
        return True

    def clear(self) -> None:
        """Remove every obstacle."""
        self._keys.clear()
        self._slot.clear()
        self._keyed_in_cloud_ns.clear()
        self._cloud_slot[:] = -1
        self._cloud_index[:] = -1
        self._n = 0
        self._version += 1

    def arrays(self) -> tuple[FloatArray, FloatArray, FloatArray | None, FloatArray]:
        """Views (centres (E,3), radii (E,), velocities (E,3), w_safe (E,)) of the live slots.

        ``velocities`` is None while no obstacle moves. The views are read-only: the
        obstacles change through the methods of the set only (:meth:`norms` relies on it).
        Made once per change of the set.
        """
        views = self._views
        if views is None or views[0] != self._version:
            n = self._n
            c, r, v, w = self._centres[:n], self._radii[:n], self._velocities[:n], self._w_safe[:n]
            for view in (c, r, v, w):
                view.flags.writeable = False
            views = self._views = (self._version, c, r, v if self._moves[:n].any() else None, w)
        return views[1], views[2], views[3], views[4]

    def norms(self) -> tuple[FloatArray, float, FloatArray | None]:
        """Squared norms of the centres and speeds, computed once per change of the set.

        (|c|^2 (E,) [m^2], its maximum, |v| (E,) [m/s] or None while no obstacle moves) of
        the live slots: what the prefilter of the obstacle edges needs of them.
        """
        cached = self._norms
        if cached is None or cached[0] != self._version:
            c, _, v, _ = self.arrays()
            sq = np.einsum("ni,ni->n", c, c)
            speeds = None if v is None else np.sqrt(np.einsum("ni,ni->n", v, v))
            cached = self._norms = (self._version, sq, float(sq.max()) if sq.size else 0.0, speeds)
        return cached[1], cached[2], cached[3]

    def _checked(
        self,
        n: int,
        centres: npt.ArrayLike,
        radii: npt.ArrayLike,
        w_safe: float,
        velocities: npt.ArrayLike | None,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(centres (n, 3), radii (n,), velocities (n, 3)) as float arrays, or InvalidInput."""
        c = np.asarray(centres, dtype=float).reshape(n, 3)
        r = np.asarray(radii, dtype=float).reshape(n)
        v = np.zeros((n, 3)) if velocities is None else np.asarray(velocities, dtype=float).reshape(n, 3)
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(v))):
            raise InvalidInput("obstacles: centres and velocities must be finite")
        if not (np.all(np.isfinite(r)) and np.all(r > 0.0) and np.all(r <= MAX_OBSTACLE_RADIUS)):
            raise InvalidInput(f"obstacles: radii must be in (0, {MAX_OBSTACLE_RADIUS}] m")
        if not (np.isfinite(w_safe) and w_safe > 0):
            raise InvalidInput(f"obstacles: w_safe must be > 0, got {w_safe}")
        return c, r, v

    def _write(self, slots: IntArray, c: FloatArray, r: FloatArray, v: FloatArray, w_safe: float) -> None:
        self._centres[slots] = c
        self._radii[slots] = r
        self._velocities[slots] = v
        self._w_safe[slots] = w_safe
        self._moves[slots] = np.any(v != 0.0, axis=1)
        self._version += 1

    def _cloud_id(self, key: Hashable) -> int | None:
        """The index of ``key`` if it names a sphere of the cloud's namespace, else None."""
        if self._cloud_ns is None or type(key) is not tuple or len(key) != 2 or key[0] != self._cloud_ns:
            return None
        j = key[1]
        if isinstance(j, int | np.integer) and not isinstance(j, bool) and j >= 0:
            return int(j)
        return None

    def _find(self, key: Hashable) -> int | None:
        """The slot of ``key``, or None."""
        slot = self._slot.get(key)
        if slot is not None:
            return slot
        j = self._cloud_id(key)
        if j is not None and j < self._cloud_slot.shape[0] and self._cloud_slot[j] >= 0:
            return int(self._cloud_slot[j])
        return None

    def _claim(self, key: Hashable) -> tuple[int, bool]:
        """The slot of ``key``, taking the next free one if it is new (and whether it was)."""
        slot = self._find(key)
        if slot is not None:
            return slot, False
        slot = len(self._keys)
        if self._n == self._radii.shape[0]:
            self._grow()
        if self._n > slot:  # the first cloud sphere makes room at the end of the cloud
            self._move_cloud_sphere(slot, self._n)
        self._keys.append(key)
        self._slot[key] = slot
        self._n += 1
        j = self._cloud_id(key)
        if j is not None:
            self._keyed_in_cloud_ns.add(j)
        return slot, True

    def _move(self, src: int, dst: int) -> None:
        """Copy the obstacle of slot ``src`` into slot ``dst`` (the keys are the caller's)."""
        for buf in (self._centres, self._radii, self._velocities, self._w_safe, self._moves):
            buf[dst] = buf[src]

    def _move_cloud_sphere(self, src: int, dst: int) -> None:
        """Move the cloud sphere of slot ``src`` to slot ``dst``; its index follows, ``src`` is freed."""
        self._move(src, dst)
        j = self._cloud_index[src]
        self._cloud_index[dst] = j
        self._cloud_slot[j] = dst
        self._cloud_index[src] = -1

    def _grow(self) -> None:
        n = self._radii.shape[0] * 2
        self._centres = np.resize(self._centres, (n, 3))
        self._radii = np.resize(self._radii, n)
        self._velocities = np.resize(self._velocities, (n, 3))
        self._w_safe = np.resize(self._w_safe, n)
        self._moves = np.resize(self._moves, n)
        index = np.full(n, -1, dtype=np.intp)
        index[: self._cloud_index.shape[0]] = self._cloud_index
        self._cloud_index = index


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


@dataclass(frozen=True)
class SpaceEvaluation:
    """Phi, Phi* and J of all active edges at one configuration, with per-kind slices."""

    phi: FloatArray  # (X,)
    phi_star: FloatArray  # (X,)
    jacobian: FloatArray  # (X, nv)
    blocks: tuple[EdgeBlock, ...]  # link, goal, obstacle
    obstacle_points: IntArray  # (Mc,) robot point index of each row group of the obstacle block
    goal_distances: FloatArray  # (G,) [m], one per goal edge, in config order
    phi_dot: FloatArray | None = None  # (X,) dPhi/dt from moving targets and obstacles, if any
    obstacle_centres: FloatArray | None = None  # (E, 3) [m] the obstacle vertices evaluated
    goal_vertices: FloatArray | None = None  # (G, 3) [m] the world goal vertices evaluated

    @property
    def error(self) -> FloatArray:
        """Phi* - Phi (X,)."""
        return self.phi_star - self.phi

    @property
    def cost(self) -> float:
        """c_D = ||Phi* - Phi|| (Sec. II)."""
        return float(np.linalg.norm(self.phi_star - self.phi))

    def count(self, kind: str) -> int:
        """Number of active edges of ``kind``."""
        return sum(b.active_count for b in self.blocks if b.kind == kind)

    @property
    def size(self) -> int:
        """Number of active edges of every kind (the controlled part of X)."""
        return sum(b.active_count for b in self.blocks)

    def obstacle_pairs(self) -> tuple[IntArray, IntArray, IntArray]:
        """(row, robot point, obstacle slot) of each active obstacle edge."""
        obs = self.blocks[2]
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
        """Smallest surface distance [m] over obstacle edges (inf if none)."""
        d = self.blocks[2].distance
        return float(d.min()) if d.size else float("inf")


class RelativeDistanceSpace:
    """Vertices and edges of one robot's task; evaluates Phi, Phi* and J (Eq. 7, 9)."""

    def __init__(
        self,
        model: RobotModel,
        goals: tuple[GoalSpec, ...] | None = None,
        link_pairs: tuple[tuple[str, str], ...] | None = None,
        link_weight: float = 1.0,
        obstacle_k: float = 20.0,
        obstacle_influence: float = 0.3,
        obstacle_lookahead: float = 0.0,
        w_safe: float = 1.0,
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
        """Remove obstacle vertex ``key``; False if unknown."""
        return self.obstacles.remove(key)

    def evaluate(self, state: PointState) -> SpaceEvaluation:
        """Phi, Phi* and the Jacobian (Eq. 7, 9) at ``state``."""
        link = self.links.evaluate(state, self.link_targets) if self.links.a.size else self._empty_link
        goal = (
            self.goals.evaluate(state, self.world_goals, self.goal_velocities if self._goals_moving else None)
            if self.goals.point.size
            else self._empty_goal
        )
        centres, radii, velocities, w_safe = self.obstacles.arrays()
        obs = self.obstacle_edges.evaluate(state, centres, radii, velocities, w_safe, self.obstacles.norms())
        blocks = (link, goal, obs)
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
        phi_dot = None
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
        )


__all__ = [
    "KIND_GOAL",
    "KIND_LINK",
    "KIND_OBSTACLE",
    "Obstacle",
    "ObstacleSet",
    "RelativeDistanceSpace",
    "SpaceEvaluation",
]
