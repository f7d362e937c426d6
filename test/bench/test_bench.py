"""bench: the floor computes the same edges as the space, and the output has every key.

No speed is asserted: the figures depend on the machine.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import time

import numpy as np
import pytest

from reldist_ros.bench.floor import Floor
from reldist_ros.bench.processes import cpu_seconds, exe_path
from reldist_ros.bench.robot_steps import robot_controller
from reldist_ros.bench.table1 import JSON_KEYS
from reldist_ros.core.controller import CORE_DEFAULTS, LAWS


def _reference_dq(ctrl, q: np.ndarray, with_obstacles: bool) -> np.ndarray:
    """The damped least-squares dq from the space's own Phi, Phi*, J (no limits, no gain)."""
    ev = ctrl.space.evaluate(ctrl.model.compute(q))
    n = ev.jacobian.shape[0] - (0 if with_obstacles else ev.obstacle.size)
    jac, err = ev.jacobian[:n], ev.error[:n]
    hess = jac.T @ jac + ctrl.params.damping**2 * np.eye(ctrl.model.nv)
    return np.linalg.solve(hess, jac.T @ err)


@pytest.mark.parametrize("robot", ["lwr", "baxter"])
@pytest.mark.parametrize("law", ["qp", "cost"])
def test_floor_solves_the_space_edges(robot: str, law: str) -> None:
    ctrl = robot_controller(robot, 4)
    ctrl.set_params(type(ctrl.params)(**{**ctrl.params.__dict__, **LAWS[law]}))
    rng = np.random.default_rng(3)
    q = ctrl.model.random_configuration(rng, margin=0.2)
    # The space's lookahead would move the moving obstacles' edges: the floor has none.
    ctrl.space.set_obstacle_params(ctrl.space.obstacle_edges.k, np.inf, 0.0, ctrl.space.w_safe)
    dq = Floor(ctrl).step(q)
    np.testing.assert_allclose(dq, _reference_dq(ctrl, q, law == "cost"), rtol=1e-9, atol=1e-12)


def test_bench_json_has_floor_and_robot_rows() -> None:
    assert CORE_DEFAULTS["avoidance"] == "qp"
    args = ["--json", "--seconds", "0.02", "--sizes", "10", "--robots", "lwr", "--obstacles", "4"]
    out = subprocess.run([str(exe_path("bench")), *args], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)
    assert [(r["robot"], r["obstacles"]) for r in rows] == [("lwr", 2), ("lwr", 4)]
    for r in rows:
        assert set(JSON_KEYS) <= set(r)
        assert r["rate_hz"] > 0 and r["floor_hz"] > 0
        assert r["ratio"] == pytest.approx(r["floor_hz"] / r["rate_hz"], rel=0.02)
    real = rows[1]
    assert real["M"] == 22 and real["E"] == 2 + 4 and real["qp_rows"] > 0  # near pairs exercised
    assert real["qp"] in ("task", "qp", "slack", "escape")


def test_loop_bench_compare_figures() -> None:
    """--compare's figures of one run: CPU per answered state from the process CPU fraction."""
    from reldist_ros.bench.loop_tables import COMPARE_KEYS, compare_figures

    run = {
        "rate_hz": 800.0,
        "missed_fraction": 0.2,
        "latency_p50_ms": 0.4,
        "latency_p99_ms": 2.0,
        "controller_cpu_fraction": 0.4,
        "controller_cpu_us_p50": 120.0,
        "controller_cpu_us_p99": 300.0,
        "step_time_us": 40.0,
        "machine_gap_fraction": 0.01,
    }
    fig = compare_figures(run, 1000.0)
    assert {k for k, _, _ in COMPARE_KEYS} <= set(fig)
    assert fig["answered_hz"] == 800.0 and fig["cpu_us_per_cycle"] == pytest.approx(500.0)
    assert fig["cpu_us_per_cycle_p50"] == 120.0
    echo = compare_figures({**run, "controller_cpu_us_p50": float("nan")}, 1000.0)
    assert echo["cpu_us_per_cycle_p50"] != echo["cpu_us_per_cycle_p50"]  # NaN: the echo has no status


def test_cpu_seconds_of_a_process_from_proc() -> None:
    """/proc/<pid>/stat's utime + stime, against this process's own clock; nan once it is gone."""
    t_end = time.process_time() + 0.3
    while time.process_time() < t_end:  # burn CPU so both clocks move
        pass
    own, from_proc = time.process_time(), cpu_seconds(os.getpid())
    assert cpu_seconds() == pytest.approx(time.process_time(), abs=0.05)
    assert from_proc == pytest.approx(own, abs=0.05)  # clock ticks are 10 ms
    child = subprocess.Popen(["true"])
    child.wait()
    assert math.isnan(cpu_seconds(child.pid))
