"""The metrics of bench runs, per run and aggregated per robot x law x speed x kind.

[mm] (the robot file's ``report.tip_goal``) while an obstacle is present (mean, max) and after
the last one left (mean), time [s] from the last obstacle leaving until the tip error stays
below 1 mm to the end (None: never), arm displacement [mm] (largest distance of any collision
point from where it was at the start); per robot x law x speed x kind: success rate over the
escapable cases, p5/p50 of the min clearance, means of the tip errors, median of the time back
and of the displacement.

The **commanded motion** of every run (:func:`motion_columns`, from
:func:`reldist_ros.analysis.motion.motion_metrics` on its command stream: in core mode every
step's dq at DT, led by the rest it starts from; in the system modes the recorded
``joint_commands`` velocities as ``report`` reads them, on their stamps): peak |a| / a_max (the
robot file's limits) and its joint, jerk p99 [rad/s^3], reversals per second of the worst
joint. In the system modes also that peak as the strict drive judges the commands
(``drive_accel_ratio``, :func:`reldist_ros.analysis.motion.drive_judged_ratios`: a command
the controller started over from the joints' velocity, where the joints did not follow the
last one (a contact, a hold), is judged against that velocity, as the sim's drive judges
it; the tables show it as "; drive X" where it differs) and the commands the sim's drive
refused (``drive_faults``: sim/status ``limit_faults``, recorded; the "refused" column).
Differencing the commands alone reads each such start-over as a step: 6.8-12.3 x a_max in
real-time pushes where the ball struck the arm, 1.00 as the drive judged. And whether the
**posture** came back (:func:`posture_error`: the largest |q - q_before|
[rad] AFTER after the last obstacle left, q_before the configuration just before the first
obstacle came within the controller's ``obstacle_influence``; back below POSTURE_TOL =
0.01 rad; not for ``drag``, whose target moves). Per row: the worst peak ratio, jerk p99 and
reversal rate over every run (escapable or not), postures back / measured and their median.
A third table gives every case and law: the oracle's verdict and clearance, the
counterfactual's first penetration, the law's clearance, motion, time back and posture.
``--laws qp off`` runs the counterfactual (avoidance ``none``) to the end as a law too.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.analysis.metrics import run_number
from reldist_ros.analysis.motion import MIN_SAMPLES, drive_judged_ratios, increasing, motion_metrics
from reldist_ros.bench.cases import AFTER
from reldist_ros.bench.core_run import Trace
from reldist_ros.bench.robot import Robot
from reldist_ros.bench.schedule import DT, Case

FloatArray = npt.NDArray[np.float64]

BACK_TOL = 1e-3  # [m] "back" = tip error below this
POSTURE_TOL = 0.01  # [rad] "posture back" = every joint this close to its configuration before
CHAIN_STAGES = ("stamp_to_receipt", "receipt_to_state", "state_to_command", "command_to_state", "total")


def metrics(
    t: FloatArray,
    tip_error: FloatArray,
    displacement: FloatArray,
    clearance_t: FloatArray,
    clearance: FloatArray,
    t_on: float,
    t_off: float,
) -> dict[str, Any]:
    """The metrics of one run (SI inputs, mm / s outputs; see the module docstring).

    ``during`` is t_on <= t < t_off, ``after`` is t >= t_off; ``back_s`` is the time from
    t_off to the first sample from which the tip error stays below BACK_TOL to the last sample
    (0 if it already does at t_off; None if the last sample is not below it).
    """
    during = (t >= t_on) & (t < t_off)
    after = t >= t_off
    tip_mm = 1e3 * tip_error
    back: float | None = None
    if np.any(after):
        ta, ea = t[after], tip_error[after]
        bad = np.flatnonzero(ea >= BACK_TOL)
        if bad.size == 0:
            back = 0.0
        elif bad[-1] < ea.size - 1:
            back = float(ta[bad[-1] + 1] - t_off)
    return {
        "success": bool(clearance.size and np.all(clearance > 0)),
        "min_clearance_mm": float(1e3 * np.min(clearance)) if clearance.size else None,
        "collision_samples": int(np.count_nonzero(clearance <= 0)),
        "tip_during_mm": float(np.mean(tip_mm[during])) if np.any(during) else None,
        "tip_during_max_mm": float(np.max(tip_mm[during])) if np.any(during) else None,
        "tip_after_mm": float(np.mean(tip_mm[after])) if np.any(after) else None,
        "back_s": back,
        "displacement_mm": float(1e3 * np.max(displacement)) if displacement.size else None,
    }


def motion_columns(
    t: FloatArray,
    v: FloatArray,
    a_max: FloatArray,
    joints: Sequence[str],
    measured: FloatArray | None = None,
) -> dict[str, Any]:
    """The commanded motion of a run (:func:`reldist_ros.analysis.motion.motion_metrics`).

    ``t`` (K,) [s], ``v`` (K, nv) [rad/s]: its command stream; ``a_max`` (nv,) the robot file's
    acceleration limits (a drive's), ``joints`` their names. Peak |a| / a_max and its joint,
    jerk p99 [rad/s^3], and the worst joint's reversals per second; None each when the stream
    has fewer than MIN_SAMPLES commands. With ``measured`` (K, nv) [rad/s], the velocity in
    the state each command answers (a system run), also ``drive_accel_ratio``: the peak of
    :func:`~reldist_ros.analysis.motion.drive_judged_ratios` (the commands as the strict
    drive judges them, a start-over after the drive's own stop against the joints' velocity);
    else None.
    """
    keys = ("peak_accel_ratio", "peak_accel_joint", "jerk_p99", "reversals_per_s", "reversal_joint")
    if v.ndim != 2 or increasing(t, v)[0].size < MIN_SAMPLES:
        return dict.fromkeys((*keys, "drive_accel_ratio"))
    m = motion_metrics(t, v, a_max)
    judged = None if measured is None else drive_judged_ratios(t, v, measured, DT, a_max)
    return {
        "peak_accel_ratio": m.peak_accel_ratio,
        "peak_accel_joint": joints[m.peak_accel_ratio_joint],
        "jerk_p99": m.jerk_p99,
        "reversals_per_s": m.reversal_rate,
        "reversal_joint": joints[m.reversal_rate_joint] if m.reversals_total else None,
        "drive_accel_ratio": None if judged is None or not judged.size else float(judged.max()),
    }


def posture_error(robot: Robot, case: Case, t: FloatArray, q: FloatArray) -> float | None:
    """The largest |q - q_before| over the joints [rad], AFTER after the last obstacle left.

    q_before: the configuration at the last sample before the first obstacle came within the
    controller's ``obstacle_influence`` of a collision sphere (sphere model, surface distance;
    the first sample if one already is). None where the target moves (``drag``: the posture
    follows the target, not the obstacle) and for a run that ends earlier (a counterfactual
    stopped at its collision).
    """
    if np.unique(case.target.points, axis=0).shape[0] > 1:
        return None
    end = case.t_off + AFTER
    if not t.size or t[-1] < end - 2 * DT:
        return None
    influence = run_number(robot.spec, "obstacle_influence")[0]
    radii = robot.model.radii[robot.collision]
    before = 0
    for k, tk in enumerate(t):
        _, centres, r, _ = case.obstacles_at(float(tk))
        if len(r):
            p = robot.model.compute(q[k]).positions[robot.collision]
            d = np.linalg.norm(p[:, None, :] - centres[None], axis=2) - radii[:, None] - r[None]
            if float(d.min()) < influence:
                break
        before = k
    k_end = int(np.searchsorted(t, end + 1e-9, side="right")) - 1
    return float(np.max(np.abs(q[k_end] - q[before])))


def trace_metrics(trace: Trace, case: Case, robot: Robot) -> dict[str, Any]:
    """:func:`metrics` of a run plus its commanded motion, posture, limit violations and wall time."""
    out = metrics(
        trace.t,
        trace.tip_error,
        trace.displacement,
        trace.clearance_t,
        trace.clearance,
        case.t_on,
        case.t_off,
    )
    out["self_clearance_mm"] = float(1e3 * trace.self_clearance.min()) if trace.self_clearance.size else None
    out |= motion_columns(
        trace.command_t,
        trace.command_velocity,
        robot.model.a_max,
        robot.spec.joints,
        trace.command_measured_velocity,
    )
    posture = posture_error(robot, case, trace.t, trace.q)
    out["posture_rad"] = posture
    out["posture_back"] = None if posture is None else posture < POSTURE_TOL
    out["violations"] = trace.violations
    out["accel_violations"] = trace.accel_violations
    out["wall_s"] = round(trace.wall_time, 2)
    return out


def percentile(values: Sequence[float], p: float, scale: float = 1.0) -> float | None:
    """The ``p``-th percentile of ``values`` times ``scale``; None for no values."""
    return float(np.percentile(values, p) * scale) if len(values) else None


def aggregate(results: Sequence[dict[str, Any]], laws: Sequence[str]) -> list[dict[str, Any]]:
    """Rows per robot x law x speed x kind (and per robot x law x speed over all kinds: kind 'all')."""
    rows = []
    groups: dict[tuple[str, str, float], list[dict[str, Any]]] = {}
    for r in results:
        groups.setdefault((r["robot"], r["kind"], r["speed"]), []).append(r)
        groups.setdefault((r["robot"], "all", r["speed"]), []).append(r)
    for (robot, kind, speed), cases in sorted(
        groups.items(), key=lambda x: (x[0][0], x[0][1] == "all", x[0][1], x[0][2])
    ):
        for law in laws:
            runs = [c for c in cases if law in c["laws"]]
            esc = [c["laws"][law] for c in runs if c["escapable"]]
            unesc = [c["laws"][law] for c in runs if not c["escapable"]]
            clearances = [m["min_clearance_mm"] for m in esc]
            backs = [m["back_s"] if m["back_s"] is not None else math.inf for m in esc]
            chain = {}
            for stage in CHAIN_STAGES:  # real time: the reaction chain over every run (escapable or not)
                values = [m.get(f"chain_{stage}_ms") for m in (c["laws"][law] for c in runs)]
                values = [x for x in values if x is not None]
                chain[f"chain_{stage}_p50_ms"] = percentile(values, 50)
                chain[f"chain_{stage}_p95_ms"] = percentile(values, 95)
            gaps = [m.get("command_gap_max_ms") for m in (c["laws"][law] for c in runs)]
            gaps = [x for x in gaps if x is not None]
            rates = [m["control_rate_hz"] for m in (c["laws"][law] for c in runs) if "control_rate_hz" in m]
            chain["command_gap_max_ms"] = max(gaps) if gaps else None
            chain["control_rate_hz_p50"] = percentile(rates, 50)
            every = [c["laws"][law] for c in runs]  # the commanded motion: every run, escapable or not
            postures = [m["posture_rad"] for m in every if m.get("posture_rad") is not None]
            motion = {
                "peak_accel_ratio_max": largest([m.get("peak_accel_ratio") for m in every]),
                "drive_accel_ratio_max": largest([m.get("drive_accel_ratio") for m in every]),
                "jerk_p99_max": largest([m.get("jerk_p99") for m in every]),
                "reversals_per_s_max": largest([m.get("reversals_per_s") for m in every]),
                "accel_violations": sum(m.get("accel_violations") or 0 for m in every),
                "posture_back": sum(x < POSTURE_TOL for x in postures),
                "posture_cases": len(postures),
                "posture_p50_rad": percentile(postures, 50),
            }
            rows.append(
                {
                    "robot": robot,
                    "kind": kind,
                    "speed": speed,
                    "law": law,
                    "cases": len(runs),
                    "escapable": len(esc),
                    "unescapable": len(unesc),
                    "successes": sum(m["success"] for m in esc),
                    "success_rate": (sum(m["success"] for m in esc) / len(esc)) if esc else None,
                    "min_clearance_p5_mm": percentile(clearances, 5),
                    "min_clearance_p50_mm": percentile(clearances, 50),
                    "tip_during_mm": _mean([m["tip_during_mm"] for m in esc]),
                    "tip_after_mm": _mean([m["tip_after_mm"] for m in esc]),
                    "back_s": float(np.median(backs)) if backs else None,
                    "not_back": sum(b == math.inf for b in backs),
                    "displacement_mm": percentile([m["displacement_mm"] for m in esc], 50),
                    "self_clearance_p50_mm": percentile(
                        [m["self_clearance_mm"] for m in esc if m.get("self_clearance_mm") is not None], 50
                    ),
                    "unescapable_min_clearance_p50_mm": percentile(
                        [m["min_clearance_mm"] for m in unesc], 50
                    ),
                }
                | chain
                | motion
            )
    return rows


def largest(values: Sequence[float | None]) -> float | None:
    """The largest of the values that are not None; None if there are none."""
    v = [x for x in values if x is not None]
    return max(v) if v else None


def _mean(values: Sequence[float | None]) -> float | None:
    v = [x for x in values if x is not None]
    return float(np.mean(v)) if v else None
