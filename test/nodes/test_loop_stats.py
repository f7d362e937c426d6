"""LoopStats and LoopSummary (reldist_ros.nodes.loop_stats): hand-computed cases.

Pure Python, no ROS. Every expected figure is worked out by hand from the times passed in
(seconds, as time.perf_counter() would give) and the stamps (ns); percentiles are numpy's
default (linear interpolation), computed by hand in the comments.
"""

from __future__ import annotations

import math

import pytest

from reldist_ros.nodes.loop_stats import KEEP_STAMPS, LoopStats, LoopSummary

MS = 1e-3  # [s]
PERIOD_NS = 1_000_000  # stamps 1 ms apart


def s(i: int) -> int:
    """The stamp of state i."""
    return (i + 1) * PERIOD_NS


def test_nothing_published_gives_nan_figures() -> None:
    """No state yet: zero counts, NaN missed fraction and latencies."""
    summary = LoopStats().summary()
    assert (summary.states, summary.answered, summary.in_period) == (0, 0, 0)
    assert math.isnan(summary.missed_fraction)
    assert math.isnan(summary.latency_p50) and math.isnan(summary.latency_p99)
    assert math.isnan(summary.latency_max)


def test_states_answered_within_their_period() -> None:
    """Each state answered before the next goes out: all answered, all in period."""
    stats = LoopStats()
    stats.state_published(s(0), 0.000)
    stats.command_received(s(0), 0.001)  # latency 1.0 ms
    stats.state_published(s(1), 0.002)
    stats.command_received(s(1), 0.0035)  # latency 1.5 ms
    summary = stats.summary()
    assert (summary.states, summary.answered, summary.in_period) == (2, 2, 2)
    assert summary.missed_fraction == 0.0
    assert summary.latency_p50 == pytest.approx(1.25 * MS)  # halfway between 1.0 and 1.5
    assert summary.latency_p99 == pytest.approx(1.495 * MS)  # 1.0 + 0.99 * 0.5
    assert summary.latency_max == pytest.approx(1.5 * MS)


def test_a_state_answered_after_the_next_one_is_answered_but_not_in_period() -> None:
    """The loop is pipelined: a late answer counts as answered, not as in period."""
    stats = LoopStats()
    stats.state_published(s(0), 0.0)
    stats.state_published(s(1), 1.0)
    stats.command_received(s(0), 1.5)  # late: s(1) is out already; latency 1.5 s
    stats.command_received(s(1), 1.7)  # in period; latency 0.7 s
    summary = stats.summary()
    assert (summary.states, summary.answered, summary.in_period) == (2, 2, 1)
    assert summary.missed_fraction == 0.0
    assert summary.latency_p50 == pytest.approx(1.1)
    assert summary.latency_max == pytest.approx(1.5)


def test_states_never_answered_are_missed() -> None:
    """Four states, two answered: missed_fraction 0.5."""
    stats = LoopStats()
    for i in range(4):
        stats.state_published(s(i), float(i))
        if i % 2:
            stats.command_received(s(i), i + 0.25)
    summary = stats.summary()
    assert (summary.states, summary.answered, summary.in_period) == (4, 2, 2)
    assert summary.missed_fraction == pytest.approx(0.5)
    assert summary.latency_p50 == pytest.approx(0.25) and summary.latency_max == pytest.approx(0.25)


def test_latency_percentiles_from_known_times() -> None:
    """Latencies 1..100 ms (answered in a scrambled order): p50 50.5 ms, p99 99.01 ms, max 100 ms."""
    stats = LoopStats()
    order = [(37 * k) % 100 for k in range(100)]  # 37 is coprime to 100: a permutation of 0..99
    for i in order:
        t = 10.0 * i
        stats.state_published(s(i), t)
        stats.command_received(s(i), t + (i + 1) * MS)
    summary = stats.summary()
    assert (summary.states, summary.answered, summary.in_period) == (100, 100, 100)
    # numpy's linear percentile of 1..100: p50 at index 49.5 -> 50.5; p99 at index 98.01 -> 99.01
    assert summary.latency_p50 == pytest.approx(50.5 * MS)
    assert summary.latency_p99 == pytest.approx(99.01 * MS)
    assert summary.latency_max == pytest.approx(100 * MS)


def test_only_the_latest_max_samples_latencies_are_kept() -> None:
    """max_samples=3: an old 10 s latency drops out once three newer ones came."""
    stats = LoopStats(max_samples=3)
    stats.state_published(s(0), 0.0)
    stats.command_received(s(0), 10.0)
    assert stats.summary().latency_max == pytest.approx(10.0)
    for i in range(1, 4):
        stats.state_published(s(i), 100.0 + i)
        stats.command_received(s(i), 100.0 + i + 0.5)
    summary = stats.summary()
    assert summary.latency_max == pytest.approx(0.5) and summary.latency_p50 == pytest.approx(0.5)
    assert (summary.states, summary.answered) == (4, 4)  # counts are not capped


def test_republishing_the_same_stamp_counts_once_from_the_first_publish() -> None:
    """Lock-step re-publishes of one state: one state; latency from its first publish."""
    stats = LoopStats()
    stats.state_published(s(0), 0.0)
    stats.state_published(s(0), 0.4)
    stats.state_published(s(0), 0.8)
    stats.command_received(s(0), 1.0)
    summary = stats.summary()
    assert (summary.states, summary.answered, summary.in_period) == (1, 1, 1)
    assert summary.latency_max == pytest.approx(1.0)


def test_unknown_and_duplicate_answers_are_ignored() -> None:
    """An answer to a stamp never published, or a second answer to one state, changes nothing."""
    stats = LoopStats()
    stats.command_received(s(5), 0.5)  # before anything was published
    stats.state_published(s(0), 0.0)
    stats.command_received(s(7), 0.1)  # a stamp never published
    stats.command_received(s(0), 0.2)
    stats.command_received(s(0), 0.9)  # a duplicate
    stats.state_published(s(1), 1.0)
    stats.command_received(s(0), 1.1)  # a duplicate, late
    summary = stats.summary()
    assert (summary.states, summary.answered, summary.in_period) == (2, 1, 1)
    assert summary.missed_fraction == pytest.approx(0.5)
    assert summary.latency_max == pytest.approx(0.2) and summary.latency_p50 == pytest.approx(0.2)


def test_reset_clears_counts_and_latencies() -> None:
    """After reset() the figures start from zero; new states and answers count as usual."""
    stats = LoopStats()
    for i in range(3):
        stats.state_published(s(i), float(i))
        stats.command_received(s(i), i + 0.5)
    stats.reset()
    summary = stats.summary()
    assert (summary.states, summary.answered, summary.in_period) == (0, 0, 0)
    assert math.isnan(summary.missed_fraction) and math.isnan(summary.latency_max)
    stats.state_published(s(3), 10.0)
    stats.command_received(s(3), 10.25)
    stats.state_published(s(4), 11.0)
    summary = stats.summary()
    assert (summary.states, summary.answered, summary.in_period) == (2, 1, 1)
    assert summary.missed_fraction == pytest.approx(0.5)
    assert summary.latency_max == pytest.approx(0.25)


def test_an_answer_to_a_state_from_before_reset_does_not_hide_a_miss() -> None:
    """reset() with a state in flight; its answer arrives later; the new state is never answered."""
    stats = LoopStats()
    stats.state_published(s(0), 0.0)
    stats.reset()  # s(0) is in flight (the sim resets at every sim/status)
    stats.state_published(s(1), 1.0)
    stats.command_received(s(0), 1.5)  # the answer to the state from before the reset
    summary = stats.summary()
    assert summary.states == 1
    assert summary.answered == 0, "s(1), the only state since the reset, was never answered"
    assert summary.missed_fraction == 1.0


def test_answers_older_than_keep_stamps_unanswered_states_are_not_matched() -> None:
    """KEEP_STAMPS + 1 states unanswered: the oldest is forgotten, the next one still matches."""
    stats = LoopStats()
    for i in range(KEEP_STAMPS + 1):
        stats.state_published(s(i), float(i))
    stats.command_received(s(0), 100.0)  # too old: not matched
    assert stats.summary().answered == 0
    stats.command_received(s(1), 100.0)  # the oldest one remembered
    summary = stats.summary()
    assert (summary.states, summary.answered, summary.in_period) == (KEEP_STAMPS + 1, 1, 0)
    assert summary.latency_max == pytest.approx(99.0)
    stats.command_received(s(KEEP_STAMPS), 100.0)  # the current state: in period
    summary = stats.summary()
    assert (summary.answered, summary.in_period) == (2, 1)


def test_an_answer_more_than_keep_stamps_states_late_is_not_matched() -> None:
    """State 0 unanswered, the next 2 * KEEP_STAMPS answered at once; then state 0's answer comes."""
    stats = LoopStats()
    stats.state_published(s(0), 0.0)
    for i in range(1, 2 * KEEP_STAMPS + 1):
        stats.state_published(s(i), float(i))
        stats.command_received(s(i), i + 0.1)
    stats.command_received(s(0), 1000.0)  # 2 * KEEP_STAMPS states late
    summary = stats.summary()
    assert summary.answered == 2 * KEEP_STAMPS
    assert summary.latency_max == pytest.approx(0.1)


def test_summary_missed_fraction_is_its_own_arithmetic() -> None:
    """LoopSummary.missed_fraction is 1 - answered/states, NaN without states."""
    nan = math.nan
    assert LoopSummary(4, 3, 2, nan, nan, nan).missed_fraction == pytest.approx(0.25)
    assert LoopSummary(5, 5, 5, nan, nan, nan).missed_fraction == 0.0
    assert LoopSummary(5, 0, 0, nan, nan, nan).missed_fraction == 1.0
    assert math.isnan(LoopSummary(0, 0, 0, nan, nan, nan).missed_fraction)
