"""Commanded joint motion: per-step accelerations and jerks of a command stream, and chatter.

A controller's command stream is a series of stamps ``t`` (K,) [s] and commanded joint
velocities ``v`` (K, nv) [rad/s] (the ``velocity`` of each ``joint_commands`` message, in
command order). Its derivatives are taken step by step, as a drive receives them:

* **acceleration** of step k: ``a_k = (v_k - v_{k-1}) / (t_k - t_{k-1})`` [rad/s^2], at the
  step's mid-time ``m_k = (t_{k-1} + t_k) / 2``: (K - 1, nv);
* **jerk**: the differences of a over those mid-times, ``(a_k - a_{k-1}) / (m_k - m_{k-1})``
  [rad/s^3], at the mid-times of the mid-times: (K - 2, nv);
* a **reversal** of a joint: its acceleration goes from one half-wave (a run of one sign)
  to the next of the other sign, both reaching ``|a| > REVERSAL_STEP`` (10 rad/s^2).
  Chatter (a command alternating between two answers, every period or, jerk-limited, every
  few) reverses at every half-wave; a smooth command and a single step never do.

A sample whose stamp is not after the last one kept (a command re-sent with its stamp, a
stamp going back) is skipped, so every step has dt > 0. Non-finite stamps or velocities are
refused with :class:`MotionDataError` naming the row, never dropped silently.

:func:`drive_judged_ratios` judges each step as a strict drive does, against the last command
or, where the drive stopped by itself, the measured velocity. :func:`motion_metrics`
summarises a stream, or each named phase of it, as a frozen
:class:`MotionMetrics`: the peak |a| and its joint, peak |a| / a_max per joint and the worst
ratio, the 99th percentile of |jerk| over all joints, and reversals per joint and per second.
numpy only: the report and the benchmarks call it on arrays.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, overload

import numpy as np
import numpy.typing as npt

from reldist_ros.core.exceptions import ReldistError

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

REVERSAL_STEP = 10.0  # [rad/s^2] both steps of a reversal have |a| above this
JERK_PERCENTILE = 99.0  # jerk_p99: this percentile of |jerk| over all steps and joints
MIN_SAMPLES = 3  # commands with increasing stamps a stream (or a phase) needs: one jerk

# Named time intervals [lo, hi) [s] on the stamps' time line, e.g. {"during": (2.0, 11.0)}.
Phases = Mapping[str, tuple[float, float]]


class MotionDataError(ReldistError, ValueError):
    """A command stream cannot be analysed (names the bad row, shape or value)."""


@dataclass(frozen=True)
class MotionMetrics:
    """The commanded motion of one stream or phase; joints are columns of ``v``."""

    samples: int  # commands used (stamps strictly increasing)
    duration_s: float  # [s] first to last of them
    peak_accel: float  # [rad/s^2] max |a| over all steps and joints
    peak_accel_joint: int  # the joint of peak_accel
    peak_accel_t: float  # [s] mid-time of the step of peak_accel
    accel_ratio: tuple[float, ...]  # (nv,) per joint: max |a_j| / a_max_j (> 1: limit broken)
    peak_accel_ratio: float  # max of accel_ratio
    peak_accel_ratio_joint: int  # its joint
    jerk_p99: float  # [rad/s^3] JERK_PERCENTILE of |jerk| over all steps and joints
    jerk_max: float  # [rad/s^3] max |jerk|
    reversals: tuple[int, ...]  # (nv,) reversals of each joint
    reversals_total: int  # sum of reversals
    reversal_rate: float  # [1/s] the worst joint's reversals / duration_s
    reversal_rate_joint: int  # that joint (the first of equals; 0 when there is none)

    def as_dict(self, joint_names: Sequence[str] | None = None) -> dict[str, Any]:
        """The fields as plain numbers (JSON), joint indices as ``joint_names`` if given."""
        out = asdict(self)
        for key in ("accel_ratio", "reversals"):
            out[key] = list(out[key])
        if joint_names is not None:
            if len(joint_names) != len(self.reversals):
                raise MotionDataError(f"{len(joint_names)} joint names for {len(self.reversals)} joints")
            for key in ("peak_accel_joint", "peak_accel_ratio_joint", "reversal_rate_joint"):
                out[key] = joint_names[out[key]]
        return out


def _stream(t: npt.ArrayLike, v: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``t`` (K,), ``v`` (K, nv) as float arrays; MotionDataError on a bad shape or a NaN row."""
    t_arr = np.asarray(t, dtype=np.float64)
    v_arr = np.asarray(v, dtype=np.float64)
    if t_arr.ndim != 1:
        raise MotionDataError(f"stamps t must be (K,), got shape {t_arr.shape}")
    if v_arr.ndim != 2 or v_arr.shape[0] != t_arr.shape[0] or v_arr.shape[1] < 1:
        raise MotionDataError(
            f"velocities v must be (K, nv) with K = {t_arr.shape[0]} (one row per stamp) and "
            f"nv >= 1, got shape {v_arr.shape}"
        )
    bad = ~np.isfinite(t_arr) | ~np.all(np.isfinite(v_arr), axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise MotionDataError(
            f"command row {i} is not finite (t = {t_arr[i]!r} s, v = {v_arr[i].tolist()} rad/s); "
            f"{int(bad.sum())} of {bad.size} rows are"
        )
    return t_arr, v_arr


def increasing(t: npt.ArrayLike, v: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """The samples whose stamp is after every earlier one: (t (K',), v (K', nv)), K' <= K.

    A repeated stamp (a command re-sent) or one going back is skipped; the first of equal
    stamps is kept.

    Raises:
        MotionDataError: Bad shapes, or a non-finite stamp or velocity (naming the row).
    """
    t_arr, v_arr = _stream(t, v)
    keep = _increasing_mask(t_arr)
    return t_arr[keep], v_arr[keep]


def _increasing_mask(t: FloatArray) -> npt.NDArray[np.bool_]:
    """(K,) the samples of stamps ``t`` after every earlier one (the first of equal stamps)."""
    keep = np.ones(t.size, dtype=bool)
    if t.size > 1:
        keep[1:] = t[1:] > np.maximum.accumulate(t)[:-1]
    return keep


def _differences(t: FloatArray, x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(mid-times (S-1,), dx/dt (S-1, nv)) of samples with strictly increasing ``t`` (S,)."""
    return 0.5 * (t[1:] + t[:-1]), np.diff(x, axis=0) / np.diff(t)[:, None]


def accelerations(t: npt.ArrayLike, v: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Per-step accelerations of a command stream.

    Args:
        t: (K,) [s] command stamps.
        v: (K, nv) [rad/s] commanded joint velocities.

    Returns:
        (t_a (S,) [s] the steps' mid-times, a (S, nv) [rad/s^2]) with S = K' - 1 steps
        between the K' samples of :func:`increasing` (empty when K' < 2).

    Raises:
        MotionDataError: Bad shapes, or a non-finite stamp or velocity.
    """
    t_arr, v_arr = increasing(t, v)
    if t_arr.size < 2:
        return np.zeros(0), np.zeros((0, v_arr.shape[1]))
    return _differences(t_arr, v_arr)


def jerks(t_a: npt.ArrayLike, a: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Per-step jerks: the differences of the accelerations over their mid-times.

    Args:
        t_a: (S,) [s] mid-times of the steps, strictly increasing (as :func:`accelerations`
            gives them).
        a: (S, nv) [rad/s^2] accelerations.

    Returns:
        (t_j (S - 1,) [s] mid-times of consecutive mid-times, jerk (S - 1, nv) [rad/s^3]);
        empty when S < 2.

    Raises:
        MotionDataError: Bad shapes, a non-finite value, or mid-times not increasing.
    """
    t_arr, a_arr = _stream(t_a, a)
    if t_arr.size < 2:
        return np.zeros(0), np.zeros((0, a_arr.shape[1]))
    if np.any(np.diff(t_arr) <= 0):
        raise MotionDataError("the mid-times of the accelerations must increase strictly")
    return _differences(t_arr, a_arr)


def reversal_counts(a: npt.ArrayLike, step: float = REVERSAL_STEP) -> IntArray:
    """Reversals of each joint: (nv,) counts.

    A joint's accelerations fall into half-waves, the runs of one sign (zeros belong to
    none); a reversal is a change from one half-wave to the next of the other sign where
    both reach |a| > step. Sign changes between consecutive steps alone would miss a
    jerk-limited chatter (+20, 0, -20 rad/s^2: no two consecutive steps above 10).

    Args:
        a: (S, nv) [rad/s^2] per-step accelerations.
        step: [rad/s^2] the peak both half-waves of a reversal exceed.
    """
    a_arr = np.asarray(a, dtype=np.float64)
    if a_arr.ndim != 2:
        raise MotionDataError(f"accelerations must be (S, nv), got shape {a_arr.shape}")
    counts = np.zeros(a_arr.shape[1], dtype=np.int64)
    for j in range(a_arr.shape[1]):
        x = a_arr[:, j]
        x = x[x != 0.0]
        if x.size < 2:
            continue
        starts = np.flatnonzero(np.concatenate(([True], np.sign(x[1:]) != np.sign(x[:-1]))))
        peaks = np.maximum.reduceat(np.abs(x), starts) > step  # (half-waves,)
        counts[j] = int(np.count_nonzero(peaks[1:] & peaks[:-1]))
    return counts


def _limits(a_max: npt.ArrayLike, nv: int) -> FloatArray:
    arr = np.asarray(a_max, dtype=np.float64)
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != nv):
        raise MotionDataError(f"a_max must be a number or (nv,) = ({nv},), got shape {arr.shape}")
    out = np.broadcast_to(arr, (nv,)).astype(np.float64)
    if np.any(np.isnan(out)) or np.any(out <= 0):
        raise MotionDataError(f"a_max must be > 0 for every joint [rad/s^2], got {out.tolist()}")
    return out


def _summary(t: FloatArray, v: FloatArray, a_max: FloatArray) -> MotionMetrics:
    """MotionMetrics of samples with strictly increasing stamps (at least MIN_SAMPLES)."""
    t_a, a = _differences(t, v)
    _, jerk = _differences(t_a, a)
    abs_a = np.abs(a)  # (S, nv)
    k, joint = np.unravel_index(int(np.argmax(abs_a)), abs_a.shape)
    ratio = abs_a.max(axis=0) / a_max  # (nv,)
    worst = int(np.argmax(ratio))
    rev = reversal_counts(a)
    duration = float(t[-1] - t[0])
    abs_j = np.abs(jerk).ravel()
    return MotionMetrics(
        samples=int(t.size),
        duration_s=duration,
        peak_accel=float(abs_a[k, joint]),
        peak_accel_joint=int(joint),
        peak_accel_t=float(t_a[k]),
        accel_ratio=tuple(float(r) for r in ratio),
        peak_accel_ratio=float(ratio[worst]),
        peak_accel_ratio_joint=worst,
        jerk_p99=float(np.percentile(abs_j, JERK_PERCENTILE)),
        jerk_max=float(abs_j.max()),
        reversals=tuple(int(n) for n in rev),
        reversals_total=int(rev.sum()),
        reversal_rate=float(rev.max()) / duration,
        reversal_rate_joint=int(np.argmax(rev)),
    )


def drive_judged_ratios(
    t: npt.ArrayLike,
    v: npt.ArrayLike,
    measured: npt.ArrayLike,
    period: float,
    a_max: npt.ArrayLike,
) -> FloatArray:
    """Each command's acceleration as a strict drive judges it, over the limits: (K' - 1,).

    Where the joints did not follow the last command (something stopped or pushed the arm: a
    contact, the drive's own hold or stop), the controller starts its stream over from the
    velocity the joints have (core/stream.py), and a drive judges that command against the
    joints' motion, which is what loads its motors. The sim's drive (sim/drive.py
    ``StrictLimits``) accepts a command whose change is within a_max over the stamps since the
    last command, or within a_max over a period from the measured velocity. So step k's ratio
    is the smaller of ``max_j |v_k - v_{k-1}|_j / ((t_k - t_{k-1}) a_max_j)`` (the command
    stream's own, as :func:`accelerations`) and ``max_j |v_k - measured_k|_j / (period
    a_max_j)``: above 1, the drive refuses the command. Differencing the commands alone reads
    every such start-over as a step (real-time pushes where the ball struck the arm in the
    physics: 6.8-12.3 x a_max differenced, 1.00 judged).

    Args:
        t: (K,) [s] command stamps (those of the states they answer).
        v: (K, nv) [rad/s] commanded velocities.
        measured: (K, nv) [rad/s] the joints' measured velocity in the state each command
            answers (NaN where unknown: that step is judged on the commands alone).
        period: [s] the control period (> 0).
        a_max: (nv,) or one number [rad/s^2].

    Raises:
        MotionDataError: Bad shapes, a non-finite command, a bad period or limit.
    """
    t_arr, v_arr = _stream(t, v)
    m_arr = np.asarray(measured, dtype=np.float64)
    if m_arr.shape != v_arr.shape:
        raise MotionDataError(f"measured velocities must be {v_arr.shape} as v, got shape {m_arr.shape}")
    if not (np.isfinite(period) and period > 0.0):
        raise MotionDataError(f"period must be > 0 [s], got {period!r}")
    limits = _limits(a_max, v_arr.shape[1])
    keep = _increasing_mask(t_arr)  # the samples of increasing(), with their measured velocities
    t_arr, v_arr, m_arr = t_arr[keep], v_arr[keep], m_arr[keep]
    if t_arr.size < 2:
        return np.zeros(0)
    _, a = _differences(t_arr, v_arr)
    own = np.max(np.abs(a) / limits, axis=1)
    start_over = np.max(np.abs(v_arr[1:] - m_arr[1:]) / (period * limits), axis=1)
    return np.where(np.isnan(start_over), own, np.minimum(own, start_over))


@overload
def motion_metrics(
    t: npt.ArrayLike, v: npt.ArrayLike, a_max: npt.ArrayLike, phases: None = None
) -> MotionMetrics: ...


@overload
def motion_metrics(
    t: npt.ArrayLike, v: npt.ArrayLike, a_max: npt.ArrayLike, phases: Phases
) -> dict[str, MotionMetrics | None]: ...


def motion_metrics(
    t: npt.ArrayLike, v: npt.ArrayLike, a_max: npt.ArrayLike, phases: Phases | None = None
) -> MotionMetrics | dict[str, MotionMetrics | None]:
    """Peak acceleration, its ratio to the limits, jerk p99 and reversals of a command stream.

    Args:
        t: (K,) [s] command stamps (repeated or backward stamps are skipped).
        v: (K, nv) [rad/s] commanded joint velocities.
        a_max: (nv,) or one number [rad/s^2], the joints' acceleration limits (> 0; inf: none).
        phases: Named intervals ``{name: (lo, hi)}`` [s], each taking the samples with
            ``lo <= t < hi``; the steps and their rates are those between samples of the
            phase, its duration from its first to its last sample.

    Returns:
        Without ``phases``, the metrics of the whole stream; with them, a dict of the
        phases' metrics in their order, None for a phase of fewer than MIN_SAMPLES samples.

    Raises:
        MotionDataError: Bad shapes, a non-finite stamp or velocity (the whole stream is
            checked, phases or not), a bad limit or interval, or, without ``phases``, fewer
            than MIN_SAMPLES samples with increasing stamps.
    """
    t_arr, v_arr = increasing(t, v)
    limits = _limits(a_max, v_arr.shape[1])
    if phases is None:
        if t_arr.size < MIN_SAMPLES:
            raise MotionDataError(
                f"a command stream needs at least {MIN_SAMPLES} samples with increasing stamps "
                f"(one jerk), got {t_arr.size} of {np.shape(t)[0]}"
            )
        return _summary(t_arr, v_arr, limits)
    out: dict[str, MotionMetrics | None] = {}
    for name, (lo, hi) in phases.items():
        if np.isnan(lo) or np.isnan(hi) or lo > hi:
            raise MotionDataError(f"phase {name!r}: expected lo <= hi [s], got ({lo}, {hi})")
        inside = (t_arr >= lo) & (t_arr < hi)
        n = int(np.count_nonzero(inside))
        out[name] = _summary(t_arr[inside], v_arr[inside], limits) if n >= MIN_SAMPLES else None
    return out
