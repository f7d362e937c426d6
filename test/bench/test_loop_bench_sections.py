"""loop_bench --sections (reldist_ros.tools.loop_bench): the controller's state callback by section.

In-process, a fraction of a second of states: every section is timed in both regimes, each
section takes time, and the parts fit in their whole (the step in on_state, on_state and the
command in the callback). A figure tool: no speed is asserted.
"""

from __future__ import annotations

import json

import pytest

from reldist_ros.tools import loop_bench


def test_sections_time_every_part_of_the_callback(capsys: pytest.CaptureFixture[str]) -> None:
    assert loop_bench.main(["--sections", "--seconds", "0.2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    labels = [label for label, _, _ in loop_bench.SECTIONS]
    for regime in ("back_to_back", "spaced"):
        t = out[regime]
        assert sorted(t) == sorted(labels), regime
        assert all(v > 0 for v in t.values()), t
        assert t["step"] < t["session.on_state"] < t["callback"], t
        assert t["publish"] < t["publish_command"] < t["answered"] < t["callback"], t
        parts = t["step.kinematics"] + t["step.evaluate"] + t["step.solve"] + t["step.damper_rows"]
        assert parts < t["step"], t
