"""The targets' poses: their velocities from header stamps, extrapolation, stopped targets.

A :class:`TargetTracker` keeps the latest pose of each target of the robot file and says
where each one is now; :func:`target_velocity` is the finite difference of two stamped
poses. A :class:`TargetPlacement` places the goal vertices there, and before a target's
first pose where ``initial_target`` says (the first state's pose, or the robot file's).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from reldist_ros.core.config import RobotSpec, quaternion_matrix
from reldist_ros.core.inbox import on_input_clock
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.space import RelativeDistanceSpace

FloatArray = npt.NDArray[np.float64]
# (name, position, rotation, velocity, angular velocity) of a target to place
Pose = tuple[str, FloatArray, FloatArray, FloatArray, FloatArray]

EXTRAPOLATE_NS = 100_000_000  # move a moving target (or obstacle) on by its velocity for at most this long
TARGET_STILL_NS = 250_000_000  # a target not updated for this long is taken as standing still
MAX_TARGET_SPEED = 3.0  # [m/s] faster "motion" between two messages is a jump, not a velocity
MAX_TARGET_RATE = 10.0  # [rad/s]


def target_velocity(
    before: tuple[int, FloatArray, FloatArray] | None, now: tuple[int, FloatArray, FloatArray]
) -> tuple[FloatArray, FloatArray]:
    """Linear [m/s] and angular [rad/s] velocity between two stamped poses (t_ns, p, R).

    Zero when there is no earlier pose, the stamps are too close or too far apart, or the
    implied speed is beyond what a tracked object does (a jump).
    """
    zero = np.zeros(3)
    if before is None:
        return zero, zero
    dt = (now[0] - before[0]) * 1e-9
    if not 1e-3 < dt <= 0.5:
        return zero, zero
    v = (now[1] - before[1]) / dt
    r_rel = now[2] @ before[2].T
    w = 0.5 * np.array([r_rel[2, 1] - r_rel[1, 2], r_rel[0, 2] - r_rel[2, 0], r_rel[1, 0] - r_rel[0, 1]]) / dt
    if np.linalg.norm(v) > MAX_TARGET_SPEED or np.linalg.norm(w) > MAX_TARGET_RATE:
        return zero, zero
    return v, w


@dataclass
class _Target:
    t_ns: int  # time of the pose: its header stamp, or the input clock if unstamped
    position: FloatArray  # (3,) [m]
    rotation: FloatArray  # (3, 3)
    velocity: FloatArray  # (3,) [m/s]
    angular_velocity: FloatArray  # (3,) [rad/s]
    received_ns: int  # input clock when it came
    placed: bool = False  # the space holds this pose (a still target needs no new placement)


class TargetTracker:
    """The latest pose of each target, its velocity, and where it is now.

    A target's velocity is the finite difference of its last two poses by header stamp (the
    same stamp twice keeps the velocity). Between messages a moving target is extrapolated
    by its velocity for at most EXTRAPOLATE_NS; one not updated for TARGET_STILL_NS is taken
    as standing still.
    """

    def __init__(self, names: Iterable[str]) -> None:
        """A tracker of the targets called ``names``."""
        self.names = tuple(names)
        self._targets: dict[str, _Target] = {}

    @property
    def missing(self) -> list[str]:
        """The targets that have not come yet."""
        return [n for n in self.names if n not in self._targets]

    def update(
        self, name: str, position: FloatArray, rotation: FloatArray, stamp_ns: int, now_ns: int
    ) -> None:
        """Record a pose of target ``name`` (stamp 0 = unstamped: ``now_ns`` is its time)."""
        t_ns = stamp_ns if stamp_ns > 0 else now_ns
        last = self._targets.get(name)
        if last is not None and stamp_ns > 0 and last.t_ns == stamp_ns:
            v, w = last.velocity, last.angular_velocity  # the same instant again
        else:
            before = None if last is None else (last.t_ns, last.position, last.rotation)
            v, w = target_velocity(before, (t_ns, position, rotation))
        self._targets[name] = _Target(t_ns, position, rotation, v, w, now_ns)

    def poses(self, now_ns: int) -> list[Pose]:
        """(name, position, rotation, velocity, angular velocity) at ``now_ns`` of the targets to place.

        Those are the moving ones (extrapolated) and those whose pose or velocity changed since
        the last call; a target standing still is returned once (placing it costs ~14 us a step).
        """
        out = []
        for name, tg in self._targets.items():
            stopped = now_ns - tg.received_ns > TARGET_STILL_NS  # no longer published: standing still
            if stopped and (tg.velocity.any() or tg.angular_velocity.any()):
                tg.velocity, tg.angular_velocity = np.zeros(3), np.zeros(3)
                tg.placed = False
            moving = bool(tg.velocity.any())
            if tg.placed and not moving:
                continue
            p = tg.position
            # (a stamp on another time line than the input clock: carried on from its receipt)
            ahead = now_ns - on_input_clock(tg.t_ns, tg.received_ns)
            if 0 < ahead <= EXTRAPOLATE_NS and moving:
                p = p + tg.velocity * (ahead * 1e-9)
            out.append((name, p, tg.rotation, tg.velocity, tg.angular_velocity))
            tg.placed = not moving
        return out

    def restart(self) -> None:
        """Forget the poses' times (the clock restarted): velocities start from zero again."""
        for tg in self._targets.values():
            tg.velocity, tg.angular_velocity = np.zeros(3), np.zeros(3)
            tg.t_ns = tg.received_ns = -(10**18)
            tg.placed = False


class TargetPlacement:
    """The goal vertices of ``space`` where the ``tracker``'s targets are (or their initial targets)."""

    def __init__(
        self, space: RelativeDistanceSpace, spec: RobotSpec, model: RobotModel, tracker: TargetTracker
    ) -> None:
        """Placement of ``tracker``'s targets (of ``spec``) into ``space``."""
        self.space = space
        self.spec = spec
        self.model = model
        self.tracker = tracker
        self._held_pose_set = False

    def place(self, q: FloatArray, now: int, how: str) -> tuple[list[str], list[Pose]] | None:
        """Place the goal vertices at input clock ``now`` [ns]: (the targets missing, the poses placed).

        ``how``: ``initial_target``, for the targets not come yet; None with "wait" (nothing
        to command while one is missing).
        """
        missing = self.tracker.missing
        if missing:
            if how == "wait":
                return None
            if not self._held_pose_set:  # once: later targets replace it target by target
                self._place_initial_targets(q, str(how), missing)
                self._held_pose_set = True
        poses = self.tracker.poses(now)
        for name, p, rot, v, w in poses:
            self.space.set_target_pose(name, p, rot, velocity=v, angular_velocity=w)
        return missing, poses

    def _place_initial_targets(self, q: FloatArray, how: str, names: list[str]) -> None:
        if how == "robot_file":
            for name in names:
                t = self.spec.target(name)
                self.space.set_target_pose(name, t.position, quaternion_matrix(t.orientation))
            return
        state = self.model.compute(q)  # "current": every goal of these targets where its point is
        for i, g in enumerate(self.space.goal_specs):
            if g.target in names:
                self.space.set_goal(g.name, state.positions[self.space.goals.point[i]])
