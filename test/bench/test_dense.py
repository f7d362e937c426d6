"""The dense path stays safe (issue #20, item 5): a cloud of 400 spheres closing on the arm.

The blob of bench/dense.py (400 spheres of 2-5 cm filling a ball of 15 cm) is pushed at the
forearm, stops where it was, holds and goes back, given to the shipped Session as the whole
obstacle cloud at 30 Hz, in the ideal loop. PyBullet's clearance on the real link geometry:
with the safety layer the arm is kept clear; with avoidance ``none`` (law ``off``, the
counterfactual) the same inputs collide. Not a timing test: ``bench --dense`` prints the speed.
"""

from __future__ import annotations

import json
import subprocess
from collections.abc import Iterator

import numpy as np
import pytest

from reldist_ros.bench.dense import (
    BLOB_RADIUS,
    DENSE_SPHERES,
    GAPS,
    RADII,
    blob_cloud,
    configuration,
    dense_cloud,
    measure_still,
    run_blob,
)
from reldist_ros.bench.processes import exe_path
from reldist_ros.bench.robot import Robot
from reldist_ros.core.config import load_robot
from reldist_ros.core.robot import RobotModel


@pytest.fixture(scope="module")
def lwr() -> Iterator[Robot]:
    robot = Robot("lwr")
    yield robot
    robot.close()


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_a_dense_cloud_pushed_at_the_forearm_is_kept_clear_and_collides_without_avoidance(
    lwr: Robot, seed: int
) -> None:
    blob = blob_cloud(lwr, seed, DENSE_SPHERES, speed=0.5)
    off = run_blob(lwr, "off", blob)
    assert off.collision_samples > 0, f"the counterfactual must collide ({off.min_clearance * 1e3:.1f} mm)"
    qp = run_blob(lwr, "qp", blob)
    assert qp.rows_max > 100, qp  # the dense path: hundreds of rows
    assert qp.refused == 0
    assert qp.collision_samples == 0 and qp.min_clearance > 0.0, qp


def test_the_dense_cloud_lies_in_and_around_the_arm() -> None:
    """400 spheres of radius RADII, none farther than GAPS from the arm, a few in it; seeded."""
    model = RobotModel(load_robot("lwr"))
    q = configuration(model, 1)
    centres, radii = dense_cloud(model, q)
    assert centres.shape == (DENSE_SPHERES, 3) and np.all((radii >= RADII[0]) & (radii <= RADII[1]))
    coll = np.flatnonzero(model.radii > 0)
    pos = model.compute(q).positions[coll]
    gap = (np.linalg.norm(centres[:, None] - pos[None], axis=2) - model.radii[coll] - radii[:, None]).min(
        axis=1
    )
    assert np.all(gap <= GAPS[1] + 1e-12) and np.any(gap < 0.0)  # around the arm, a few in it
    np.testing.assert_array_equal(dense_cloud(model, q)[0], centres)  # seeded


def test_the_blob_is_a_ball_of_spheres_that_starts_clear(lwr: Robot) -> None:
    blob = blob_cloud(lwr, 0)
    assert np.all(np.linalg.norm(blob.offsets, axis=1) <= BLOB_RADIUS)
    start, _ = blob.at(0.0)
    end, _ = blob.at(blob.t_off)
    np.testing.assert_allclose(start, end)
    for c, r in zip(start[::40], blob.radii[::40], strict=True):
        assert lwr.probe(c, r) > 0.0


def test_the_still_cases_give_percentiles_beside_the_floor() -> None:
    (row, *_) = measure_still(("lwr",), 100, 0.3, rounds=2)
    assert row["case"] == "lwr home" and row["steps"] >= 5
    assert 0 < row["p50_us"] <= row["p95_us"] <= row["p99_us"] <= row["max_us"]
    assert row["floor_p50_us"] > 0 and row["rows_p50"] > 0 and 0 < row["kept_p50"] <= row["rows_p50"]
    assert sum(row["qp"].values()) == row["steps"]


@pytest.mark.slow
def test_bench_dense_prints_json() -> None:
    out = subprocess.run(
        [exe_path("bench"), "--dense", "--robots", "lwr", "--spheres", "60", "--seconds", "0.05", "--json"],
        capture_output=True, text=True, timeout=300, check=True,
    )  # fmt: skip
    figures = json.loads(out.stdout)
    assert [r["case"] for r in figures["still"]] == ["lwr home", "lwr q1", "lwr q2"]
    assert figures["moving"][0]["case"] == "lwr blob" and figures["profile"][0]["step_us"] > 0
