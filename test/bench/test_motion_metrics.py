"""reldist_ros.analysis.motion on hand-made command streams whose answers are known exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest

from reldist_ros.analysis.motion import (
    REVERSAL_STEP,
    MotionDataError,
    MotionMetrics,
    accelerations,
    drive_judged_ratios,
    increasing,
    jerks,
    motion_metrics,
    reversal_counts,
)
from reldist_ros.sim.drive import StrictLimits

DT = 0.002  # [s] 500 Hz
A_MAX = np.array([15.0, 15.0, 20.0])  # [rad/s^2]


def stamps(k: int, t0: float = 1.0) -> np.ndarray:
    return t0 + DT * np.arange(k)


def test_constant_acceleration_ramp() -> None:
    """v = a t on joint 0 (a = 12 rad/s^2), -3 t on joint 2: peak 12, no reversal, jerk ~0."""
    t = stamps(501)
    v = np.column_stack([12.0 * t, np.zeros_like(t), -3.0 * t])
    m = motion_metrics(t, v, A_MAX)
    assert isinstance(m, MotionMetrics)
    assert m.samples == 501 and m.duration_s == pytest.approx(1.0)
    assert m.peak_accel == pytest.approx(12.0, rel=1e-9)
    assert m.peak_accel_joint == 0
    assert m.accel_ratio == pytest.approx((12.0 / 15.0, 0.0, 3.0 / 20.0), rel=1e-9)
    assert m.peak_accel_ratio == pytest.approx(0.8) and m.peak_accel_ratio_joint == 0
    assert m.jerk_p99 < 1e-3 and m.jerk_max < 1e-3  # round-off of 1e-13 rad/s over 2 ms, twice
    assert m.reversals == (0, 0, 0) and m.reversals_total == 0 and m.reversal_rate == 0.0


def test_bang_bang_at_every_step_reverses_500_times_a_second() -> None:
    """a = +-20 rad/s^2 alternating every 2 ms step: every step but the first reverses."""
    k = 1001  # 2 s: 1000 steps
    t = stamps(k)
    a = 20.0 * np.where(np.arange(k - 1) % 2 == 0, 1.0, -1.0)  # (K-1,) per step
    v0 = np.concatenate([[0.0], np.cumsum(a * DT)])  # 0, 0.04, 0, 0.04, ...
    v = np.column_stack([v0, np.zeros(k), 0.4 * v0])  # joint 2: +-8 rad/s^2, below the step
    m = motion_metrics(t, v, A_MAX)
    assert m.peak_accel == pytest.approx(20.0) and m.peak_accel_joint == 0
    assert m.reversals == (999, 0, 0)  # 1000 steps, 999 changes between them
    assert m.reversal_rate == pytest.approx(500.0 - 1.0 / 2.0)  # 500/s minus one at the edges
    assert m.reversals_total == 999 and m.reversal_rate_joint == 0
    assert m.jerk_max == pytest.approx(40.0 / DT)  # (20 - -20) / 2 ms
    assert m.jerk_p99 == pytest.approx(40.0 / DT)
    # The same at exactly the threshold (10 rad/s^2 on every step) is no reversal: |a| > 10.
    assert reversal_counts(np.column_stack([a, 0.5 * a]))[1] == 0
    assert REVERSAL_STEP == 10.0


def test_a_single_step() -> None:
    """v jumps by 0.1 rad/s once: peak = dv / dt = 50 rad/s^2, no reversal, jerk +-dv/dt^2."""
    t = stamps(200)
    v = np.zeros((200, 3))
    v[120:, 1] = 0.1
    m = motion_metrics(t, v, A_MAX)
    assert m.peak_accel == pytest.approx(0.1 / DT) and m.peak_accel_joint == 1
    assert m.peak_accel_t == pytest.approx(0.5 * (t[119] + t[120]))
    assert m.peak_accel_ratio == pytest.approx(50.0 / 15.0) and m.peak_accel_ratio_joint == 1
    assert m.reversals_total == 0  # +50 then 0: no sign change with both above 10
    assert m.jerk_max == pytest.approx(0.1 / DT**2)
    assert m.jerk_p99 == 0.0  # 2 non-zero jerks of 198 x 3


def test_derivatives_at_mid_times_with_uneven_steps() -> None:
    t = np.array([0.0, 0.1, 0.3, 0.4])
    v = np.array([[0.0], [1.0], [1.0], [3.0]])
    t_a, a = accelerations(t, v)
    np.testing.assert_allclose(t_a, [0.05, 0.2, 0.35])
    np.testing.assert_allclose(a[:, 0], [10.0, 0.0, 20.0])
    t_j, j = jerks(t_a, a)
    np.testing.assert_allclose(t_j, [0.125, 0.275])
    np.testing.assert_allclose(j[:, 0], [-10.0 / 0.15, 20.0 / 0.15])


def test_repeated_and_backward_stamps_are_skipped() -> None:
    """A command re-sent with its stamp (and one going back) is not a step of dt <= 0."""
    t = np.array([0.0, 0.002, 0.002, 0.004, 0.001, 0.006])
    v = np.array([[0.0], [0.02], [9.0], [0.04], [-9.0], [0.06]])  # 10 rad/s^2 on the kept rows
    kept_t, kept_v = increasing(t, v)
    np.testing.assert_array_equal(kept_t, [0.0, 0.002, 0.004, 0.006])
    np.testing.assert_array_equal(kept_v[:, 0], [0.0, 0.02, 0.04, 0.06])
    m = motion_metrics(t, v, 15.0)
    assert m.samples == 4 and m.peak_accel == pytest.approx(10.0) and m.jerk_max < 1e-6


def test_fewer_than_three_samples_are_refused() -> None:
    with pytest.raises(MotionDataError, match="at least 3 samples"):
        motion_metrics(stamps(2), np.zeros((2, 3)), A_MAX)
    # Three rows but two stamps: still too few.
    with pytest.raises(MotionDataError, match="got 2 of 3"):
        motion_metrics([0.0, 0.002, 0.002], np.zeros((3, 3)), A_MAX)
    # The derivatives themselves are simply empty.
    t_a, a = accelerations([0.0], np.zeros((1, 3)))
    assert t_a.shape == (0,) and a.shape == (0, 3)
    assert jerks(t_a, a)[1].shape == (0, 3)


def test_nan_rows_are_refused_with_their_row() -> None:
    t = stamps(10)
    v = np.zeros((10, 3))
    v[4, 2] = math.nan
    with pytest.raises(MotionDataError, match="command row 4 is not finite"):
        motion_metrics(t, v, A_MAX)
    t[7] = math.inf
    with pytest.raises(MotionDataError, match="2 of 10 rows"):
        accelerations(t, v)
    # Even when only some phases are asked for, the whole stream is checked.
    with pytest.raises(MotionDataError, match="row 4"):
        motion_metrics(stamps(10), v, A_MAX, phases={"early": (0.0, 1.004)})


def test_bad_shapes_and_limits_are_refused() -> None:
    with pytest.raises(MotionDataError, match="one row per stamp"):
        motion_metrics(stamps(5), np.zeros((4, 3)), A_MAX)
    with pytest.raises(MotionDataError, match=r"\(nv,\) = \(2,\)"):
        motion_metrics(stamps(5), np.zeros((5, 2)), A_MAX)
    with pytest.raises(MotionDataError, match="a_max must be > 0"):
        motion_metrics(stamps(5), np.zeros((5, 3)), [15.0, 0.0, 20.0])


def test_phases_split_the_stream() -> None:
    """Smooth, then chattering (+-30 rad/s^2 each step, steps 499-999), then smooth again."""
    k = 1501  # 3 s
    t = np.arange(k) * DT
    steps = np.arange(k - 1)
    chatter = (steps >= 499) & (steps <= 999)  # from the step into "during" to the one out of it
    a = np.where(chatter, 30.0 * np.where(steps % 2 == 0, 1.0, -1.0), 0.0)
    v = np.column_stack([np.concatenate([[0.0], np.cumsum(a * DT)]), 0.1 * t])
    edges = {"before": (-np.inf, 0.999), "during": (0.999, 1.999), "after": (1.999, np.inf)}
    ph = motion_metrics(t, v, [15.0, 15.0], phases={**edges, "empty": (5.0, 6.0)})
    assert list(ph) == ["before", "during", "after", "empty"]
    before, during, after = ph["before"], ph["during"], ph["after"]
    assert before is not None and during is not None and after is not None
    assert ph["empty"] is None
    assert before.samples == 500 and during.samples == 500 and after.samples == 501
    assert before.reversals_total == 0 and after.reversals_total == 0
    assert before.peak_accel == pytest.approx(0.1) and after.peak_accel == pytest.approx(0.1)
    assert during.reversals == (498, 0)  # its 499 steps (samples 500-999)
    assert during.reversal_rate == pytest.approx(498 / (499 * DT))
    assert during.peak_accel == pytest.approx(30.0) and during.peak_accel_ratio == pytest.approx(2.0)
    whole = motion_metrics(t, v, [15.0, 15.0])
    assert whole.reversals_total == 500  # the phases' and the two at the steps across their edges


def test_as_dict_names_the_joints() -> None:
    t = stamps(5)
    v = np.zeros((5, 3))
    v[3:, 2] = 1.0
    d = motion_metrics(t, v, A_MAX).as_dict(["a", "b", "c"])
    assert d["peak_accel_joint"] == "c" and d["peak_accel_ratio_joint"] == "c"
    assert d["reversals"] == [0, 0, 0] and d["accel_ratio"][2] == pytest.approx(500.0 / 20.0)
    with pytest.raises(MotionDataError, match="2 joint names for 3 joints"):
        motion_metrics(t, v, A_MAX).as_dict(["a", "b"])


def test_a_jerk_limited_chatter_is_a_reversal_too() -> None:
    """+20, 0, -20, 0, ... rad/s^2: no two consecutive steps above 10, but every half-wave is."""
    from reldist_ros.analysis.motion import reversal_counts

    a = np.array([20.0, 0.0, -20.0, 0.0] * 25)[:, None]
    assert reversal_counts(a)[0] == 49
    smooth = np.array([20.0, 5.0, -5.0, -20.0])[:, None]  # one swing through zero: one reversal
    assert reversal_counts(smooth)[0] == 1
    small = np.array([9.0, 0.0, -9.0, 0.0] * 25)[:, None]  # below the step: none
    assert reversal_counts(small)[0] == 0


def test_drive_judged_ratios_agree_with_the_strict_drive() -> None:
    """A start-over after the drive's own stop is judged from the joints' velocity, as the sim's drive does.

    Joint 0 ramps at 12 rad/s^2 to 0.6 rad/s; its next state comes 30 ms later with the joint at
    rest (the drive stopped by itself); the stream starts over at 12 rad/s^2 from rest. Then a
    step: 0.3 rad/s in one period from 0.024. Differencing the commands reads the start-over
    as 0.576 / 0.03 / 15 = 1.28 x a_max; judged from the joints' velocity it is 0.8 (12 / 15).
    sim/drive.py's StrictLimits, the drive itself, accepts every command of ratio <= 1 and
    refuses the step.
    """
    ramp = 12.0 * DT * np.arange(1, 51)  # 0.024 ... 1.2
    ramp = ramp[ramp <= 0.6 + 1e-9]
    t = list(1.0 + DT * np.arange(ramp.size))
    v0 = list(ramp)
    measured0 = [np.nan, *ramp[:-1]]  # each state shows the last command carried out
    t += [t[-1] + 0.03, t[-1] + 0.03 + DT]
    v0 += [0.024, 0.3]
    measured0 += [0.0, 0.024]
    v = np.column_stack([v0, np.zeros(len(v0)), np.zeros(len(v0))])
    measured = np.column_stack([measured0, np.zeros(len(v0)), np.zeros(len(v0))])
    judged = drive_judged_ratios(t, v, measured, DT, A_MAX)
    own = np.abs(np.diff(v[:, 0])) / np.diff(t) / A_MAX[0]
    assert own[-2] == pytest.approx(0.576 / 0.03 / 15.0)  # the start-over, differenced: > 1
    assert judged[:-2] == pytest.approx(own[:-2])  # on a running stream the two agree
    assert judged[-2] == pytest.approx(0.8)
    assert judged[-1] == pytest.approx((0.3 - 0.024) / DT / 15.0)  # the step: 9.2 x a_max

    drive = StrictLimits(np.full(3, 10.0), A_MAX)
    verdicts = []
    for k in range(len(t)):
        m = np.zeros(3) if k == 0 else measured[k]  # the first: from rest
        fault = drive.judge(np.zeros(3), v[k], round(t[k] * 1e9), (np.zeros(3), m), DT, 0.0)
        verdicts.append(fault is None)
    accepted = np.array(verdicts[1:])
    assert np.all(accepted == (judged <= 1.0 + 1e-9))
    assert not accepted[-1] and accepted[-2]

    # Without the joints' velocity (NaN), a step is judged on the commands alone.
    assert drive_judged_ratios(t, v, np.full_like(v, np.nan), DT, A_MAX) == pytest.approx(own)
    with pytest.raises(MotionDataError, match="measured velocities"):
        drive_judged_ratios(t, v, measured[:, :2], DT, A_MAX)
    with pytest.raises(MotionDataError, match="period"):
        drive_judged_ratios(t, v, measured, 0.0, A_MAX)
