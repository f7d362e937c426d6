"""A push case in core mode: the law's Session (or the oracle) in the ideal loop.

PyBullet clearance every step (:class:`~reldist_ros.bench.clearance.ClearanceMeter`). Beside
the case's spheres, a stream of shapes (a scenario's cylinders: lwr_person's tracked person)
can be given: the world holds them every step, the session gets them as CYLINDER / CUBE markers
would bring them, every ``shape_every`` steps (the capture rate).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from reldist_ros.bench.clearance import CLEARANCE_CAP, SELF_EVERY, ClearanceMeter
from reldist_ros.bench.laws import make_law_session
from reldist_ros.bench.loop import Commander, IdealLoop
from reldist_ros.bench.oracle import Oracle, OracleCommand, OracleCommander
from reldist_ros.bench.robot import Robot
from reldist_ros.bench.schedule import DT, Case
from reldist_ros.core.config import quaternion_matrix
from reldist_ros.core.obstacles import ObstacleUpdate
from reldist_ros.core.session import Session
from reldist_ros.core.shapes import KIND_NAMES, ShapeSet, half_extents
from reldist_ros.scenarios.base import SceneShape

FloatArray = npt.NDArray[np.float64]
ShapeStream = Callable[[float], Mapping[Hashable, SceneShape]]  # t [s] -> the shapes by key


@dataclass
class Trace:
    """One run of a case, sampled at every control step."""

    t: FloatArray  # (N,) [s]
    q: FloatArray  # (N, nv) [rad]
    tip_error: FloatArray  # (N,) [m]
    displacement: FloatArray  # (N,) [m] largest distance of a collision point from its start
    clearance_t: FloatArray  # (K,) [s]
    clearance: FloatArray  # (K,) [m] PyBullet, < 0: penetration
    violations: int = 0  # commands that were non-finite or outside the velocity/position limits
    wall_time: float = 0.0  # [s]
    self_clearance: FloatArray = field(default_factory=lambda: np.zeros(0))  # [m] arm <-> arm, sampled
    # The command stream: stamps (K,) [s] and velocities (K, nv) [rad/s] (core: every step's dq,
    # led by the rest it starts from at -DT; system modes: the recorded joint_commands).
    command_t: FloatArray = field(default_factory=lambda: np.zeros(0))
    command_velocity: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    accel_violations: int | None = None  # core: steps with |dv| / DT > a_max (1 + 1e-6) on a joint
    # System modes: (K, nv) [rad/s] the measured velocity in the state each command answers
    # (the drive's reference after it stopped by itself; analysis/motion.py drive_judged_ratios)
    command_measured_velocity: FloatArray | None = None


def tip_vertex(robot: Robot, case: Case, t: float, positions: FloatArray) -> FloatArray:
    """The tip goal's target vertex (3,) [m] at ``t``: its attached point, or the target's offset."""
    g = robot.tip_goal
    if g.attach is not None:
        return positions[robot.model.point_index(g.attach)]
    p, _ = case.target.at(t)
    return p + robot.rotation @ np.asarray(g.offset, dtype=float)


class _Feed:
    """The loop's inputs of ``case``: the world's obstacles, and the session's as the node feeds it.

    Stamped poses and markers (the session estimates their velocities) before each state; the
    step's obstacle spheres stay in ``centres`` (E, 3), ``radii`` (E,) for the clearance, and
    the step's shapes of ``shapes`` in ``self.shapes`` (the session gets them every
    ``shape_every`` steps).
    """

    def __init__(
        self,
        robot: Robot,
        case: Case,
        session: Session | None,
        shapes: ShapeStream | None = None,
        shape_every: int = 1,
    ) -> None:
        """Feed ``session`` (None: only the world) with ``case`` (and ``shapes``) on ``robot``."""
        self.robot, self.case, self.session = robot, case, session
        self.known: set[Hashable] = set()
        self.centres, self.radii = np.zeros((0, 3)), np.zeros(0)
        self.stream, self.shape_every = shapes, shape_every
        self.shapes = ShapeSet()  # the step's shapes, as the world holds them
        self.sent: set[Hashable] = set()  # the shape keys the session holds

    def __call__(self, k: int, t: float, t_ns: int) -> None:
        """The inputs of the state at ``t`` [s] (``t_ns``)."""
        robot, session, known = self.robot, self.session, self.known
        keys, centres, radii, _ = self.case.obstacles_at(t)  # (velocities: the session estimates them)
        self.centres, self.radii = centres, radii
        live = set(keys)
        for key in known - live:
            robot.world.remove_obstacle(key)
        if keys:
            robot.world.upsert_obstacles(keys, centres, radii)
        if session is not None:
            p, _ = self.case.target.at(t)
            session.set_target(robot.target.name, p, robot.rotation, t_ns, t_ns)
            ups = [ObstacleUpdate("delete", key) for key in known - live]
            ups += [
                ObstacleUpdate("upsert", key, tuple(c), float(r))
                for key, c, r in zip(keys, centres, radii, strict=True)
            ]
            if ups:
                session.apply_obstacles(ups, t_ns, t_ns)
        self.known = live
        if self.stream is not None:
            self._shapes(k, t_ns, self.stream(t))

    def _shapes(self, k: int, t_ns: int, shapes: Mapping[Hashable, SceneShape]) -> None:
        """The step's shapes into the world and the meter's set; every shape_every steps the session's."""
        live = set(shapes)
        for key in set(self.shapes.keys) - live:
            self.robot.world.remove_obstacle(key)
            self.shapes.remove(key)
        for key, s in shapes.items():
            half = half_extents(KIND_NAMES[s.kind], s.size)
            self.robot.world.upsert_shape(key, s.kind, s.centre, s.orientation, tuple(half.tolist()))
            self.shapes.upsert(key, KIND_NAMES[s.kind], s.centre, quaternion_matrix(s.orientation), half, 1.0)
        if self.session is None or k % self.shape_every:
            return
        ups = [ObstacleUpdate("delete", key) for key in self.sent - live]
        ups += [
            ObstacleUpdate("upsert", key, s.centre, shape=s.kind, orientation=s.orientation, size=s.size)
            for key, s in shapes.items()
        ]
        if ups:
            self.session.apply_obstacles(ups, t_ns, t_ns)
        self.sent = live


def run_core(
    robot: Robot,
    case: Case,
    law: str,
    *,
    oracle: bool = False,
    stop_on_collision: bool = False,
    fixed_cache: dict[int, float] | None = None,
    exact_clearance: bool = False,
    shapes: ShapeStream | None = None,
    shape_every: int = 1,
) -> Trace:
    """Run ``case`` with ``law`` (or the oracle) in the ideal loop; PyBullet clearance every step.

    ``stop_on_collision``: end at the first penetrating step. ``fixed_cache``: the case's
    fixed-link clearances (see :class:`ClearanceMeter`). ``exact_clearance``: no shortcut.
    ``shapes``: a stream of shapes beside the case's spheres, given to the session every
    ``shape_every`` steps.
    """
    t_wall = time.perf_counter()
    model, world = robot.model, robot.world
    session = None if oracle else make_law_session(robot, law)
    commander: Commander = OracleCommander(Oracle(robot, case)) if session is None else session
    meter = ClearanceMeter(robot, {} if fixed_cache is None else fixed_cache, exact_clearance)
    start = robot.state.positions[robot.collision]
    world.clear_obstacles()
    loop = IdealLoop(commander, model, robot.home.copy(), DT, feed_velocity=True)
    ts, qs, tips, disp, clear, selfs = [], [], [], [], [], []
    feed = _Feed(robot, case, session, shapes, shape_every)
    for step in loop.run(range(round(case.duration / DT) + 1), feed):
        cmd, q, k, t = step.command, step.q, step.k, step.t
        assert cmd is not None, "the session waits with its target given"
        if isinstance(cmd, OracleCommand):
            positions = cmd.positions
        else:
            positions = cmd.step.state.positions if cmd.step is not None else model.compute(q).positions
        d = meter.sample(k, q, positions, feed.centres, feed.radii, shapes=feed.shapes)
        if robot.self_groups and k % SELF_EVERY == 0:
            world.reset(q)
            selfs.append(world.self_clearance(robot.self_groups, max_distance=CLEARANCE_CAP))
        ts.append(t)
        qs.append(q)
        clear.append(d)
        tips.append(float(np.linalg.norm(positions[robot.tip_point] - tip_vertex(robot, case, t, positions))))
        disp.append(float(np.max(np.linalg.norm(positions[robot.collision] - start, axis=1))))
        if stop_on_collision and d < 0:
            break
    world.clear_obstacles()
    t_arr = np.array(ts)
    return Trace(
        t=t_arr,
        q=np.array(qs),
        tip_error=np.array(tips),
        displacement=np.array(disp),
        clearance_t=t_arr.copy(),
        clearance=np.array(clear),
        violations=loop.refused,
        wall_time=time.perf_counter() - t_wall,
        self_clearance=np.array(selfs),
        command_t=np.concatenate(([-DT], t_arr)),
        command_velocity=np.array(loop.commands),
        accel_violations=loop.accel_violations,
    )
