"""The ideal loop of the benches: the shipped stack (a core Session) with a perfect servo."""

from __future__ import annotations

import time
from collections.abc import Hashable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from reldist_ros.bench.clearance import CLEARANCE_CAP, SELF_EVERY, ClearanceMeter
from reldist_ros.bench.laws import make_law_session
from reldist_ros.bench.oracle import Oracle
from reldist_ros.bench.robot import Robot
from reldist_ros.bench.schedule import DT, Case
from reldist_ros.core.obstacles import ObstacleUpdate

FloatArray = npt.NDArray[np.float64]

ACCEL_TOLERANCE = 1e-6  # relative: a core step with |dv| / DT above a_max (1 + this) is counted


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


def tip_vertex(robot: Robot, case: Case, t: float, positions: FloatArray) -> FloatArray:
    """The tip goal's target vertex (3,) [m] at ``t``: its attached point, or the target's offset."""
    g = robot.tip_goal
    if g.attach is not None:
        return positions[robot.model.point_index(g.attach)]
    p, _ = case.target.at(t)
    return p + robot.rotation @ np.asarray(g.offset, dtype=float)


def run_core(
    robot: Robot,
    case: Case,
    law: str,
    *,
    oracle: bool = False,
    stop_on_collision: bool = False,
    fixed_cache: dict[int, float] | None = None,
    exact_clearance: bool = False,
) -> Trace:
    """Run ``case`` with ``law`` (or the oracle) in the ideal loop; PyBullet clearance every step.

    ``stop_on_collision``: end at the first penetrating step. ``fixed_cache``: the case's
    fixed-link clearances (see :class:`ClearanceMeter`). ``exact_clearance``: no shortcut.
    """
    t_wall = time.perf_counter()
    model, world = robot.model, robot.world
    session, informed = (None, False) if oracle else make_law_session(robot, law)
    chooser = Oracle(robot, case) if oracle else None
    meter = ClearanceMeter(robot, {} if fixed_cache is None else fixed_cache, exact_clearance)
    q = robot.home.copy()
    start = robot.state.positions[robot.collision]
    world.clear_obstacles()
    known: set[Hashable] = set()
    n_steps = round(case.duration / DT)
    ts, qs, tips, disp, clear, selfs = [], [], [], [], [], []
    commands = [np.zeros(model.nv)]  # the stream starts from rest
    violations = accel_violations = 0
    lo_v, hi_v = -model.v_max * (1 + 1e-9), model.v_max * (1 + 1e-9)
    dv_max = model.a_max * DT * (1 + ACCEL_TOLERANCE)  # (nv,) [rad/s] a step's largest change
    for k in range(n_steps + 1):
        t = k * DT
        keys, centres, radii, _ = case.obstacles_at(t)  # (velocities: the session estimates them)
        live = set(keys)
        for key in known - live:
            world.remove_obstacle(key)
        if keys:
            world.upsert_obstacles(keys, centres, radii)
        if session is not None:
            # As the node feeds it: stamped poses and markers (the session estimates their
            # velocities), then the state, answered by the command.
            t_ns = round(t * 1e9)
            p, _ = case.target.at(t)
            session.set_target(robot.target.name, p, robot.rotation, t_ns, t_ns)
            if informed:
                ups = [ObstacleUpdate("delete", key) for key in known - live]
                ups += [
                    ObstacleUpdate("upsert", key, tuple(c), float(r))
                    for key, c, r in zip(keys, centres, radii, strict=True)
                ]
                if ups:
                    session.apply_obstacles(ups, t_ns, t_ns)
            cmd = session.on_state(q, t_ns, t_ns, velocity=commands[-1])
            assert cmd is not None, "the session waits with its target given"
            positions = cmd.step.state.positions if cmd.step is not None else model.compute(q).positions
            dq, q_next = cmd.velocity, cmd.position
        else:
            assert chooser is not None
            state = model.compute(q)
            positions = state.positions
            dq = chooser.choose(q, state, t)
            q_next = np.clip(q + dq * DT, model.q_lower, model.q_upper)
        known = live
        d = meter.sample(k, q, positions, centres, radii)
        if robot.self_groups and k % SELF_EVERY == 0:
            world.reset(q)
            selfs.append(world.self_clearance(robot.self_groups, max_distance=CLEARANCE_CAP))
        ts.append(t)
        qs.append(q)
        clear.append(d)
        tips.append(float(np.linalg.norm(positions[robot.tip_point] - tip_vertex(robot, case, t, positions))))
        disp.append(float(np.max(np.linalg.norm(positions[robot.collision] - start, axis=1))))
        if np.any(np.abs(dq - commands[-1]) > dv_max):
            accel_violations += 1  # counted, not refused: the run goes on as commanded
        commands.append(np.array(dq, dtype=float))
        if not (
            np.all(np.isfinite(q_next))
            and np.all(q_next >= model.q_lower)
            and np.all(q_next <= model.q_upper)
            and np.all(dq >= lo_v)
            and np.all(dq <= hi_v)
        ):
            violations += 1
            q_next = q  # never integrate a bad command
        q = q_next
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
        violations=violations,
        wall_time=time.perf_counter() - t_wall,
        self_clearance=np.array(selfs),
        command_t=np.concatenate(([-DT], t_arr)),
        command_velocity=np.array(commands),
        accel_violations=accel_violations,
    )
