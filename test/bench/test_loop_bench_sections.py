"""loop_bench --sections (reldist_ros.bench.sections): the controller's state callback by section.

In-process, a fraction of a second of states: every section is timed in both regimes, each
section takes time, and the parts fit in their whole (the step in on_state, on_state and the
command in the callback). A figure tool: no speed is asserted.
"""

from __future__ import annotations

import pytest

from reldist_ros.bench.sections import SECTIONS, measure_sections


@pytest.mark.slow
def test_sections_time_every_part_of_the_callback() -> None:
    out = measure_sections("lwr", 1000.0, 0.2)  # loop_bench --sections --seconds 0.2
    labels = [label for label, _, _ in SECTIONS]
    for regime in ("back_to_back", "spaced"):
        t = out[regime]
        assert sorted(t) == sorted(labels), regime
        assert all(v > 0 for v in t.values()), t
        assert t["step"] < t["session.on_state"] < t["callback"], t
        assert t["publish"] < t["publish_command"] < t["answered"] < t["callback"], t
        parts = t["step.kinematics"] + t["step.evaluate"] + t["step.solve"] + t["step.damper_rows"]
        assert parts < t["step"], t
