"""The trap benchmark: local minima of the reactive law, and the recovery along an OMPL path (issue 12).

Seeded trap scenes: a still target behind obstacle spheres, the arm at home in front of them.

* ``patch`` (LWR): a 30 x 30 cm patch of 49 spheres (r = 4 cm) halfway between the pen tip and a
  target 35-45 cm away, in a seeded horizontal direction.
* ``wall`` (LWR): a 50 x 20 cm wall of spheres there.
* ``pocket`` (LWR): a U-shaped pocket open towards the tip (a patch and two side walls), the
  target behind its bottom.
* ``patch`` (Baxter): the cup target 30-35 cm back towards the torso (seeded 0-0.3 rad to -y), a
  30 x 30 cm patch of spheres in between; the bottle hand follows above the cup. (Not the
  issue's "reaching behind its other arm": the bottle arm moves with the cup, and of 18 cup
  targets tried to the right of and behind it, inside its arch and beyond, the reactive law
  reached or crept on to every one, or no configuration met the goals clear of the other arm.)

Each case is first checked: the reactive law alone (``recovery: detect``) must stall (the
detector says local minimum and the tip goal error stays above 5 mm), and the planner must
find a path offline, with 5 s to spare (:func:`reldist_ros.core.planner.plan`). A case that
fails either check is not a trap case and is reported as skipped.

Then both run in the core's ideal loop (q_next = q_cmd, 500 Hz, as safety_bench's core mode)
through a :class:`~reldist_ros.core.session.Session`: reactive only (``recovery: detect``) and
with recovery (``recovery: plan``; the planner process runs in wall time, so this run is paced
at real time: a step every 2 ms of the wall clock). Metrics: success (tip goal error < 5 mm at
the end and clearance > 0 throughout), time to goal [s of sim time] (from the target's
appearance until the tip error stays below 5 mm), planning time (wall, request to result)
p50/p95, and the loop rate [Hz] and step time p99 [us] while a plan is in flight against the
rest. Clearance: the sphere model every step, and PyBullet's (the URDF geometry) every 10 ms
while the spheres are within 5 cm. The session bounds its commands by the robot file's
acceleration and jerk limits (core/limits.py); each run counts the commands above v_max and
those whose velocity changed by more than a_max DT (1 + 1e-6) on some joint (0 expected), and
gives its commanded motion (:func:`reldist_ros.bench.metrics.motion_columns`: peak |a| /
a_max, jerk p99, reversals per second of the worst joint); the table the worst of each.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.analysis.quiet import quiet_stdout
from reldist_ros.bench.clearance import sphere_distances
from reldist_ros.bench.loop import ACCEL_TOLERANCE, IdealLoop
from reldist_ros.bench.metrics import largest, motion_columns, percentile
from reldist_ros.core.config import load_robot, quaternion_matrix
from reldist_ros.core.minima import Phase
from reldist_ros.core.planner import PlanRequest, PlanResult, plan
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.session import Session
from reldist_ros.sim.world import World

FloatArray = npt.NDArray[np.float64]

DT_NS = 2_000_000  # [ns] 500 Hz
SUCCESS = 0.005  # [m] tip goal error of a reached goal
RADIUS = 0.04  # [m] of the trap spheres
SPACING = 0.05  # [m] between them
PATCH = 7  # spheres along each side of a patch (and of a pocket's bottom)
DURATION = 20.0  # [s] of sim time at most per run with recovery (it ends 0.5 s after reaching the goal)
REACTIVE_DURATION = 8.0  # [s] of sim time of a reactive-only run (stalled by 3-4 s in every case)
STALL_CHECK = 4.0  # [s] the reactive-only run of the check
OFFLINE_TIME = 5.0  # [s] the offline plan's budget
PYBULLET_NEAR = 0.05  # [m] sphere clearance below which PyBullet measures

START_GAP = 0.01  # [m] a case's spheres are at least this far from the arm at home (sphere model)
KINDS = {"lwr": ("patch", "wall", "pocket"), "baxter": ("patch",)}
BAXTER_ANGLE = math.pi  # the cup target goes this way (-x: back towards the torso)
BAXTER_DISTANCE = (0.3, 0.35)  # [m]


@dataclass(frozen=True)
class TrapCase:
    """A still target behind obstacle spheres."""

    robot: str
    kind: str
    seed: int
    target: FloatArray  # (3,) [m] target position
    rotation: FloatArray  # (3, 3) target orientation (the robot file's initial one)
    centres: FloatArray  # (E, 3) [m]
    radii: FloatArray  # (E,) [m]

    @property
    def name(self) -> str:
        """``<robot>_<kind>_<seed>``."""
        return f"{self.robot}_{self.kind}_{self.seed}"


def _grid(centre: FloatArray, u: FloatArray, v: FloatArray, nu: int, nv: int) -> FloatArray:
    """Sphere centres (nu * nv, 3) on a grid in the plane of ``u`` and ``v`` around ``centre``."""
    a = (np.arange(nu) - (nu - 1) / 2) * SPACING
    b = (np.arange(nv) - (nv - 1) / 2) * SPACING
    return np.array([centre + x * u + y * v for x in a for y in b])


def make_case(robot: str, kind: str, seed: int, model: RobotModel | None = None) -> TrapCase:
    """The seeded trap case ``kind`` of ``robot``."""
    spec = load_robot(robot)
    model = model or RobotModel(spec)
    rng = np.random.default_rng([seed, sum(map(ord, kind))])
    state = model.compute(model.home)
    task = max((g for g in spec.goals if not g.attach), key=lambda g: g.weight)  # the session's task goal
    tip = state.positions[model.point_index(task.point)]
    t = spec.targets[0]
    rotation = quaternion_matrix(t.orientation)
    z = np.array([0.0, 0.0, 1.0])
    side = 1.0 if seed % 2 == 0 else -1.0
    if robot == "lwr":
        # About +-y, seeded, and not away from the base (the LWR reaches 0.75 m with the pen down).
        angle = side * (math.pi / 2 + rng.uniform(0.0, 0.5))
        distance = rng.uniform(0.35, 0.45)
    else:
        # Turned towards -y only: towards +y the patch stood in the left forearm at home.
        angle = BAXTER_ANGLE + rng.uniform(0.0, 0.3)
        distance = rng.uniform(*BAXTER_DISTANCE)
    u = np.array([math.cos(angle), math.sin(angle), 0.0])  # tip -> target
    v = np.cross(z, u)
    target = tip + distance * u
    middle = tip + 0.5 * distance * u
    # (7 wide: the controller with bounded accelerations slides round the 5 x 5 patch of
    # issue 12, 25 x 25 cm, and every 9 x 4 wall and pocket of it, reactively and clear.)
    if kind == "patch":
        centres = _grid(middle, v, z, PATCH, PATCH)
    elif kind == "wall":
        centres = _grid(middle, v, z, 11, 5)
    elif kind == "pocket":
        bottom = _grid(middle, v, z, PATCH, PATCH)
        side = (PATCH - 1) / 2 * SPACING + 0.02
        walls = [
            _grid(middle - (0.06 + 0.05 * k) * u + s * side * v, u, z, 1, PATCH)
            for k in range(3)
            for s in (-1.0, 1.0)
        ]
        centres = np.vstack([bottom, *walls])
    else:
        raise ValueError(f"unknown trap kind {kind!r}; kinds: {KINDS}")
    return TrapCase(robot, kind, seed, target, rotation, centres, np.full(centres.shape[0], RADIUS))


# ---------------------------------------------------------------- runs
def _session(case: TrapCase, recovery: str, planner: str) -> Session:
    spec = load_robot(case.robot)
    s = Session(spec, {"initial_target": "current", "recovery": recovery, "planner": planner})
    for k, (c, r) in enumerate(zip(case.centres, case.radii, strict=True)):
        s.space.add_obstacle(("trap", k), c, float(r))
    return s


class _Clearance:
    """Sphere-model clearance every step, PyBullet's every 10 ms while near (module docstring)."""

    def __init__(self, case: TrapCase, session: Session) -> None:
        with quiet_stdout():
            self.world = World.from_spec(session.spec)
        self.world.upsert_obstacles(
            [("trap", k) for k in range(case.radii.shape[0])], case.centres, case.radii
        )
        self.collision = np.nonzero(session.model.radii > 0)[0]
        self.point_radii = session.model.radii[self.collision]
        self.centres, self.radii = case.centres, case.radii
        self.sphere = math.inf
        self.pybullet = math.inf

    def sample(self, k: int, q: FloatArray, positions: FloatArray) -> None:
        d = sphere_distances(positions[self.collision], self.point_radii, self.centres, self.radii)
        sphere = float(d.min())
        self.sphere = min(self.sphere, sphere)
        if sphere < PYBULLET_NEAR and k % 5 == 0:
            self.world.reset(q)
            self.pybullet = min(self.pybullet, self.world.clearance(max_distance=1.0))

    def close(self) -> None:
        self.world.close()


def run(
    case: TrapCase,
    recovery: str,
    duration: float = DURATION,
    paced: bool = False,
    planner: str = "RRTConnect",
    stop_when_reached: bool = True,
) -> dict[str, Any]:
    """One run of ``case`` in the ideal loop; its metrics (module docstring)."""
    s = _session(case, recovery, planner)
    meter = _Clearance(case, s)
    model = s.model
    first = s.on_state(model.home.copy(), 0, 0)  # (holding the pose: the stream starts from rest)
    s.set_target("target", case.target, case.rotation, 0, 0)
    start = np.zeros(model.nv) if first is None else first.velocity  # (the commands at DT_NS k)
    loop = IdealLoop(s, model, model.home.copy(), DT_NS * 1e-9, velocity=start)
    errors: list[float] = []
    planning_steps: list[float] = []
    other_steps: list[float] = []
    reached_at = None
    stalled = False
    wall0 = time.perf_counter()
    tick = wall0
    starts: list[tuple[float, bool]] = []  # (wall start [s], planning) of every step
    n = round(duration * 1e9 / DT_NS)
    try:
        for step in loop.run(range(1, n + 1)):
            k, cmd = step.k, step.command
            assert cmd is not None and cmd.step is not None
            if loop.refused:
                raise AssertionError(f"{case.name}: a non-finite or out-of-limits command")
            r = cmd.step
            err = s.direct_error(r)
            errors.append(err)
            stalled |= s.stall.stalled
            meter.sample(k, loop.q, r.state.positions)
            rec = s.recovery
            planning = rec is not None and rec.phase is Phase.PLANNING
            (planning_steps if planning else other_steps).append(step.wall_time)
            starts.append((step.wall_start, planning))
            if err < SUCCESS:
                if reached_at is None:
                    reached_at = k * DT_NS * 1e-9
            else:
                reached_at = None
            if stop_when_reached and reached_at is not None and k * DT_NS * 1e-9 - reached_at > 0.5:
                break
            if paced:
                tick = _pace(tick)
        rec = s.recovery
        plan_times = list(rec.plan_times) if rec is not None else []
        compute_times = list(rec.compute_times) if rec is not None else []
        status = s.status().values
    finally:
        s.close()
        meter.close()
    clearance = min(meter.sphere, meter.pybullet)
    loop_rate, loop_other = _loop_rates(starts)
    return {
        "case": case.name,
        "robot": case.robot,
        "kind": case.kind,
        "recovery": recovery,
        "success": bool(errors[-1] < SUCCESS and clearance > 0.0),
        "final_error_mm": errors[-1] * 1e3,
        "time_to_goal_s": reached_at,
        "min_clearance_sphere_mm": meter.sphere * 1e3,
        "min_clearance_pybullet_mm": None if math.isinf(meter.pybullet) else meter.pybullet * 1e3,
        "stalled": stalled,
        "plan_times_s": plan_times,
        "plan_compute_s": compute_times,
        "plans": int(status.get("recovery/plans", 0)),
        "loop_rate_hz_planning": loop_rate,
        "loop_rate_hz_other": loop_other if paced else None,
        "step_us_p99_planning": percentile(planning_steps, 99, 1e6),
        "step_us_p99_other": percentile(other_steps, 99, 1e6),
        "step_us_p50_other": percentile(other_steps, 50, 1e6),
        "wall_s": time.perf_counter() - wall0,
        **_stream_columns(loop, s.spec.joints),
    }


def _pace(tick: float) -> float:
    """Sleep until one period after ``tick`` on the wall clock; the next tick (no catching up)."""
    tick += DT_NS * 1e-9
    delay = tick - time.perf_counter()
    if delay > 0:
        time.sleep(delay)
        return tick
    return time.perf_counter()  # behind: do not try to catch up


def _loop_rates(starts: Sequence[tuple[float, bool]]) -> tuple[float | None, float | None]:
    """Loop rate [Hz] while planning and otherwise: 1 / the mean period between step starts."""
    periods = np.diff([w for w, _ in starts])
    flags = np.array([f for _, f in starts[1:]], dtype=bool)
    loop_rate = float(1.0 / periods[flags].mean()) if flags.sum() > 1 else None
    loop_other = float(1.0 / periods[~flags].mean()) if (~flags).sum() > 1 else None
    return loop_rate, loop_other


def _stream_columns(loop: IdealLoop, joints: Sequence[str]) -> dict[str, Any]:
    """The commanded motion of a run, and its commands above a drive's limits (counted)."""
    model = loop.model
    velocities = np.array(loop.commands)
    stream_t = np.arange(len(velocities), dtype=np.float64) * (DT_NS * 1e-9)
    motion = motion_columns(stream_t, velocities, model.a_max, joints)
    # The velocity limit of a drive, counted (not refused) above v_max (1 + ACCEL_TOLERANCE).
    too_fast = np.abs(velocities[1:]) > model.v_max * (1.0 + ACCEL_TOLERANCE)
    return {
        **motion,
        "accel_violations": loop.accel_violations,
        "velocity_violations": int(np.count_nonzero(too_fast.any(axis=1))),
    }


def check_case(case: TrapCase) -> tuple[bool, str, PlanResult | None]:
    """Whether ``case`` is a trap: clear of the arm at home, the reactive law stalls, a plan exists."""
    home_model = RobotModel(load_robot(case.robot))
    positions = home_model.compute(home_model.home).positions[home_model.radii > 0]
    gap = (
        np.linalg.norm(positions[:, None] - case.centres[None], axis=2)
        - home_model.radii[home_model.radii > 0][:, None]
    )
    if float((gap - case.radii[None]).min()) < START_GAP:
        return False, f"the spheres are within {START_GAP * 100:.0f} cm of the arm at home", None
    reactive = run(case, "detect", duration=STALL_CHECK, stop_when_reached=True)
    if not reactive["stalled"] or reactive["final_error_mm"] < SUCCESS * 1e3:
        return False, f"the reactive law does not stall (error {reactive['final_error_mm']:.1f} mm)", None
    spec = load_robot(case.robot)
    s = _session(case, "detect", "RRTConnect")
    s.on_state(s.model.home.copy(), 0, 0)
    s.set_target("target", case.target, case.rotation, 0, 0)
    loop = IdealLoop(s, s.model, s.model.home.copy(), DT_NS * 1e-9)
    for step in loop.run(range(1, round(STALL_CHECK * 1e9 / DT_NS))):  # the stalled configuration
        assert step.command is not None
    q = loop.q
    goals = s.space.world_goals.copy()
    result = plan(
        RobotModel(spec),
        PlanRequest(q, goals, case.centres, case.radii, time_limit=OFFLINE_TIME, attempts=1),
    )
    if not result.ok:
        return False, f"no offline plan: {result.reason}", result
    return True, "", result


# ---------------------------------------------------------------- tables
def aggregate(runs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per robot and recovery mode: success rate, time to goal, planning times, loop rate."""
    rows = []
    for robot in sorted({r["robot"] for r in runs}):
        for mode in ("detect", "plan"):
            rs = [r for r in runs if r["robot"] == robot and r["recovery"] == mode]
            if not rs:
                continue
            times = [r["time_to_goal_s"] for r in rs if r["success"]]
            plans = [t for r in rs for t in r["plan_times_s"]]
            computes = [t for r in rs for t in r["plan_compute_s"]]
            rates = [r["loop_rate_hz_planning"] for r in rs if r["loop_rate_hz_planning"]]
            others = [r["loop_rate_hz_other"] for r in rs if r["loop_rate_hz_other"]]
            p99p = [r["step_us_p99_planning"] for r in rs if r["step_us_p99_planning"]]
            p99o = [r["step_us_p99_other"] for r in rs if r["step_us_p99_other"]]
            rows.append(
                {
                    "robot": robot,
                    "mode": "reactive only" if mode == "detect" else "with recovery",
                    "cases": len(rs),
                    "success_rate": sum(r["success"] for r in rs) / len(rs),
                    "time_to_goal_s_median": percentile(times, 50),
                    "plan_s_p50": percentile(plans, 50),
                    "plan_s_p95": percentile(plans, 95),
                    "plan_compute_s_p50": percentile(computes, 50),
                    "plan_compute_s_p95": percentile(computes, 95),
                    "plans": len(plans),
                    "loop_hz_planning_median": percentile(rates, 50),
                    "loop_hz_planning_min": min(rates) if rates else None,
                    "loop_hz_other_median": percentile(others, 50),
                    "step_us_p99_planning": max(p99p) if p99p else None,
                    "step_us_p99_other": max(p99o) if p99o else None,
                    "min_clearance_mm": min(
                        min(r["min_clearance_sphere_mm"], r["min_clearance_pybullet_mm"] or math.inf)
                        for r in rs
                    ),
                    "peak_accel_ratio_max": largest([r.get("peak_accel_ratio") for r in rs]),
                    "jerk_p99_max": largest([r.get("jerk_p99") for r in rs]),
                    "reversals_per_s_max": largest([r.get("reversals_per_s") for r in rs]),
                    "accel_violations": sum(r.get("accel_violations", 0) for r in rs),
                }
            )
    return rows


def show(x: float | None, fmt: str = "{:.2f}") -> str:
    """A table cell: ``-`` for None, else ``x`` formatted by ``fmt``."""
    return "-" if x is None else fmt.format(x)


def markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The side-by-side table."""
    out = [
        "| robot | mode | cases | success | time to goal [s] (median) | plan latency p50 / p95 [s] | "
        "planner compute p50 / p95 [s] | "
        "loop [Hz] planning: median (min) / otherwise: median | step p99 planning / other [us] | "
        "min clearance [mm] | peak a/a_max | jerk p99 [rad/s^3] | rev/s | accel. viol. |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['robot']} | {r['mode']} | {r['cases']} | {r['success_rate']:.0%} | "
            f"{show(r['time_to_goal_s_median'])} | {show(r['plan_s_p50'])} / {show(r['plan_s_p95'])} | "
            f"{show(r['plan_compute_s_p50'])} / {show(r['plan_compute_s_p95'])} | "
            f"{show(r['loop_hz_planning_median'], '{:.0f}')} ({show(r['loop_hz_planning_min'], '{:.0f}')}) / "
            f"{show(r['loop_hz_other_median'], '{:.0f}')} | {show(r['step_us_p99_planning'], '{:.0f}')} / "
            f"{show(r['step_us_p99_other'], '{:.0f}')} | {r['min_clearance_mm']:.1f} | "
            f"{show(r.get('peak_accel_ratio_max'))} | {show(r.get('jerk_p99_max'), '{:.0f}')} | "
            f"{show(r.get('reversals_per_s_max'))} | {r.get('accel_violations', '-')} |"
        )
    return "\n".join(out)


def compare_planners(
    cases: Sequence[TrapCase],
    planners: Sequence[str],
    repeats: int,
    time_limit: float,
    log: Callable[[str], None],
) -> list[dict[str, Any]]:
    """Offline, from each case's stalled configuration: success, plan time and path length per planner."""
    rows = []
    starts = {}
    for case in cases:
        ok, why, first = check_case(case)
        if ok and first is not None:
            starts[case.name] = (case, first.path[0])
        else:
            log(f"{case.name}: skipped ({why})")
    models = {r: RobotModel(load_robot(r)) for r in {c.robot for c, _ in starts.values()}}
    for name in planners:
        times: list[float] = []
        lengths: list[float] = []
        solved = 0
        n = 0
        for case, q0 in starts.values():
            model = models[case.robot]
            s = _session(case, "detect", name)
            s.set_target("target", case.target, case.rotation, 0, 0)
            s.on_state(q0, 0, 0)
            goals = s.space.world_goals.copy()
            for rep in range(repeats):
                req = PlanRequest(
                    q0,
                    goals,
                    case.centres,
                    case.radii,
                    time_limit=time_limit,
                    planner=name,
                    seed=rep,
                    attempts=1,
                )
                res = plan(model, req)
                n += 1
                times.append(res.total_time)
                if res.ok:
                    solved += 1
                    lengths.append(float(np.linalg.norm(np.diff(res.path, axis=0), axis=1).sum()))
        rows.append(
            {
                "planner": name,
                "runs": n,
                "success_rate": solved / n if n else None,
                "time_s_p50": percentile(times, 50),
                "time_s_p95": percentile(times, 95),
                "path_rad_median": percentile(lengths, 50),
            }
        )
        log(f"{name}: {rows[-1]}")
    return rows
