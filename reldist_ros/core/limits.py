"""Joint motion limits as data, and the velocity a command may take within one period.

A real drive (KUKA FRI, Franka FCI, Baxter's JTAS) faults on a command stream whose velocity,
acceleration or jerk leaves its limits, so the controller keeps every command inside them:

* **limits as data**: each robot file declares per-joint ``max_acceleration`` [rad/s^2] and
  ``max_jerk`` [rad/s^3] under ``joint_limits:`` in the layout of a MoveIt / ros2_control
  ``joint_limits.yaml`` (``has_*_limits`` / ``max_*`` per joint); a user's own
  ``joint_limits.yaml`` (parameter ``joint_limits_file``) overrides them joint by joint.
  ``max_velocity`` there may only lower the URDF's limit.
* **the box of one period** (:func:`velocity_box`): from the last commanded velocity v and
  acceleration a, the velocities reachable within ``dt`` with |a| <= A and |da/dt| <= J,
  that still leave room to stop: the velocity cap (v_max, and the speed from which the joint
  stops before its position limit at half its acceleration) is approached with an
  acceleration that the jerk limit can bring to zero in time (v + a^2 / 2J <= cap).
  Where the jerk limit and the caps conflict (after a fault, a lowered scale), the caps win;
  where the position limit and the acceleration limit conflict, the position limit wins.
* :func:`track_into_box`: the next velocity towards the task step, as a jerk-limited filter
  would take it (each joint's acceleration lands on the step once the jerk limit brings it
  to zero), inside the box; :func:`stoppable_scale` keeps a proportional step no faster than
  the arm can stop on the error it corrects.

Pure numpy; kernels.py has the compiled twin of both functions (test_kernels compares).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from reldist_ros.core.exceptions import ConfigError

FloatArray = npt.NDArray[np.float64]

BRAKE_FRACTION = (
    0.5  # the position-limit braking speed assumes this fraction of A (the rest: jerk ramps, task)
)
# The keys of a MoveIt / ros2_control joint_limits.yaml entry that reldist_ros reads.
LIMIT_KEYS = (
    "has_velocity_limits",
    "max_velocity",
    "has_acceleration_limits",
    "max_acceleration",
    "has_jerk_limits",
    "max_jerk",
    "has_position_limits",
    "min_position",
    "max_position",
    "has_effort_limits",
    "max_effort",
)


@dataclass(frozen=True)
class JointLimitSpec:
    """The declared limits of one joint (None: not declared here)."""

    max_velocity: float | None = None  # [rad/s] lowers the URDF's limit
    max_acceleration: float | None = None  # [rad/s^2]
    max_jerk: float | None = None  # [rad/s^3]


def parse_joint_limits(data: Any, joints: Sequence[str], where: str) -> dict[str, JointLimitSpec]:
    """The ``joint_limits:`` mapping of a robot file or a joint_limits.yaml, by joint name.

    MoveIt's layout: ``{joint: {has_acceleration_limits: true, max_acceleration: 10.0, ...}}``;
    ``has_X_limits: false`` leaves X undeclared. Unknown joints and keys are errors that name
    them; every value must be a finite number > 0.
    """
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a mapping joint: {{max_acceleration: ..., max_jerk: ...}}")
    out: dict[str, JointLimitSpec] = {}
    for joint, entry in data.items():
        at = f"{where}.{joint}"
        if joint not in joints:
            raise ConfigError(f"{at}: {joint!r} is not one of the controlled joints {list(joints)}")
        if not isinstance(entry, Mapping):
            raise ConfigError(f"{at}: expected a mapping of limits, got {entry!r}")
        unknown = sorted(set(entry) - set(LIMIT_KEYS))
        if unknown:
            raise ConfigError(f"{at}: unknown keys {unknown}; known: {list(LIMIT_KEYS)}")
        values: dict[str, float | None] = {}
        for kind in ("velocity", "acceleration", "jerk"):
            key = f"max_{kind}"
            has = entry.get(f"has_{kind}_limits", key in entry)
            if not isinstance(has, bool):
                raise ConfigError(f"{at}.has_{kind}_limits: expected true or false, got {has!r}")
            if not has or key not in entry:
                values[key] = None
                continue
            v = entry[key]
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"{at}.{key}: expected a finite number > 0, got {v!r}")
            values[key] = float(v)
        out[str(joint)] = JointLimitSpec(**values)
    return out


def load_joint_limits_file(path: str | Path, joints: Sequence[str]) -> dict[str, JointLimitSpec]:
    """A MoveIt-style joint_limits.yaml (top-level ``joint_limits:``), by joint name.

    Entries of joints that are not controlled (a gripper, another arm) are skipped.
    """
    p = Path(path)
    try:
        with p.open() as f:
            data = yaml.safe_load(f)
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"joint_limits_file={str(path)!r}: cannot read it ({exc})") from None
    if not isinstance(data, Mapping) or not isinstance(data.get("joint_limits"), Mapping):
        raise ConfigError(f"joint_limits_file={str(path)!r}: expected a top-level 'joint_limits:' mapping")
    mine = {k: v for k, v in data["joint_limits"].items() if k in joints}
    return parse_joint_limits(mine, joints, f"{path}: joint_limits")


def merged_limits(
    base: Mapping[str, JointLimitSpec], override: Mapping[str, JointLimitSpec]
) -> dict[str, JointLimitSpec]:
    """``base`` with each declared value of ``override`` in its place."""
    out = dict(base)
    for joint, o in override.items():
        b = out.get(joint, JointLimitSpec())
        out[joint] = JointLimitSpec(
            o.max_velocity if o.max_velocity is not None else b.max_velocity,
            o.max_acceleration if o.max_acceleration is not None else b.max_acceleration,
            o.max_jerk if o.max_jerk is not None else b.max_jerk,
        )
    return out


def limit_arrays(
    limits: Mapping[str, JointLimitSpec], joints: Sequence[str], urdf_velocity: FloatArray, where: str
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(v_max, a_max, j_max) (nv,) in ``joints`` order; ConfigError naming a joint without one.

    v_max is the URDF's, lowered where ``max_velocity`` is declared.
    """
    v_max = np.array(urdf_velocity, dtype=float)
    a_max, j_max = np.empty(len(joints)), np.empty(len(joints))
    for i, joint in enumerate(joints):
        spec = limits.get(joint, JointLimitSpec())
        if spec.max_acceleration is None or spec.max_jerk is None:
            raise ConfigError(
                f"{where}: joint {joint!r} declares no "
                + ("max_acceleration" if spec.max_acceleration is None else "max_jerk")
                + " (robot file joint_limits:, or joint_limits_file)"
            )
        a_max[i], j_max[i] = spec.max_acceleration, spec.max_jerk
        if spec.max_velocity is not None:
            v_max[i] = min(v_max[i], spec.max_velocity)
    return v_max, a_max, j_max


def accel_bound(v: FloatArray, dt: float, cap: FloatArray, j_max: FloatArray) -> FloatArray:
    """The largest accelerations this period that keep v + a dt + max(a, 0)^2 / 2J <= cap.

    Above the cap already: the (negative) acceleration that reaches it within dt. Else the
    positive root of a^2 / 2J + a dt - (cap - v) = 0.
    """
    room = cap - v
    root = j_max * (np.sqrt(dt * dt + 2.0 * np.maximum(room, 0.0) / j_max) - dt)
    return np.where(room < 0.0, room / dt, root)


def velocity_box(
    q: FloatArray,
    v: FloatArray,
    a: FloatArray,
    dt: float,
    dt_pos: float,
    q_lower: FloatArray,
    q_upper: FloatArray,
    v_max: FloatArray,
    a_max: FloatArray,
    j_max: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """(lo, hi) (nv,) [rad/s]: the velocities a command may take ``dt`` after (q, v, a).

    ``v``, ``a`` are the last command's velocity and acceleration (the drive's state), ``dt``
    the time since it [s], ``dt_pos`` the period the command is held for (q + v' dt_pos must
    stay inside the position limits). Inside: |v'| <= v_max, |v' - v| <= A dt,
    |(v' - v)/dt - a| <= J dt, and the braking caps of the module text. safety.compiled_qp.motion_box
    is the compiled twin.
    """
    brake = BRAKE_FRACTION * a_max
    cap_hi = np.minimum(v_max, np.sqrt(2.0 * brake * np.maximum(q_upper - q, 0.0)))
    cap_lo = np.minimum(v_max, np.sqrt(2.0 * brake * np.maximum(q - q_lower, 0.0)))
    a_hi_v = accel_bound(v, dt, cap_hi, j_max)
    a_lo_v = -accel_bound(-v, dt, cap_lo, j_max)
    a_hi = np.minimum(np.minimum(a_max, a + j_max * dt), a_hi_v)
    a_lo = np.maximum(np.maximum(-a_max, a - j_max * dt), a_lo_v)
    jerk_conflict = a_lo > a_hi  # the jerk limit cannot meet the caps: the caps and A win
    a_hi = np.where(jerk_conflict, np.minimum(a_max, a_hi_v), a_hi)
    a_lo = np.where(jerk_conflict, np.maximum(-a_max, a_lo_v), a_lo)
    # Beyond a cap by more than A brakes in a period: full braking towards it.
    brake_now = np.where(v > 0.0, np.maximum(a_hi_v, -a_max), np.minimum(a_lo_v, a_max))
    over = a_lo > a_hi
    a_hi = np.where(over, brake_now, a_hi)
    a_lo = np.where(over, brake_now, a_lo)
    lo, hi = v + a_lo * dt, v + a_hi * dt
    # The position limits within dt_pos win over the acceleration limits (never commanded
    # outside them); a joint already beyond one goes back at most at its velocity limit.
    p_hi = np.maximum((q_upper - q) / dt_pos, -v_max)
    p_lo = np.minimum((q_lower - q) / dt_pos, v_max)
    hi = np.minimum(np.maximum(hi, p_lo), p_hi)
    lo = np.maximum(np.minimum(lo, p_hi), p_lo)
    return np.minimum(lo, hi), hi


def stoppable_scale(dq: FloatArray, gain: float, a_max: FloatArray) -> float:
    """The factor <= 1 that keeps a proportional step within what the arm can stop on.

    ``gain``: dq / gain is the joint error the step corrects (a step the velocity limits
    scaled by s: gain * s).

    A step dq = K e towards a joint error e asks, as e shrinks, for the deceleration
    K |dq|: above |dq| = A / K a proportional law overshoots an acceleration-limited arm (and
    the overshoot grows: the cycle diverges). The square-root law of time-optimal stopping
    caps each joint's speed at sqrt(2 f A |e|), |e| = |dq| / K, f = BRAKE_FRACTION: linear
    near the goal, the speed the arm can still brake from further out. One factor for all
    joints keeps the direction.
    """
    speed = np.abs(dq)
    allowed = np.sqrt(2.0 * BRAKE_FRACTION * a_max * speed / gain)
    over = speed > allowed
    if not over.any():
        return 1.0
    return float(np.min(allowed[over] / speed[over]))


def track_into_box(
    v: FloatArray,
    target: FloatArray,
    dt: float,
    j_max: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
) -> tuple[FloatArray, float]:
    """(the next velocity towards ``target`` inside [lo, hi], the fraction f of the change taken).

    Each joint i may take the acceleration a_i that reaches ``target`` once the jerk limit has
    brought it back to zero, v + a dt + a |a| / 2J = target (one period of a time-optimal
    jerk-limited profile), inside the box: a fraction f_i of its change target_i - v_i. The
    command is v + f (target - v) with f = min_i f_i <= 1 over the joints with f_i > 0, then
    the box: one factor for all joints keeps the direction of the change (a null-space motion
    stays in the null space), and no joint takes more than it can shed in time. A joint whose
    box allows no progress at all (f_i <= 0: held at a position limit) is clipped, not
    followed: it would freeze the whole arm. Clipping the target into the
    box joint by joint (greedy) overshoots: a joint builds up acceleration it cannot shed and
    the stream oscillates around the target (measured: +-0.06 rad/s every 10 periods at
    rest on the LWR, the pen circling 1 mm off its goal). safety.compiled_qp.motion_box is the twin.
    """
    want = target - v
    a = np.sign(want) * j_max * (np.sqrt(dt * dt + 2.0 * np.abs(want) / j_max) - dt)
    reach = np.minimum(np.maximum(v + a * dt, lo), hi)
    moving = np.abs(want) > 1e-12
    fractions = (reach - v)[moving] / want[moving]
    free = fractions > 0.0  # a joint its box stops (at a position limit) is clipped, not followed
    f = float(min(np.min(fractions[free]), 1.0)) if free.any() else (0.0 if moving.any() else 1.0)
    return np.minimum(np.maximum(v + f * want, lo), hi), f


# --- The drive's side: what a strict drive (KUKA FRI) refuses -----------------------------
VELOCITY_TOLERANCE = 1e-6  # relative
ACCELERATION_TOLERANCE = 0.01  # relative, plus ACCELERATION_FLOOR
ACCELERATION_FLOOR = 1e-9  # [rad/s^2]
STEP_TOLERANCE = 0.05  # relative, plus STEP_FLOOR
STEP_FLOOR = 1e-4  # [rad]


@dataclass(frozen=True)
class CommandFault:
    """Why a drive refuses a command: ``joint`` (index) has ``kind`` = ``value`` above ``limit``."""

    joint: int
    kind: str  # "velocity" [rad/s], "acceleration" [rad/s^2] or "position step" [rad]
    value: float
    limit: float


def command_fault(
    position: FloatArray,
    velocity: FloatArray,
    previous_velocity: FloatArray,
    dt: float,
    measured: FloatArray,
    period: float,
    v_max: FloatArray,
    a_max: FloatArray,
) -> CommandFault | None:
    """The first limit a command breaks, as a strict drive judges it; None if it keeps them all.

    ``position``, ``velocity`` (nv,): the command; ``previous_velocity`` the velocity of the
    last command accepted (or the measured one after a start, a hold or a fault), ``dt`` [s]
    the time between the two (> 0); ``measured`` (nv,) the joints' position now; ``period``
    the control period. Refused: |velocity| > v_max (relative tolerance 1e-6), |velocity -
    previous_velocity| / dt > a_max (1 % + 1e-9), |position - measured| > v_max period
    (5 % + 0.1 mrad). The jerk limit is not judged (a drive filters it; the controller keeps it).
    """
    speed = np.abs(velocity)
    bad = np.flatnonzero(speed > v_max * (1.0 + VELOCITY_TOLERANCE))
    if bad.size:
        i = int(bad[0])
        return CommandFault(i, "velocity", float(velocity[i]), float(v_max[i]))
    accel = np.abs(velocity - previous_velocity) / dt
    bad = np.flatnonzero(accel > a_max * (1.0 + ACCELERATION_TOLERANCE) + ACCELERATION_FLOOR)
    if bad.size:
        i = int(bad[0])
        return CommandFault(i, "acceleration", float(accel[i]), float(a_max[i]))
    step = np.abs(position - measured)
    reach = v_max * period * (1.0 + STEP_TOLERANCE) + STEP_FLOOR
    bad = np.flatnonzero(step > reach)
    if bad.size:
        i = int(bad[0])
        return CommandFault(i, "position step", float(step[i]), float(reach[i]))
    return None
