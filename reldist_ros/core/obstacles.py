"""Obstacle vertices: the incremental planning structure (Eq. 14-18) and obstacle tracking.

:class:`ObstacleSet` holds the obstacle vertices p_e of a relative distance space in
contiguous buffers: obstacles are added, moved and removed at any step in O(1) (swap-remove
in preallocated buffers); adding one appends its row of w_safe entries to Phi* and leaves
the existing plan untouched (Eq. 16-18). No replanning happens anywhere.

:class:`ObstacleTracker` keeps what the inputs said about each obstacle over time (when it
was last refreshed, its marker lifetime, its previous centre and stamp) and turns it into
finite-difference velocities (from the messages' header stamps) and expiries. A cloud
sphere is matched to the previous cloud's by place, not by index (:func:`match_cloud`). The
controller's session and the simulated hardware share it, so both agree on which obstacles
exist.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from reldist_ros.core.exceptions import InvalidInput
from reldist_ros.core.inbox import on_input_clock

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
        c, r, v = self.checked(n, centres, radii, w_safe, velocities)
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
        c, r, v = self.checked(k, centres, radii, w_safe, velocities)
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

    def checked(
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

    def move(self, keys: list[Hashable], centres: FloatArray) -> None:
        """New centres (n, 3) of obstacles already in the set, radii and velocities kept.

        For the extrapolation between messages (ObstacleTracker.extrapolated); unknown keys
        are skipped.
        """
        found = [(i, slot) for i, k in enumerate(keys) if (slot := self._slot.get(k)) is not None]
        if not found:
            return
        rows = np.array([i for i, _ in found], dtype=np.intp)
        slots = np.array([slot for _, slot in found], dtype=np.intp)
        self._centres[slots] = centres[rows]
        self._version += 1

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


MAX_OBSTACLE_SPEED = 5.0  # [m/s] faster "motion" between two messages is a jump, not a velocity
MIN_VELOCITY_DT_NS = 1_000_000  # stamps closer than this give no finite difference
MAX_VELOCITY_DT_NS = 500_000_000  # ... nor stamps further apart (the obstacle was not tracked)
CLOCK_JUMP_NS = 500_000_000  # an input clock this far behind a refresh means a restarted clock
CLOUD_MAX_SPEED = 2.0  # [m/s] the cloud's matching gate (cloud_max_speed; ISO 13855's hand speed)
SAME_PLACE_M = 1e-6  # [m] a cloud sphere this close to one of the same stamp before is that one


@dataclass(frozen=True)
class ObstacleUpdate:
    """One validated obstacle operation (from a MarkerArray, see ``nodes.inputs``).

    ``shape`` "sphere" (the fast path: centre, radius), "box" or "cylinder" (centre,
    ``orientation``, ``size`` as the marker's scale: a box's edges, a cylinder's diameter x, y
    and height z; core/shapes.py) or "sphere_list" (``points``, each a sphere of ``radius``,
    keyed (ns, id, i): see :class:`SphereLists`).
    """

    action: str  # "upsert", "delete" or "clear"
    key: Hashable = None  # (ns, id)
    centre: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m], world frame
    radius: float = 0.0  # [m]
    lifetime: float = 0.0  # [s], 0 = until deleted or timed out
    shape: str = "sphere"
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)  # (x, y, z, w), world frame
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m] the marker's scale (box, cylinder)
    points: tuple[tuple[float, float, float], ...] = ()  # [m] world frame (sphere_list)
    warning: str = ""  # what was made of a marker that was not taken as it is (an ellipsoid enclosed)


class SphereLists:
    """The members of SPHERE_LIST markers: marker (ns, id) is the spheres (ns, id, i), i < n.

    The controller's session and the sim both keep one: a list sent again with fewer points
    loses the spheres past its end, a DELETE of the marker removes them all.
    """

    def __init__(self) -> None:
        """No lists."""
        self._sizes: dict[Hashable, int] = {}

    def members(self, key: Hashable, n: int) -> tuple[list[Hashable], list[Hashable]]:
        """(the keys of list ``key`` with ``n`` points, the keys of its spheres that are gone)."""
        old = self._sizes.get(key, 0)
        self._sizes[key] = n
        keys: list[Hashable] = [(*key, i) if isinstance(key, tuple) else (key, i) for i in range(max(n, old))]
        return keys[:n], keys[n:]

    def pop(self, key: Hashable) -> list[Hashable]:
        """The keys of every sphere of list ``key`` (none if it is not a list); it is forgotten."""
        n = self._sizes.pop(key, 0)
        return [(*key, i) if isinstance(key, tuple) else (key, i) for i in range(n)]

    def clear(self) -> None:
        """Forget every list."""
        self._sizes.clear()


def finite_difference(
    centres: FloatArray, previous: FloatArray, dt_ns: FloatArray, max_speed: float = MAX_OBSTACLE_SPEED
) -> FloatArray:
    """Velocities (n, 3) [m/s] from two sets of centres (n, 3) ``dt_ns`` (n,) apart.

    Zero where the stamps are too close or too far apart to tell a velocity, and where the
    implied speed is beyond ``max_speed`` (a jump: the obstacle was re-placed, not moved).
    """
    v = np.zeros_like(centres)
    ok = (dt_ns > MIN_VELOCITY_DT_NS) & (dt_ns <= MAX_VELOCITY_DT_NS)
    if ok.any():
        v[ok] = (centres[ok] - previous[ok]) / (dt_ns[ok, None] * 1e-9)
        fast = np.einsum("ni,ni->n", v, v) > max_speed * max_speed
        v[fast] = 0.0
    return v


def match_cloud(
    centres: FloatArray, reference: FloatArray, gate: float
) -> tuple[npt.NDArray[np.bool_], IntArray]:
    """Each of ``centres`` (n, 3) to its nearest of ``reference`` (m, 3) within ``gate`` [m].

    Returns (found (n,), the index into ``reference`` of each found one (found.sum(),)). A
    k-d tree (scipy's cKDTree): 400 spheres against 400 in 0.1 ms here, where numpy's
    (n, m) distances take 2.5 ms.
    """
    if not (centres.shape[0] and reference.shape[0]):
        return np.zeros(centres.shape[0], dtype=bool), np.zeros(0, dtype=np.intp)
    dist, j = cKDTree(reference).query(centres, distance_upper_bound=gate)
    found = np.isfinite(dist)
    return found, j[found].astype(np.intp)


class ObstacleTracker:
    """What the inputs said about each obstacle over time: velocities and expiry.

    For a keyed obstacle it keeps when it was last refreshed (on the caller's *input clock*,
    for expiry), its marker lifetime, and its previous centre with the time of that centre:
    the message's header stamp, or the input clock for an unstamped message. Velocities are
    finite differences between header stamps, so they do not depend on when a message
    happened to arrive; the same stamp twice (a publisher repeating itself while the clock
    stands still) keeps the velocity it had. An obstacle cloud (whole sets of spheres keyed
    by index) is kept as one block with one refresh time.

    An obstacle expires when its lifetime has passed since its last refresh, or when it was
    not refreshed for ``timeout_s`` (0 = never).
    """

    def __init__(self, timeout_s: float = 0.0, cloud_max_speed: float = CLOUD_MAX_SPEED) -> None:
        """A tracker whose obstacles expire after ``timeout_s`` [s] without a refresh (0 = never).

        ``cloud_max_speed`` [m/s]: the fastest a cloud sphere is matched across two clouds.
        """
        self.timeout_s = float(timeout_s)
        self.cloud_max_speed = float(cloud_max_speed)
        # key -> (refreshed [ns input clock], lifetime [ns] (0 = none), time of the centre [ns],
        #         centre (3,), velocity (3,), the centre's time on the input clock [ns])
        self._keyed: dict[Hashable, tuple[int, int, int, FloatArray, FloatArray, int]] = {}
        self._next_check_ns: int | None = None  # no keyed obstacle can expire before this
        # The cloud: refreshed [ns], time of the centres [ns], indices, centres, velocities.
        self._cloud: tuple[int, int, IntArray, FloatArray, FloatArray] | None = None

    def __len__(self) -> int:
        """Number of obstacles tracked (keyed ones and cloud spheres)."""
        return len(self._keyed) + (0 if self._cloud is None else int(self._cloud[2].shape[0]))

    def observe(
        self,
        keys: list[Hashable],
        centres: npt.ArrayLike,
        lifetimes_s: npt.ArrayLike,
        stamp_ns: int,
        now_ns: int,
    ) -> FloatArray:
        """Record ``keys`` at ``centres`` (n, 3); returns their velocities (n, 3) [m/s].

        ``stamp_ns`` is the message's header stamp (0 = unstamped: ``now_ns`` is used),
        ``now_ns`` the input clock (refresh time, for expiry).
        """
        c = np.asarray(centres, dtype=float).reshape(len(keys), 3)
        lifetimes = np.broadcast_to(np.asarray(lifetimes_s, dtype=float), (len(keys),))
        t = int(stamp_ns) if stamp_ns > 0 else int(now_ns)
        # (a stamp on another time line than the input clock, a bag's sim time replayed on the
        # wall clock or an unsynchronised capture PC, is carried on from the message's receipt)
        on_clock = on_input_clock(t, int(now_ns))
        velocities = np.zeros_like(c)
        known = [(i, p) for i, p in enumerate(map(self._keyed.get, keys)) if p is not None]
        if known:
            rows = [i for i, _ in known]
            prev_c = np.array([p[3] for _, p in known])
            dt = np.array([float(t - p[2]) for _, p in known])
            v = finite_difference(c[rows], prev_c, dt)
            same = dt == 0.0  # the same instant again: keep the velocity it had
            if same.any():
                v[same] = np.array([p[4] for (_, p), s in zip(known, same, strict=True) if s])
            velocities[rows] = v
        soonest = None
        for i, key in enumerate(keys):
            life_ns = round(float(lifetimes[i]) * 1e9) if lifetimes[i] > 0 else 0
            self._keyed[key] = (int(now_ns), life_ns, t, c[i].copy(), velocities[i].copy(), on_clock)
            limit = self._limit_ns(life_ns)
            if limit is not None:
                due = int(now_ns) + limit
                soonest = due if soonest is None else min(soonest, due)
        if soonest is not None and (self._next_check_ns is None or soonest < self._next_check_ns):
            self._next_check_ns = soonest
        return velocities

    def extrapolated(self, now_ns: int, horizon_ns: int) -> tuple[list[Hashable], FloatArray]:
        """(keys, centres (n, 3)) of the moving keyed obstacles carried on to ``now_ns``.

        Each from the centre of its last message by its velocity, for at most ``horizon_ns``
        past that message's time: a stream at 30-50 Hz otherwise jumps by v / rate at every
        message, and the safety layer's bounds jump with it (measured: lwr_s4's hand at 50 Hz
        in the ideal loop, the pen 8.3 mm off its target and 160 reversals of the joints'
        accelerations; carried on, as at 500 Hz). The message's time is its header stamp, or
        its receipt where the stamp is more than OTHER_TIME_LINE_NS from the input clock
        (another time line: carried on by the stamp's distance to the clock, every obstacle
        would be the horizon ahead of its message). Keys given in the order of the tracker.
        """
        keys: list[Hashable] = []
        rows: list[FloatArray] = []
        for key, (_, _, _, c, v, t) in self._keyed.items():
            ahead = min(now_ns - t, horizon_ns)
            if ahead > 0 and v.any():
                keys.append(key)
                rows.append(c + v * (ahead * 1e-9))
        return keys, np.array(rows).reshape(len(keys), 3)

    def observe_cloud(
        self, index: npt.ArrayLike, centres: npt.ArrayLike, stamp_ns: int, now_ns: int
    ) -> FloatArray:
        """Record a whole cloud (distinct ``index`` (n,), ``centres`` (n, 3)); returns velocities (n, 3).

        Each sphere's velocity is the finite difference to the sphere of the previous cloud it
        is matched to (:func:`match_cloud`): the one whose centre, carried on at its own
        velocity to this cloud's stamp, lies nearest, if within ``cloud_max_speed`` times the
        clouds' interval; zero without one (a new obstacle). The index plays no part: a
        pipeline may number its clusters afresh, in any order, in every frame. The same stamp
        again keeps the velocities of the spheres at the same places.
        """
        idx = np.asarray(index, dtype=np.intp).reshape(-1)
        c = np.asarray(centres, dtype=float).reshape(idx.shape[0], 3)
        t = int(stamp_ns) if stamp_ns > 0 else int(now_ns)
        velocities = np.zeros_like(c)
        if self._cloud is not None and idx.shape[0] and self._cloud[3].shape[0]:
            _, t_prev, _, prev_c, prev_v = self._cloud
            dt_ns = float(t - t_prev)
            if t == t_prev:  # the same instant again: a sphere where one was keeps its velocity
                found, j = match_cloud(c, prev_c, SAME_PLACE_M)
                velocities[found] = prev_v[j]
            elif MIN_VELOCITY_DT_NS < dt_ns <= MAX_VELOCITY_DT_NS:
                gate = self.cloud_max_speed * dt_ns * 1e-9
                found, j = match_cloud(c, prev_c + prev_v * (dt_ns * 1e-9), gate)
                velocities[found] = finite_difference(
                    c[found], prev_c[j], np.full(j.shape[0], dt_ns), self.cloud_max_speed
                )
        self._cloud = (int(now_ns), t, idx.copy(), c.copy(), velocities.copy())
        return velocities

    def forget(self, key: Hashable) -> None:
        """Stop tracking the keyed obstacle ``key`` (deleted)."""
        self._keyed.pop(key, None)

    def clear(self) -> None:
        """Stop tracking everything (DELETEALL)."""
        self._keyed.clear()
        self._cloud = None
        self._next_check_ns = None

    def expired(self, now_ns: int) -> tuple[list[Hashable], bool]:
        """(keyed obstacles that expired at ``now_ns``, whether the whole cloud expired); forgotten here.

        An input clock far behind a refresh (the clock restarted) restarts the ages from now.
        """
        gone: list[Hashable] = []
        nxt = self._next_check_ns
        if self._keyed and (nxt is None or now_ns >= nxt or now_ns < nxt - 10 * CLOCK_JUMP_NS):
            soonest = None
            for key, (refreshed, life_ns, t, c, v, on_clock) in list(self._keyed.items()):
                if now_ns < refreshed - CLOCK_JUMP_NS:
                    self._keyed[key] = (int(now_ns), life_ns, t, c, v, on_clock)
                    refreshed = int(now_ns)
                limit = self._limit_ns(life_ns)
                if limit is None:
                    continue
                if now_ns - refreshed > limit:
                    del self._keyed[key]
                    gone.append(key)
                else:
                    due = refreshed + limit
                    soonest = due if soonest is None else min(soonest, due)
            self._next_check_ns = soonest
        cloud_gone = False
        if self._cloud is not None and self.timeout_s > 0:
            refreshed = self._cloud[0]
            if now_ns < refreshed - CLOCK_JUMP_NS:
                self._cloud = (int(now_ns), *self._cloud[1:])
            elif now_ns - refreshed > round(self.timeout_s * 1e9):
                self._cloud = None
                cloud_gone = True
        return gone, cloud_gone

    def set_timeout(self, timeout_s: float) -> None:
        """Change the timeout; takes effect at the next :meth:`expired`."""
        self.timeout_s = float(timeout_s)
        self._next_check_ns = None  # rescan with the new limit

    def _limit_ns(self, life_ns: int) -> int | None:
        """[ns] how long an obstacle with this lifetime lives without a refresh (None = forever)."""
        timeout_ns = round(self.timeout_s * 1e9) if self.timeout_s > 0 else 0
        limits = [x for x in (life_ns, timeout_ns) if x > 0]
        return min(limits) if limits else None
