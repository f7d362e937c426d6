"""The scenario metrics of a read run (Figs. 8 and 10): tip error, orientation, clearance, motion.

:func:`summarise` measures a :class:`~reldist_ros.analysis.run.Run` (its series:
:mod:`reldist_ros.analysis.run`), over the ``joint_states`` samples from ``settle`` seconds
(the approach from home is skipped) to the end of the input, the last target or obstacle
message (what a recording holds after it depends only on how fast the system was stopped):

* **tip error** [mm]: mean and sd of ``|FK(p_tip) - v_tip|``;
* **orientation offset** [deg]: mean and sd of the angle between the tool axis and the
  desired axis (None when the robot file gives no ``report.axis_goal``);

and over the whole run up to the end of the input:

* **min clearance** [mm] of ``sim/clearance`` (PyBullet's robot-obstacle distance) and the
  number of its samples below zero (collision samples);
* **min arm-arm clearance** [mm] of ``sim/self_clearance`` (PyBullet's distance between the
  links of different self-collision groups: Baxter's two arms) and its samples below zero,
  when the run has that topic (None otherwise);
* **control rate** [Hz]: ``(n - 1) / (t_last - t_first)`` of the ``joint_commands`` stamps
  (sim time; a command re-sent with its stamp counts once), and the **duration** [s] from
  the first to the last ``joint_states`` stamp;

and the same **by phase** (:func:`phases`): before, during and after the obstacles (from the
first to the last sample at which one is present), with the largest tip error and orientation
offset of each phase, and how long after the obstacles left the tip took to come back below
1 mm for good;

and the **commanded motion** (:func:`motion_summary`, :mod:`reldist_ros.analysis.motion`) of
the ``joint_commands`` velocities up to the end of the input, and by the same phases: the peak
per-step acceleration [rad/s^2] and its joint, its ratio to the robot file's a_max, the 99th
percentile of |jerk| [rad/s^3], and reversals (a joint's acceleration from one half-wave to
the next of the other sign, both beyond 10 rad/s^2: chatter) per second, with the limits
(v_max, a_max, j_max). None when the commands carry no velocities.

Means and standard deviations are over samples, one per joint-state stamp (population sd,
ddof = 0); NaN and inf are given as None. A bag does not record the nodes' parameters: the
controller's (:func:`run_number`) are config/<robot>.yaml's, else the defaults.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.analysis.run import DEFAULT_WORLD_FRAME, Run, read_run
from reldist_ros.core.config import RobotSpec

FloatArray = npt.NDArray[np.float64]

DEFAULT_SETTLE = 1.0  # [s] samples before this (since the first joint state) are not measured
KEYS = (  # the figures of Figs. 8 and 10: every summary has them (and more)
    "tip_error_mm_mean",
    "tip_error_mm_sd",
    "orientation_deg_mean",
    "orientation_deg_sd",
    "min_clearance_mm",
    "collision_samples",
    "control_rate_hz",
    "duration_s",
)


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def summarise(run: Run, settle: float = DEFAULT_SETTLE) -> dict[str, Any]:
    """The metrics of a run (see the module docstring); NaN/inf are given as None."""
    s = run.series
    end = run.input_end
    after = (s.t >= settle) & (s.t <= end)
    tip = s.tip_error_mm[after]
    ori = s.orientation_deg[after]
    ori = ori[np.isfinite(ori)]
    clearance = s.clearance_mm[~np.isnan(s.clearance_mm) & (s.clearance_t <= end)]
    min_clearance = float(np.min(clearance)) if clearance.size else math.inf
    own = s.self_clearance_mm[~np.isnan(s.self_clearance_mm) & (s.self_clearance_t <= end)]
    command_t = s.command_t[s.command_t <= end]
    n_cmd = len(command_t)
    span = float(command_t[-1] - command_t[0]) if n_cmd >= 2 else 0.0
    rate: float | None = (n_cmd - 1) / span if span > 0 else (0.0 if n_cmd == 0 else None)
    out: dict[str, Any] = {
        "bag": str(run.bag),
        "robot": run.spec.name,
        "samples": int(np.count_nonzero(after)),
        "settle_s": float(settle),
        "tip_error_mm_mean": _finite_or_none(float(np.mean(tip))) if tip.size else None,
        "tip_error_mm_sd": _finite_or_none(float(np.std(tip))) if tip.size else None,
        "orientation_deg_mean": _finite_or_none(float(np.mean(ori))) if ori.size else None,
        "orientation_deg_sd": _finite_or_none(float(np.std(ori))) if ori.size else None,
        "min_clearance_mm": _finite_or_none(min_clearance),
        "collision_samples": int(np.count_nonzero(clearance < 0)),
        "min_self_clearance_mm": _finite_or_none(float(np.min(own))) if own.size else None,
        "self_collision_samples": int(np.count_nonzero(own < 0)),
        "control_rate_hz": rate,
        "duration_s": float(s.t[-1] - s.t[0]),
        "input_end_s": _finite_or_none(end),
        "refused_markers": run.refused_markers,
        "drive_faults": run.drive_faults,
        "phases": phases(run, settle),
    }
    out["motion"] = motion_summary(run, out["phases"])
    return out


PHASES = ("before", "during", "after")
RECOVERED_MM = 1.0  # [mm] "after": the tip is back once its error stays below this


def phases(run: Run, settle: float = DEFAULT_SETTLE) -> dict[str, Any] | None:
    """Metrics before, during and after the obstacles; None when no obstacle was ever present.

    "during" runs from the first to the last joint-state sample at which an obstacle is live
    (as the controller keeps it: until deleted, cleared, or older than its lifetime or the
    sim's obstacle_timeout), "before" and "after" are the rest up to the end of the
    input. Tip and orientation are measured from ``settle`` as for the whole run; clearance
    from the start, as for the whole run. "after" also gives ``recovered_s``: how long after
    the obstacle left the tip error came below RECOVERED_MM for good (None if it did not).
    """
    s = run.series
    end = run.input_end
    upto = s.t <= end
    live = run.obstacles.present(s.t) & upto
    if not live.any():
        return None
    t_on, t_off = float(s.t[live][0]), float(s.t[live][-1])
    windows = {
        "before": (-math.inf, t_on, False),  # [lo, hi) or [lo, hi]
        "during": (t_on, t_off, True),
        "after": (t_off, end, True),
    }
    out: dict[str, Any] = {"obstacle_from_s": t_on, "obstacle_to_s": t_off}
    for name, (lo, hi, closed) in windows.items():
        if name == "after":
            in_t, in_c = (s.t > lo) & (s.t <= hi), (s.clearance_t > lo) & (s.clearance_t <= hi)
        elif closed:
            in_t, in_c = (s.t >= lo) & (s.t <= hi), (s.clearance_t >= lo) & (s.clearance_t <= hi)
        else:
            in_t, in_c = (s.t >= lo) & (s.t < hi), (s.clearance_t >= lo) & (s.clearance_t < hi)
        measured = in_t & (s.t >= settle)
        tip = s.tip_error_mm[measured]
        ori = s.orientation_deg[measured]
        ori = ori[np.isfinite(ori)]
        clearance = s.clearance_mm[in_c & ~np.isnan(s.clearance_mm)]
        st = s.self_clearance_t
        in_s = (st > lo) & (st <= hi) if name == "after" else ((st >= lo) & (st <= hi if closed else st < hi))
        own = s.self_clearance_mm[in_s & ~np.isnan(s.self_clearance_mm)]
        row: dict[str, Any] = {
            "samples": int(np.count_nonzero(measured)),
            "tip_error_mm_mean": _finite_or_none(float(np.mean(tip))) if tip.size else None,
            "tip_error_mm_sd": _finite_or_none(float(np.std(tip))) if tip.size else None,
            "tip_error_mm_max": _finite_or_none(float(np.max(tip))) if tip.size else None,
            "orientation_deg_mean": _finite_or_none(float(np.mean(ori))) if ori.size else None,
            "orientation_deg_max": _finite_or_none(float(np.max(ori))) if ori.size else None,
            "min_clearance_mm": _finite_or_none(float(np.min(clearance))) if clearance.size else None,
            "collision_samples": int(np.count_nonzero(clearance < 0)),
            "min_self_clearance_mm": _finite_or_none(float(np.min(own))) if own.size else None,
        }
        if name == "after":
            row["recovered_s"] = None
            if tip.size:
                above = np.nonzero(tip >= RECOVERED_MM)[0]
                times = s.t[measured]
                if not above.size:
                    row["recovered_s"] = max(0.0, float(times[0]) - t_off)
                elif above[-1] + 1 < tip.size:
                    row["recovered_s"] = float(times[above[-1] + 1]) - t_off
        out[name] = row
    return out


def run_number(spec: RobotSpec, name: str) -> tuple[float, str]:
    """A numeric controller parameter of the run, and where its value comes from.

    A bag does not record the nodes' parameters: this is config/<robot>.yaml's value, else the
    parameter table's default (a ``-p`` override of the run is not known here).
    """
    from reldist_ros.core.params import CONTROLLER

    if name in spec.controller:
        return float(spec.controller[name]), f"config/{spec.name}.yaml"
    return CONTROLLER.number(name), "default"


def joint_limits(spec: RobotSpec) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(v_max [rad/s], a_max [rad/s^2], j_max [rad/s^3]) (nv,) of the robot file, command order."""
    from reldist_ros.core.robot import RobotModel

    model = RobotModel(spec)
    return model.v_max, model.a_max, model.j_max


def motion_summary(run: Run, ph: dict[str, Any] | None = None) -> dict[str, Any] | None:
    """The commanded motion (:func:`reldist_ros.analysis.motion.motion_metrics`) and the limits.

    Over the commands up to the end of the input (``run``), and by phase (``ph``, the output
    of :func:`phases`: before the obstacles, while present, after), each phase taking the
    commands stamped in it. The ratios are to the robot file's acceleration limits (a drive's;
    the controller's ``acceleration_scale`` lowers what it aims at, not them);
    ``drive_peak_ratio`` is the whole run's as the strict drive judges it (None where no
    answered state has velocities). None when the
    bag's joint_commands carry no velocities (or fewer than MIN_SAMPLES).
    """
    from reldist_ros.analysis.motion import MIN_SAMPLES, REVERSAL_STEP, drive_judged_ratios, motion_metrics
    from reldist_ros.core.params import SIM

    s = run.series
    upto = s.command_velocity_t <= run.input_end
    t, v = s.command_velocity_t[upto], s.command_velocity[upto]
    if t.size < MIN_SAMPLES:
        return None
    names = list(run.spec.joints)
    v_max, a_max, j_max = joint_limits(run.spec)
    scale, source = run_number(run.spec, "acceleration_scale")
    out: dict[str, Any] = {
        "joints": names,
        "v_max": v_max.tolist(),
        "a_max": a_max.tolist(),
        "j_max": j_max.tolist(),
        "acceleration_scale": float(scale),
        "acceleration_scale_source": source,
        "reversal_step": REVERSAL_STEP,
        "run": motion_metrics(t, v, a_max).as_dict(names),
        "drive_peak_ratio": None,
        "phases": None,
    }
    # As the strict drive judges the commands: a start-over after its own stop against the
    # joints' velocity (analysis/motion.py drive_judged_ratios), over the sim's control period.
    period = float(run.spec.sim.get("control_period", SIM.number("control_period")))
    answered = run.answered_velocity()[upto]
    judged = drive_judged_ratios(t, v, answered, period, a_max)
    if judged.size and not np.all(np.isnan(answered)):
        out["drive_peak_ratio"] = float(judged.max())
    if ph is not None:
        after = float(np.nextafter(ph["obstacle_to_s"], math.inf))  # "during" ends with its sample
        windows = {
            "before": (-math.inf, ph["obstacle_from_s"]),
            "during": (ph["obstacle_from_s"], after),
            "after": (after, math.inf),
        }
        found = motion_metrics(t, v, a_max, windows)
        out["phases"] = {k: None if m is None else m.as_dict(names) for k, m in found.items()}
    return out


def analyse(
    bag: str | Path,
    robot: str | RobotSpec | None = None,
    settle: float = DEFAULT_SETTLE,
    world_frame: str = DEFAULT_WORLD_FRAME,
) -> dict[str, Any]:
    """Metrics of one bag (:func:`summarise`): :data:`KEYS` and the rest of its keys."""
    return summarise(read_run(bag, robot, world_frame), settle)


def closest_approach(run: Run) -> tuple[int, str]:
    """Index of the joint state at the closest approach (min clearance), and what it is.

    The last sample when the run had no obstacle or no finite clearance.
    """
    s = run.series
    finite = np.isfinite(s.clearance_mm)
    if run.obstacles.ever and np.any(finite):
        t_min = float(s.clearance_t[finite][np.argmin(s.clearance_mm[finite])])
        i = int(np.searchsorted(s.t, t_min, side="right")) - 1
        return max(i, 0), "closest approach"
    return len(s.t) - 1, "last sample (no obstacle)"
