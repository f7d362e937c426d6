"""A ball pushed at the forearm, seen only through the camera: camera -> perception -> controller.

:func:`forearm_push` is a push case (bench/cases.py's shape): a 12 cm ball appears 32 cm
(surface distance) from the LWR's forearm, comes at it at 0.5 m/s in a seeded direction
perpendicular to the link and on the camera's side of it (a ball behind the arm is hidden by
it from one camera), stops where the forearm was for 1 s and goes back.

:func:`run_camera_push` runs it in the ideal loop (every 2 ms, lock-step: the shipped
:class:`~reldist_ros.core.session.Session`), and the ball is never given to the session:
every 1 / ``rate`` s the sim camera renders its own world (the arm at the state's q, the
ball where it is), the perception pipeline turns the frame into spheres at that q, and the
session gets them as the whole obstacle cloud stamped with the frame's instant, ``latency``
later (the node's processing and the transport). PyBullet measures the clearance between the
real ball and the arm every step. With avoidance ``none`` (law ``off``) the same inputs
collide: the counterfactual.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from reldist_ros.bench.cases import AFTER, HOLD, START_GAP, T_APPEAR, _perpendicular, _timed, static_target
from reldist_ros.bench.clearance import CLEARANCE_CAP, ClearanceMeter
from reldist_ros.bench.core_run import tip_vertex
from reldist_ros.bench.laws import make_law_session
from reldist_ros.bench.loop import IdealLoop
from reldist_ros.bench.robot import Robot
from reldist_ros.bench.schedule import DT, Case, ObstaclePath
from reldist_ros.core.session import Session
from reldist_ros.perception.pipeline import Pipeline, PipelineConfig
from reldist_ros.perception.pose import pose_matrix
from reldist_ros.sim.camera import DepthCamera, Intrinsics
from reldist_ros.sim.world import World

CAMERA_POSE = (1.6, 0.9, 1.0, -0.382, -0.729, 0.5031, 0.2636)  # the camera node's default
BALL_RADIUS = 0.06  # [m] the 12 cm ball
FOREARM = "link5_0"
# the collision point the ball comes at


def forearm_push(robot: Robot, seed: int, speed: float = 0.5, radius: float = BALL_RADIUS) -> Case:
    """The seeded push of a ball at the forearm, from the camera's side (see the module docstring)."""
    i = robot.model.point_index(FOREARM)
    p = robot.state.positions[i].copy()
    to_camera = np.asarray(CAMERA_POSE[:3]) - p
    rng = np.random.default_rng(seed)
    for _ in range(1000):
        n = _perpendicular(rng, robot.axis(i))
        start = p + n * (robot.model.radii[i] + radius + START_GAP)
        if n @ to_camera > 0.3 * np.linalg.norm(to_camera) and robot.probe(start, radius) > 0.1:
            break
    else:  # pragma: no cover - some perpendicular always faces the camera
        raise RuntimeError("no push direction on the camera's side")
    path = _timed(T_APPEAR, speed, [start, p, start], [HOLD, 0.0])
    t_off = float(path.times[-1])
    ball = ObstaclePath(("ball", 0), radius, path)
    return Case(robot.name, "camera_push", speed, seed, t_off + AFTER, (ball,), static_target(robot),
                T_APPEAR, t_off, FOREARM)  # fmt: skip


@dataclass(frozen=True)
class CameraPushResult:
    """One run's figures."""

    law: str
    min_clearance: float  # [m] PyBullet, ball <-> arm (< 0: collision)
    collision_samples: int  # control steps with clearance < 0
    frames: int  # camera frames rendered
    max_spheres: int  # spheres in one frame at most
    max_tip_error: float  # [m] while the ball is out of the way (before it appears)
    self_spheres_near: int  # spheres within 2 cm of the arm's spheres, over all frames


def run_camera_push(
    robot: Robot,
    case: Case,
    law: str,
    rate: float = 30.0,
    latency: float = 0.02,
    size: tuple[int, int] = (320, 240),
    thickness: float | None = None,
    order: str = "sorted",
) -> CameraPushResult:
    """Run ``case`` with ``law``; the session sees the ball only through camera frames (module docstring).

    ``thickness``: the pipeline's (None: its default). ``order``: how each frame's spheres are
    numbered (:func:`cloud_order`; the pipeline's are sorted by voxel).
    """
    session: Session = make_law_session(robot, law)
    model = robot.model
    pipeline = Pipeline(model, PipelineConfig() if thickness is None else PipelineConfig(thickness=thickness))
    world_from_cam = pose_matrix(CAMERA_POSE)
    meter = ClearanceMeter(robot, {})
    robot.world.clear_obstacles()
    loop = IdealLoop(session, model, robot.home.copy(), DT, feed_velocity=True)
    pending: deque[tuple[int, np.ndarray, np.ndarray, np.ndarray, int]] = deque()  # (due, index, c, r, stamp)
    frame_every = 1.0 / rate
    counts = {"frames": 0, "max_spheres": 0, "near": 0}
    order_rng = np.random.default_rng(case.seed)
    with World.from_spec(robot.spec, gravity=False) as camera_world:
        camera = DepthCamera(camera_world, CAMERA_POSE, Intrinsics(*size))

        def inputs(k: int, t: float, t_ns: int) -> None:
            p, _ = case.target.at(t)
            session.set_target(robot.target.name, p, robot.rotation, t_ns, t_ns)
            if t + 1e-9 >= counts["frames"] * frame_every:
                _frame(k, t, t_ns)
            while pending and pending[0][0] <= t_ns:
                _, index, centres, radii, stamp = pending.popleft()
                session.set_cloud(index, centres, radii, stamp, t_ns)

        def _frame(k: int, t: float, t_ns: int) -> None:
            keys, centres, radii, _ = case.obstacles_at(t)
            camera_world.clear_obstacles()
            if keys:
                camera_world.upsert_obstacles(keys, centres, radii)
            camera_world.reset(loop.q)
            pts = camera.points().reshape(-1, 3)
            frame = pipeline.process(pts[np.isfinite(pts[:, 2])], world_from_cam, loop.q)
            counts["frames"] += 1
            counts["max_spheres"] = max(counts["max_spheres"], frame.spheres)
            arm_c, arm_r = pipeline.robot_spheres(loop.q)
            if frame.spheres:
                gap = np.linalg.norm(frame.centres[:, None] - arm_c[None], axis=2) - frame.radii[:, None]
                gap -= arm_r[None] - pipeline.config.padding
                # a sphere of the arm itself (not of the ball) is one whose points are not on the ball
                on_ball = _on_ball(frame.centres, frame.radii, centres, radii)
                counts["near"] += int(np.sum((gap.min(axis=1) < 0.02) & ~on_ball))
            perm, index = cloud_order(order, frame.spheres, counts["frames"], order_rng)
            pending.append((t_ns + round(latency * 1e9), index, frame.centres[perm], frame.radii[perm], t_ns))

        clearances, tips = [], []
        for step in loop.run(range(round(case.duration / DT) + 1), inputs):
            q, t = step.q, step.t
            keys, centres, radii, _ = case.obstacles_at(t)
            robot.world.clear_obstacles()
            if keys:
                robot.world.upsert_obstacles(keys, centres, radii)
            positions = model.compute(q).positions
            clearances.append(meter.sample(step.k, q, positions, centres, radii) if keys else CLEARANCE_CAP)
            if t < case.t_on:
                tips.append(
                    float(np.linalg.norm(positions[robot.tip_point] - tip_vertex(robot, case, t, positions)))
                )
    robot.world.clear_obstacles()
    c = np.array(clearances)
    return CameraPushResult(
        law,
        float(c.min()),
        int(np.sum(c < 0)),
        counts["frames"],
        counts["max_spheres"],
        max(tips) if tips else 0.0,
        counts["near"],
    )


CLOUD_ORDERS = ("sorted", "shuffled", "fresh")
FRESH_OFFSET = 100_000  # "fresh": every other frame's indices start here (clouds are smaller)


def cloud_order(order: str, n: int, frame: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """How frame ``frame``'s ``n`` spheres go out: (the permutation (n,) of them, their indices (n,)).

    ``sorted``: as they come, numbered 0..n-1 (the pipeline's voxel order); ``shuffled``: in
    a random order every frame, numbered 0..n-1, so that index i is another sphere each time;
    ``fresh``: as they come, numbered with indices the previous frame did not use (a
    pipeline that numbers its clusters anew; ``n`` < FRESH_OFFSET).
    """
    if order not in CLOUD_ORDERS:
        raise ValueError(f"cloud order {order!r}: one of {CLOUD_ORDERS}")
    perm = rng.permutation(n) if order == "shuffled" else np.arange(n)
    return perm, np.arange(n) + (FRESH_OFFSET * (frame % 2) if order == "fresh" else 0)


def _on_ball(centres: np.ndarray, radii: np.ndarray, balls: np.ndarray, ball_radii: np.ndarray) -> np.ndarray:
    """(k,) whether each output sphere's centre lies within its own radius of a ball's surface."""
    if not ball_radii.shape[0]:
        return np.zeros(centres.shape[0], dtype=bool)
    d = np.abs(np.linalg.norm(centres[:, None] - balls[None], axis=2) - ball_radii[None])
    return np.any(d <= radii[:, None] + 0.01, axis=1)


def run_system_camera_push(
    robot: Robot, case: Case, law: str, work: Path, size: tuple[int, int] = (320, 240), realtime: bool = True
) -> tuple[float, int, dict[str, Any]]:
    """The case through the processes: (min clearance [m], collision samples, extras).

    The extras: run_system_case's (``control_rate_hz``, ``command_gap_max_ms``, the reaction
    chain, ``drive_faults``: the commands the sim's strict drive refused) and the commanded
    motion's (bench/metrics.py ``motion_columns``: ``peak_accel_ratio`` of a_max differencing the
    commands, ``drive_accel_ratio`` as the drive judges them, ``reversals_per_s``).

    sim + controller + replay of the case's markers + camera + perception + record, each its
    own process (bench/system.py). The sim and the camera take the ball's markers; the
    controller's ``obstacles`` are remapped away, so it sees the ball only on ``obstacle_cloud``
    from the perception node; the sim's ``obstacle_cloud`` is remapped away, so its clearance
    (recorded sim/clearance) is to the real ball. ``realtime`` (default): every process on the
    wall clock, as on a robot; lock-step: the sim does not wait for the camera, whose frames
    then come later in sim time the faster the loop runs.
    """
    from reldist_ros.bench.system_runs import LEAD_IN, run_system_case, write_case_bag

    work.mkdir(parents=True, exist_ok=True)
    bag = work / f"{case.name}_input_{'realtime' if realtime else 'lockstep'}"
    if not bag.exists():
        write_case_bag(case, robot, bag, lead_in=LEAD_IN["realtime" if realtime else "lockstep"])
    pose = list(CAMERA_POSE)
    extra = (
        ("camera", "camera", {"camera_pose": pose, "width": size[0], "height": size[1], "rate": 30.0}),
        ("perception", "perception", {"camera_pose": pose}),
    )
    remaps = {
        "sim": ["-r", "obstacle_cloud:=sim/obstacle_cloud_unused"],
        "controller": ["-r", "obstacles:=camera_only/obstacles_unused"],
    }
    trace, info = run_system_case(
        robot,
        case,
        law,
        bag,
        work / f"{case.name}_{law}",
        realtime=realtime,
        processes=extra,
        ros_args=remaps,
    )
    from reldist_ros.bench.metrics import motion_columns

    c = trace.clearance
    motion = motion_columns(
        trace.command_t,
        trace.command_velocity,
        robot.model.a_max,
        robot.spec.joints,
        trace.command_measured_velocity,
    )
    return float(c.min()) if c.size else CLEARANCE_CAP, int(np.sum(c < 0)), info | motion


@dataclass(frozen=True)
class CameraTaskResult:
    """lwr_s2's task with or without the camera watching the arm (nothing else in view)."""

    camera: bool
    tip_error_mean: float  # [m]
    tip_error_max: float  # [m]
    frames: int
    spheres: int  # spheres that reached the controller, all frames
    near: int  # of them within 2 cm of the arm's spheres


def run_camera_task(
    seconds: float = 12.0, camera: bool = True, rate: float = 30.0, size: tuple[int, int] = (320, 240)
) -> CameraTaskResult:
    """lwr_s2_moving in the ideal loop; ``camera``: every frame's spheres go to the session as the cloud.

    Nothing but the arm is in view, so every sphere that reaches the controller is a failure
    of the self-filter (counted, and those within 2 cm of the arm's spheres).
    """
    from reldist_ros.core.config import load_robot, quaternion_matrix
    from reldist_ros.scenarios import load_scenario

    spec = load_robot("lwr")
    scenario = load_scenario("lwr_s2_moving", 0, spec)
    session = Session(spec, {"recovery": "off"})
    model = session.model
    pipeline = Pipeline(model)
    world_from_cam = pose_matrix(CAMERA_POSE)
    loop = IdealLoop(session, model, model.home.copy(), DT, feed_velocity=True)
    counts = {"frames": 0, "spheres": 0, "near": 0}
    errors: list[float] = []
    with World.from_spec(spec, gravity=False) as camera_world:
        cam = DepthCamera(camera_world, CAMERA_POSE, Intrinsics(*size))

        def inputs(k: int, t: float, t_ns: int) -> None:
            for name, (p, quat) in scenario.scene(t).targets.items():
                session.set_target(name, np.array(p), quaternion_matrix(quat), t_ns, t_ns)
            if camera and t + 1e-9 >= counts["frames"] / rate:
                camera_world.reset(loop.q)
                pts = cam.points().reshape(-1, 3)
                frame = pipeline.process(pts[np.isfinite(pts[:, 2])], world_from_cam, loop.q)
                counts["frames"] += 1
                counts["spheres"] += frame.spheres
                if frame.spheres:
                    arm_c, arm_r = pipeline.robot_spheres(loop.q)
                    gap = np.linalg.norm(frame.centres[:, None] - arm_c[None], axis=2) - frame.radii[:, None]
                    counts["near"] += int(
                        np.sum((gap - (arm_r[None] - pipeline.config.padding)).min(axis=1) < 0.02)
                    )
                session.set_cloud(np.arange(frame.spheres), frame.centres, frame.radii, t_ns, t_ns)

        for step in loop.run(range(round(seconds / DT)), inputs):
            if step.t >= 1.0:  # after the first second's approach to the seam
                errors.append(float(session.status().values["goal_error_m"]))
    e = np.array(errors)
    return CameraTaskResult(
        camera, float(e.mean()), float(e.max()), counts["frames"], counts["spheres"], counts["near"]
    )
