"""``bench --dense``: a perception cloud of 400 spheres in and around the arm (issue #20, item 5).

Two kinds of case, each timed beside its floor (the same set-up without the cloud), interleaved
in rounds so that a burst of load on the machine spreads over both:

* **still** (:func:`still_cases`): the robot file's full model with the controller node's
  parameters and a moving target (robot_steps.robot_controller), at home and at seeded
  configurations; DENSE_SPHERES spheres of radius RADII drawn around its collision spheres
  (:func:`dense_cloud`: surface gap GAPS to the sphere each is drawn at, so a few are in the
  arm and most within its reach), bobbing at a few cm/s as a real cloud's finite differences
  give. ``Controller.step`` is timed at that q, held.
* **moving** (:func:`blob_cloud`, :func:`run_blob`): the shipped
  :class:`~reldist_ros.core.session.Session` in the ideal loop (bench/loop.py); a blob of
  DENSE_SPHERES spheres filling a ball of BLOB_RADIUS is pushed at the forearm at
  BLOB_SPEED, stops where the forearm was, holds and goes back; the whole cloud comes every
  1 / CLOUD_RATE s (a camera) stamped with its instant. ``Session.on_state`` is timed; the
  same run gives the PyBullet clearance (the dense safety test, test/bench/test_dense.py).

Figures (:func:`case_row`): step time p50 / p95 / p99 / max [us], the floor's p50 and p99,
the damper rows the safety layer built and kept, and how the QP ended (task / qp / slack /
escape) over the timed steps. :func:`profile_sections` says where a case's time goes.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.bench.cases import T_APPEAR, _perpendicular, _timed, static_target
from reldist_ros.bench.loop import IdealLoop
from reldist_ros.bench.robot import Robot
from reldist_ros.bench.robot_steps import robot_controller
from reldist_ros.bench.schedule import DT, Path3
from reldist_ros.core.controller import Controller, StepResult
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.session import Session

FloatArray = npt.NDArray[np.float64]

DENSE_SPHERES = 400
RADII = (0.02, 0.05)  # [m] sphere radii (a perception node's voxel spheres)
GAPS = (-0.03, 0.25)  # [m] surface gap of a sphere to the collision sphere it is drawn at (< 0: in it)
BOBBING = 0.02  # [m/s] velocity spread of the still cloud (finite differences of a real cloud)
CONFIG_SEEDS = (None, 1, 2)  # home, then seeded uniform configurations
ROBOTS = ("lwr", "baxter")
BLOB_RADIUS = 0.15  # [m] the moving blob's centres fill a ball of this radius
BLOB_SPEED = 0.3  # [m/s]
BLOB_GAP = 0.35  # [m] the blob's surface (centre ball + largest sphere) from the forearm at the start
BLOB_HOLD = 1.0  # [s] where the forearm was
CLOUD_RATE = 30.0  # [Hz] the moving cloud's messages
FOREARM = {"lwr": "link5_0", "baxter": "l_upper_forearm_0"}  # the point the blob comes at


def dense_cloud(
    model: RobotModel, q: FloatArray, n: int = DENSE_SPHERES, seed: int = 0
) -> tuple[FloatArray, FloatArray]:
    """(centres (n, 3), radii (n,)) [m]: ``n`` spheres around the collision spheres at ``q``.

    Each sphere is drawn at a collision sphere picked uniformly, in a uniform direction, its
    surface GAPS from that sphere's surface, with a radius uniform in RADII.
    """
    rng = np.random.default_rng(seed)
    state = model.compute(q)
    coll = np.flatnonzero(model.radii > 0)
    at = rng.choice(coll, n)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    radii = rng.uniform(*RADII, n)
    reach = model.radii[at] + radii + rng.uniform(*GAPS, n)
    return state.positions[at] + u * reach[:, None], radii


def configuration(model: RobotModel, seed: int | None) -> FloatArray:
    """Home (None) or a seeded uniform configuration 0.1 rad inside the limits."""
    if seed is None:
        return model.home.copy()
    return model.random_configuration(np.random.default_rng(seed), margin=0.1)


@dataclass
class Timed:
    """One timed set-up: ``step()`` is called and timed; ``status`` of the last call is counted."""

    name: str
    step: Callable[[], StepResult | None]
    times: list[float] = field(default_factory=list)
    statuses: Counter[str] = field(default_factory=Counter)
    rows: list[int] = field(default_factory=list)  # damper rows of each step (0: none)
    kept: list[int] = field(default_factory=list)  # ... of them given to the QP

    def run(self, seconds: float, min_steps: int = 5) -> None:
        """Call for ``seconds`` (at least ``min_steps`` calls), keeping each call's time."""
        deadline = time.perf_counter() + seconds
        n = 0
        while time.perf_counter() < deadline or n < min_steps:
            t0 = time.perf_counter()
            r = self.step()
            self.times.append(time.perf_counter() - t0)
            if r is not None:
                self.statuses["none" if r.safety is None else r.safety.status] += 1
                self.rows.append(0 if r.damper_rows is None else r.damper_rows.size)
                self.kept.append(0 if r.safety is None else r.safety.rows)
            n += 1

    def percentiles(self) -> dict[str, float]:
        """p50, p95, p99 and max [us] of the call times."""
        t = np.asarray(self.times) * 1e6
        p50, p95, p99 = np.percentile(t, [50, 95, 99])
        return {
            "p50_us": round(p50, 1),
            "p95_us": round(p95, 1),
            "p99_us": round(p99, 1),
            "max_us": round(t.max(), 1),
        }


def cloud_controller(robot: str, q: FloatArray, n: int, seed: int = 0) -> Controller:
    """robot_steps.robot_controller (node parameters, moving target) with the dense cloud at ``q``."""
    ctrl = robot_controller(robot, 0)
    if n:
        centres, radii = dense_cloud(ctrl.model, q, n, seed)
        v = np.random.default_rng(seed + 1).normal(0.0, BOBBING, (n, 3))
        ctrl.space.obstacles.set_cloud("cloud", np.arange(n), centres, radii, ctrl.space.w_safe, v)
    return ctrl


def still_cases(robots: tuple[str, ...] = ROBOTS, n: int = DENSE_SPHERES) -> list[tuple[Timed, Timed]]:
    """(step, floor) pairs: every robot at every configuration of CONFIG_SEEDS, q held."""
    pairs = []
    for robot in robots:
        for seed in CONFIG_SEEDS:
            base = robot_controller(robot, 0)
            q = configuration(base.model, seed)
            label = f"{robot} {'home' if seed is None else f'q{seed}'}"
            ctrl, floor = cloud_controller(robot, q, n), cloud_controller(robot, q, 0)
            pairs.append((Timed(label, _held(ctrl, q)), Timed(label + " floor", _held(floor, q))))
    return pairs


def _held(ctrl: Controller, q: FloatArray) -> Callable[[], StepResult]:
    """A step of ``ctrl`` at ``q`` (the command state carries on from the last step)."""
    return lambda: ctrl.step(q, DT)


@dataclass(frozen=True)
class Blob:
    """The moving cloud: fixed offsets (n, 3) and radii (n,) about a centre on ``path``."""

    offsets: FloatArray  # (n, 3) [m]
    radii: FloatArray  # (n,) [m]
    path: Path3  # the centre's
    t_off: float  # [s] back at the start

    def at(self, t: float) -> tuple[FloatArray, FloatArray]:
        """(centres (n, 3) [m], the common velocity (3,) [m/s]) at ``t``."""
        c, v = self.path.at(t)
        return self.offsets + c, v


def blob_cloud(robot: Robot, seed: int = 0, n: int = DENSE_SPHERES, speed: float = BLOB_SPEED) -> Blob:
    """A ball of ``n`` spheres pushed at the forearm perpendicular to it (seeded side), and back.

    It starts BLOB_GAP from the forearm's sphere (surface to surface, the blob's extent being
    BLOB_RADIUS plus its largest sphere), comes at it at ``speed``, stops with its centre where
    the forearm's sphere was, holds BLOB_HOLD and goes back. A start that touches the arm is
    redrawn.
    """
    rng = np.random.default_rng(seed)
    radii = rng.uniform(*RADII, n)
    u = rng.normal(size=(n, 3))
    offsets = (
        u / np.linalg.norm(u, axis=1)[:, None] * (BLOB_RADIUS * rng.uniform(0.0, 1.0, n) ** (1 / 3))[:, None]
    )
    i = robot.model.point_index(FOREARM[robot.name])
    p = robot.state.positions[i].copy()
    extent = BLOB_RADIUS + RADII[1]
    for _ in range(100):
        side = _perpendicular(rng, robot.axis(i))
        start = p + side * (robot.model.radii[i] + extent + BLOB_GAP)
        if robot.probe(start, extent) > 0.1:
            break
    path = _timed(T_APPEAR, speed, [start, p, start], [BLOB_HOLD, 0.0])
    return Blob(offsets, radii, path, float(path.times[-1]))


def blob_loop(
    robot: Robot, session: Session, blob: Blob | None, seconds: float, t0: float = 0.0
) -> tuple[IdealLoop, Iterator[Any]]:
    """The ideal loop of ``session`` from home for ``seconds`` of sim time from ``t0``, with the blob.

    The target holds the tool where it is at home; the blob's whole cloud goes to the session
    every 1 / CLOUD_RATE s stamped with its instant (None: no cloud, the floor).
    """
    loop = IdealLoop(session, robot.model, robot.home.copy(), DT, feed_velocity=True)
    target = static_target(robot)
    every = round(1.0 / CLOUD_RATE / DT)
    idx = np.arange(0 if blob is None else blob.radii.shape[0])

    def inputs(k: int, t: float, t_ns: int) -> None:
        p, _ = target.at(t)
        session.set_target(robot.target.name, p, robot.rotation, t_ns, t_ns)
        if blob is not None and k % every == 0:
            centres, _ = blob.at(t)
            session.set_cloud(idx, centres, blob.radii, t_ns, t_ns)

    first = round(t0 / DT)
    return loop, loop.run(range(first, first + round(seconds / DT)), inputs)


@dataclass(frozen=True)
class BlobResult:
    """A blob run's figures: PyBullet clearance (blob <-> arm) and what the safety layer did."""

    law: str
    min_clearance: float  # [m] PyBullet's on the real link geometry (< 0: collision)
    collision_samples: int  # steps with clearance < 0
    refused: int  # commands the ideal loop's drive refused (out of limits, not finite)
    statuses: dict[str, int]  # how the QP ended, over the steps
    rows_max: int  # damper rows of a step at most


def run_blob(robot: Robot, law: str, blob: Blob, after: float = 0.5) -> BlobResult:
    """The blob through the shipped session with ``law`` in the ideal loop; PyBullet clearance every step.

    The world's obstacles are the blob's spheres where they are at each step (the cloud the
    session is given is 1 / CLOUD_RATE s old at most, as a camera's).
    """
    from reldist_ros.bench.clearance import ClearanceMeter
    from reldist_ros.bench.laws import make_law_session

    meter = ClearanceMeter(robot, {})
    keys = [("blob", i) for i in range(blob.radii.shape[0])]
    robot.world.clear_obstacles()
    clearances, statuses, rows_max = [], Counter[str](), 0
    loop, steps = blob_loop(robot, make_law_session(robot, law), blob, blob.t_off + after)
    try:
        for step in steps:
            centres, _ = blob.at(step.t)
            robot.world.upsert_obstacles(keys, centres, blob.radii)
            positions = robot.model.compute(step.q).positions
            clearances.append(meter.sample(step.k, step.q, positions, centres, blob.radii))
            r = None if step.command is None else step.command.step
            if r is not None:
                statuses["none" if r.safety is None else r.safety.status] += 1
                rows_max = max(rows_max, 0 if r.damper_rows is None else r.damper_rows.size)
    finally:
        robot.world.clear_obstacles()
    c = np.asarray(clearances)
    return BlobResult(law, float(c.min()), int(np.sum(c < 0)), loop.refused, dict(statuses), rows_max)


def case_row(step: Timed, floor: Timed) -> dict[str, Any]:
    """The figures of one case and its floor."""
    f = floor.percentiles()
    rows = np.asarray(step.rows) if step.rows else np.zeros(1)
    return {
        "case": step.name,
        **step.percentiles(),
        "floor_p50_us": f["p50_us"],
        "floor_p99_us": f["p99_us"],
        "rows_p50": int(np.median(rows)),
        "rows_max": int(rows.max()),
        "kept_p50": int(np.median(step.kept)) if step.kept else 0,
        "qp": dict(step.statuses),
        "steps": len(step.times),
    }


def measure_still(robots: tuple[str, ...], n: int, seconds: float, rounds: int = 10) -> list[dict[str, Any]]:
    """:func:`case_row` of every still case, each case and its floor taking turns ``rounds`` times."""
    pairs = still_cases(robots, n)
    for r in range(rounds):
        for step, floor in pairs[r % len(pairs) :] + pairs[: r % len(pairs)]:
            step.run(seconds / rounds / 2)
            floor.run(seconds / rounds / 2)
    return [case_row(s, f) for s, f in pairs]


def measure_moving(robot_name: str, n: int, seed: int = 0, rounds: int = 10) -> dict[str, Any]:
    """:func:`case_row` of the blob pushed at the forearm: Session.on_state over the whole push.

    The run and its floor (the same loop without the cloud) advance in turns of 1 / ``rounds``
    of the push's duration.
    """
    from reldist_ros.bench.laws import make_law_session

    robot = Robot(robot_name)
    try:
        blob = blob_cloud(robot, seed, n)
        duration = blob.t_off + 0.5
        runs = []
        for b in (blob, None):
            _, steps = blob_loop(robot, make_law_session(robot, "qp"), b, duration)
            runs.append((Timed(f"{robot_name} blob" + ("" if b else " floor"), lambda: None), steps))
        per_round = round(duration / DT) // rounds + 1
        for _ in range(rounds):
            for timed, steps in runs:
                _advance(timed, steps, per_round)
        (step, _), (floor, _) = runs
        return case_row(step, floor)
    finally:
        robot.close()


def _advance(timed: Timed, steps: Iterator[Any], count: int) -> None:
    """``count`` periods of a blob loop into ``timed`` (the session's answer times and results)."""
    for _ in range(count):
        s = next(steps, None)
        if s is None:
            return
        timed.times.append(s.wall_time)
        r = None if s.command is None else s.command.step
        if r is not None:
            timed.statuses["none" if r.safety is None else r.safety.status] += 1
            timed.rows.append(0 if r.damper_rows is None else r.damper_rows.size)
            timed.kept.append(0 if r.safety is None else r.safety.rows)


SECTIONS = (  # (label, owner attribute path from the controller, method)
    ("kinematics", "model", "compute"),
    ("evaluate", "space", "evaluate"),
    ("task solve", "", "_solve"),
    ("damper rows", "", "damper_rows"),
    ("filter", "safety_layer", "filter"),
)
# Inside the filter, module functions (label, module, function): the binding rows (either
# backend's), the QP (its first DAQP solve and what follows), the fallback after a failed QP.
INNER = (
    ("binding rows", "reldist_ros.core.safety.compiled_rows", "binding_rows"),
    ("binding rows", "reldist_ros.core.safety.backend", "binding_rows"),
    ("QP", "reldist_ros.core.safety.qp", "solve_step_compiled"),
    ("QP", "reldist_ros.core.safety.qp", "solve_step"),
    ("slack", "reldist_ros.core.safety.qp", "fallback_step"),
)
LABELS = tuple(dict.fromkeys([label for label, _, _ in SECTIONS + INNER]))


@contextmanager
def _wrapped(ctrl: Controller, times: dict[str, list[float]], calls: Counter[str]) -> Iterator[None]:
    """Time each of :data:`SECTIONS` of ``ctrl`` and :data:`INNER` (restored on exit).

    ``calls["QP solves"]`` counts DAQP's solves.
    """
    import importlib

    import daqp

    restore: list[tuple[Any, str, Any]] = []

    def wrap(owner: Any, name: str, label: str, instance: bool) -> None:
        method = getattr(owner, name)

        def timed(*args: Any, **kw: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return method(*args, **kw)
            finally:
                times[label].append(time.perf_counter() - t0)

        restore.append((owner, name, None if instance else method))
        setattr(owner, name, timed)

    for label, path, name in SECTIONS:
        owner: Any = ctrl
        for part in filter(None, path.split(".")):
            owner = getattr(owner, part)
        wrap(owner, name, label, True)
    for label, module, name in INNER:
        wrap(importlib.import_module(module), name, label, False)
    solve = daqp.solve

    def counted(*args: Any, **kw: Any) -> Any:
        calls["QP solves"] += 1
        return solve(*args, **kw)

    daqp.solve = counted
    try:
        yield
    finally:
        daqp.solve = solve
        for owner, name, original in reversed(restore):
            if original is None:
                delattr(owner, name)
            else:
                setattr(owner, name, original)


def profile_sections(robot: str, n: int, steps: int = 500, seed: int | None = None) -> dict[str, Any]:
    """Where a still case's step goes: the median [us] of each of :data:`LABELS` and of the step.

    Of each label, the median of the steps that call it; also the DAQP solves per step (the
    first QP's and the slack step's box QPs), the damper rows (built, and kept for the QP)
    and the QP's ends over ``steps`` steps.
    """
    base = robot_controller(robot, 0)
    q = configuration(base.model, seed)
    ctrl = cloud_controller(robot, q, n)
    for _ in range(20):
        ctrl.step(q, DT)
    times: dict[str, list[float]] = {label: [] for label in LABELS}
    calls: Counter[str] = Counter()
    step = Timed(robot, _held(ctrl, q))
    with _wrapped(ctrl, times, calls):
        step.run(0.0, steps)
    return {
        "case": step.name,
        "step_us": round(float(np.median(step.times)) * 1e6, 1),
        **{f"{k}_us": round(float(np.median(v)) * 1e6, 1) for k, v in times.items() if v},
        "daqp_per_step": round(calls["QP solves"] / steps, 2),
        # (each QP call solves DAQP once first: the rest are the slack step's box QPs)
        "slack_daqp_per_step": round((calls["QP solves"] - len(times["QP"])) / steps, 2),
        "rows_p50": int(np.median(step.rows)) if step.rows else 0,
        "kept_p50": int(np.median(step.kept)) if step.kept else 0,
        "qp": dict(step.statuses),
    }


def dense_lines(
    still: list[dict[str, Any]], moving: list[dict[str, Any]], profiles: list[dict[str, Any]]
) -> list[str]:
    """The text of ``bench --dense``."""
    lines = [
        f"dense scenes: {DENSE_SPHERES} spheres (radius {RADII[0] * 100:g}-{RADII[1] * 100:g} cm); "
        "step time [us] beside its floor (the same set-up without the cloud), interleaved",
        f"{'case':<22}{'p50':>8}{'p95':>8}{'p99':>8}{'max':>9}{'floor p50':>11}{'floor p99':>11}"
        f"{'rows':>7}{'kept':>6}  qp",
    ]
    for r in still + moving:
        lines.append(
            f"{r['case']:<22}{r['p50_us']:>8.0f}{r['p95_us']:>8.0f}{r['p99_us']:>8.0f}{r['max_us']:>9.0f}"
            f"{r['floor_p50_us']:>11.0f}{r['floor_p99_us']:>11.0f}{r['rows_p50']:>7d}{r['kept_p50']:>6d}  "
            + ", ".join(f"{k} {v}" for k, v in sorted(r["qp"].items()))
        )
    for p in profiles:
        parts = ", ".join(f"{label} {p[label + '_us']:.0f}" for label in LABELS if label + "_us" in p)
        lines.append(
            f"profile {p['case']} (medians, us): step {p['step_us']:.0f}: {parts}; rows {p['rows_p50']}, "
            f"kept {p['kept_p50']}; DAQP solves per step {p['daqp_per_step']:g} "
            f"({p['slack_daqp_per_step']:g} in the slack step)"
        )
    return lines
