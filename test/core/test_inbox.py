"""StampedInbox: inputs held until the clock reaches their stamp, nothing lost, repeats skipped."""

from __future__ import annotations

import numpy as np

from reldist_ros.nodes.inputs import StampedInbox, markers_stamp_ns, stamp_ns

MS = 1_000_000


def recorder() -> tuple[list[str], object]:
    applied: list[str] = []

    def make(name: str):
        return lambda: applied.append(name)

    return applied, make


def test_inputs_at_or_before_the_clock_unstamped_or_far_ahead_apply_at_once() -> None:
    inbox = StampedInbox(max_ahead_ns=1000 * MS)
    applied, make = recorder()
    inbox.offer(5 * MS, 5 * MS, make("now"))
    inbox.offer(3 * MS, 5 * MS, make("late"))
    inbox.offer(0, 5 * MS, make("unstamped"))
    inbox.offer(5 * MS + 1001 * MS, 5 * MS, make("another time line"))
    assert applied == ["now", "late", "unstamped", "another time line"]
    assert len(inbox) == 0


def test_held_inputs_apply_at_their_stamp_in_stamp_order_ties_in_arrival_order() -> None:
    inbox = StampedInbox()
    applied, make = recorder()
    inbox.offer(8 * MS, 0, make("c"))
    inbox.offer(4 * MS, 0, make("a"))
    inbox.offer(8 * MS, 0, make("d"))
    inbox.offer(6 * MS, 0, make("b"))
    assert applied == [] and len(inbox) == 4
    inbox.release(3 * MS)
    assert applied == []
    inbox.release(4 * MS)
    assert applied == ["a"]
    inbox.release(7 * MS)
    assert applied == ["a", "b"]
    inbox.release(8 * MS)
    assert applied == ["a", "b", "c", "d"] and len(inbox) == 0


def test_random_streams_are_applied_completely_and_in_stamp_order() -> None:
    rng = np.random.default_rng(7)
    inbox = StampedInbox(capacity=10_000)
    applied: list[tuple[int, int]] = []
    offered: list[tuple[int, int]] = []
    held: set[int] = set()
    now = 0
    for i in range(2000):
        if rng.random() < 0.3:
            now += int(rng.integers(1, 5)) * MS
            inbox.release(now)
        stamp = now + int(rng.integers(-3, 20)) * MS
        offered.append((stamp, i))
        if stamp > now:
            held.add(i)
        inbox.offer(stamp, now, lambda s=stamp, i=i: applied.append((s, i)))
        assert all(s <= now for s, _ in applied)  # never early
    inbox.release(now + 100 * MS)
    assert sorted(applied, key=lambda x: x[1]) == offered  # every input, once
    released = [x for x in applied if x[1] in held]
    assert released == sorted(released)  # held ones in stamp order, ties in arrival order


def test_a_full_inbox_applies_its_earliest_input_rather_than_drop_one() -> None:
    inbox = StampedInbox(capacity=2)
    applied, make = recorder()
    for i, t in enumerate((30, 10, 20)):
        inbox.offer(t * MS, 0, make(f"m{i}@{t}"))
    assert applied == ["m1@10"] and inbox.overflows == 1 and len(inbox) == 2
    inbox.flush()
    assert applied == ["m1@10", "m2@20", "m0@30"]


def test_exact_repeats_of_a_held_input_are_skipped_once_released_they_count_again() -> None:
    inbox = StampedInbox()
    applied, make = recorder()
    inbox.offer(10 * MS, 0, make("x"), key=b"bytes-x")
    inbox.offer(10 * MS, 0, make("x again"), key=b"bytes-x")
    inbox.offer(10 * MS, 0, make("y"), key=b"bytes-y")  # same stamp, other content: kept
    assert inbox.repeats == 1 and len(inbox) == 2
    inbox.release(10 * MS)
    assert applied == ["x", "y"]
    inbox.offer(20 * MS, 10 * MS, make("x later"), key=b"bytes-x")
    assert len(inbox) == 1  # the key left with the message it belonged to


def test_stamps_of_headers_and_marker_arrays() -> None:
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header
    from visualization_msgs.msg import Marker, MarkerArray

    assert stamp_ns(Header(stamp=Time(sec=3, nanosec=5))) == 3_000_000_005
    markers = MarkerArray(
        markers=[
            Marker(header=Header(stamp=Time(sec=1))),
            Marker(header=Header(stamp=Time(sec=2, nanosec=1))),
        ]
    )
    assert markers_stamp_ns(markers) == 2_000_000_001
    assert markers_stamp_ns(MarkerArray()) == 0
