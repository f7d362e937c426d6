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
* :func:`scale_into_box`: the task step moved into the box along the line from the velocity
  the joints coast to (v + a dt), by one factor for all joints: the direction of the change
  is kept, never clipped joint by joint (the velocity limits' rule, one derivative down).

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


def _accel_bound(v: float, a: float, dt: float, cap: float, j: float) -> float:
    """The largest acceleration this period that keeps v + a dt + max(a, 0)^2 / 2J <= cap."""
    room = cap - v
    if room < 0.0:  # above the cap already: the acceleration that reaches it (negative)
        return room / dt
    # a^2 / 2J + a dt - room = 0, the positive root
    return j * (math.sqrt(dt * dt + 2.0 * room / j) - dt)


def velocity_box(
    q: FloatArray,
    v: FloatArray,
    a: FloatArray,
    dt: float,
    q_lower: FloatArray,
    q_upper: FloatArray,
    v_max: FloatArray,
    a_max: FloatArray,
    j_max: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """(lo, hi) (nv,) [rad/s]: the velocities a command may take ``dt`` after (q, v, a).

    ``v``, ``a`` are the last command's velocity and acceleration (the drive's state).
    Inside: |v'| <= v_max, |v' - v| <= A dt, |(v' - v)/dt - a| <= J dt, the braking caps of
    the module text, and q + v' dt inside the position limits.
    """
    nv = q.shape[0]
    lo, hi = np.empty(nv), np.empty(nv)
    for i in range(nv):
        lo[i], hi[i] = _joint_box(q[i], v[i], a[i], dt, q_lower[i], q_upper[i], v_max[i], a_max[i], j_max[i])
    return lo, hi


def _joint_box(
    q: float, v: float, a: float, dt: float, ql: float, qu: float, vm: float, am: float, jm: float
) -> tuple[float, float]:
    """velocity_box for one joint (the compiled twin in kernels.py is the same code)."""
    brake = BRAKE_FRACTION * am
    cap_hi = min(vm, math.sqrt(2.0 * brake * max(qu - q, 0.0)))
    cap_lo = min(vm, math.sqrt(2.0 * brake * max(q - ql, 0.0)))
    a_hi_v = _accel_bound(v, a, dt, cap_hi, jm)
    a_lo_v = -_accel_bound(-v, -a, dt, cap_lo, jm)
    a_hi = min(am, a + jm * dt, a_hi_v)
    a_lo = max(-am, a - jm * dt, a_lo_v)
    if a_lo > a_hi:  # the jerk limit cannot meet the caps: the caps and A win
        a_hi = min(am, a_hi_v)
        a_lo = max(-am, a_lo_v)
        if a_lo > a_hi:  # beyond a cap by more than A brakes in a period: full braking
            a_lo = a_hi = min(max(a_hi_v, -am), am) if v > 0 else max(min(a_lo_v, am), -am)
    lo, hi = v + a_lo * dt, v + a_hi * dt
    # The position limits within dt win over everything (never commanded outside them).
    p_hi, p_lo = (qu - q) / dt, (ql - q) / dt
    if p_lo > p_hi:
        p_lo = p_hi = 0.0
    hi = min(max(hi, p_lo), p_hi)
    lo = max(min(lo, p_hi), p_lo)
    if lo > hi:
        lo = hi
    return lo, hi


def scale_into_box(
    v: FloatArray, a: FloatArray, dt: float, target: FloatArray, lo: FloatArray, hi: FloatArray
) -> tuple[FloatArray, float]:
    """(the velocity in [lo, hi] nearest ``target`` along the line from the coast point, factor).

    The coast point c = v + a dt clipped into the box; the answer is c + s (target - c) with
    the largest s in [0, 1] inside the box (s = 1: the target itself).
    """
    c = np.minimum(np.maximum(v + a * dt, lo), hi)
    d = target - c
    s = 1.0
    for i in range(c.shape[0]):
        if d[i] > 0.0 and c[i] + d[i] > hi[i]:
            s = min(s, (hi[i] - c[i]) / d[i])
        elif d[i] < 0.0 and c[i] + d[i] < lo[i]:
            s = min(s, (lo[i] - c[i]) / d[i])
    s = max(s, 0.0)
    return np.minimum(np.maximum(c + s * d, lo), hi), s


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
