"""The session's status: its mode in words, and the values the controller node publishes.

:meth:`reldist_ros.core.session.Session.status` assembles a :class:`SessionStatus` from these
pieces: the one-line message of the mode, the counters and dropped inputs, and the last
step's figures (cost, edges, goal errors, clearance, timing). ``reldist/status`` carries them
as they are, in this order.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from reldist_ros.core.command import Mode
from reldist_ros.core.controller import StepResult
from reldist_ros.core.space import EdgeKind, RelativeDistanceSpace

HOLDING_MODES = (Mode.STALE_INPUT, Mode.HOLDING_POSE, Mode.INITIAL_TARGET)  # "holding" in the status
MINIMUM_MODES = (Mode.LOCAL_MINIMUM, Mode.RECOVERING)  # "local_minimum" in the status


@dataclass(frozen=True)
class SessionStatus:
    """A snapshot of the session for diagnostics."""

    mode: Mode
    message: str
    values: dict[str, Any]


def mode_message(
    mode: Mode, missing: Sequence[str], have_state: bool, state_timeout: Any, fault: str, minimum: str
) -> str:
    """The one-line message of ``mode``.

    ``missing``: the targets not come yet; ``have_state``: a joint state came; ``minimum``:
    the local-minimum watch's message (in the MINIMUM_MODES).
    """
    if mode is Mode.WAITING:
        what = ([] if have_state else ["joint_states"]) + [f"target {m!r}" for m in missing]
        return f"waiting for {', '.join(what) or 'the next state'}"
    if mode is Mode.HOLDING_POSE:
        return f"holding the first measured pose until {', '.join(missing)} come(s); avoiding obstacles"
    if mode is Mode.INITIAL_TARGET:
        return f"at the robot file's initial target(s) until {', '.join(missing)} come(s); avoiding"
    if mode is Mode.STALE_INPUT:
        return f"stale input: no joint_states for more than {state_timeout} s: holding"
    if mode is Mode.FAULT:
        return f"fault: {fault}; zero velocity"
    if mode in MINIMUM_MODES:
        return minimum
    return "tracking"


def count_values(mode: Mode, obstacles: int, counters: Counter[str], drops: Counter[str]) -> dict[str, Any]:
    """The mode, the number of obstacles, whether holding, the counters and the dropped inputs."""
    values: dict[str, Any] = {
        "mode": mode.value,
        "obstacles": obstacles,
        "holding": mode in HOLDING_MODES,
    }
    values.update({f"count/{k}": v for k, v in sorted(counters.items())})
    values.update({f"dropped/{k}": v for k, v in sorted(drops.items())})
    values["dropped"] = sum(drops.values())
    return values


def step_values(
    r: StepResult,
    space: RelativeDistanceSpace,
    robot_vertices: int,
    tip_goal: int | None,
    task_goal: int | None,
    direct_error: Callable[[StepResult, int | None], float],
) -> dict[str, Any]:
    """The figures of step ``r``: cost, vertices and edges, goal errors, distances, scaling.

    ``robot_vertices``: the robot's points and goal vertices (the obstacles are added);
    ``direct_error``: a goal's error to its target's vertex (the local-minimum watch's).
    """
    ev = r.evaluation
    values: dict[str, Any] = {
        "cost": ev.cost,
        "vertices": robot_vertices + len(space.obstacles),
        "edges_link": ev.count(EdgeKind.LINK),
        "edges_goal": ev.count(EdgeKind.GOAL),
        "edges_obstacle": ev.count(EdgeKind.OBSTACLE),
        "goal_error_m": float(ev.goal_distances[tip_goal]) if tip_goal is not None else math.nan,
        # The obstacle edges' smallest distance, the lookahead included (below the
        # clearance while obstacles approach), and the present clearance beside it.
        "min_obstacle_distance_lookahead_m": ev.min_obstacle_distance,
        "clearance_m": space.clearance(r.state),
        "velocity_scaling": r.velocity_scaling,
        "clamped_joints": r.clamped_joints,
    }
    for name, d in zip(space.goal_names, ev.goal_distances, strict=True):
        values[f"goal_error_m/{name}"] = float(d)
    if tip_goal is not None:
        values["goal_error_m"] = direct_error(r, tip_goal)  # (the target's vertex)
    if task_goal is not None:
        values["local_minimum/goal_error_m"] = direct_error(r, None)
    return values


def step_time_values(step_times: deque[float]) -> dict[str, Any]:
    """Mean and largest controller step time [us] of ``step_times`` [s] (none if empty)."""
    if not step_times:
        return {}
    steps = np.array(step_times)
    return {"step_time_us": float(np.mean(steps) * 1e6), "step_time_us_max": float(np.max(steps) * 1e6)}
