"""Perception benchmark: the perception node on the recorded 640 x 480 camera stream at 30 Hz.

    perception_bench                          # 20 s of lwr_s2_camera, looped: latency, CPU, spheres
    perception_bench --seconds 60 --json
    perception_bench --offline --voxels --spheres   # the node's work, the figures behind the defaults
    perception_bench --task                   # lwr_s2 with the camera watching the arm alone
    perception_bench --push 3                 # a ball at the forearm seen only through the camera
    perception_bench --push 3 --system --size 320x240   # ... through the processes, real time
    perception_bench --record bags/lwr_s2_camera --stream-seconds 3   # re-record the shipped bag
    perception_bench --cloud-input            # the controller's intake of a 400-sphere cloud

The default run starts the ``perception`` and ``replay`` executables and prints, from a probe
in this process: cloud arrival -> spheres published p50 / p95 / max, the node's CPU share of
one core (/proc), spheres per frame (issue #20's targets: p95 <= 20 ms, <= 60 % of a core).
``--voxels`` times the two voxelizations, ``--spheres`` the controller's step with the
spheres one recorded frame gives at several voxel sizes, ``--cloud-input`` the controller's
intake of a 400-sphere cloud (each sphere matched to the previous cloud's by place), sorted
and shuffled. ``--push`` and ``--task`` run in the ideal loop (``--order``: the push's clouds numbered
as the pipeline does, shuffled or afresh every frame); ``--push --system`` through the
processes in real time. A thin command line over
:mod:`reldist_ros.bench.perception` and :mod:`reldist_ros.bench.camera_stream`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys

from reldist_ros.bench.processes import strip_ros_args


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``perception_bench``."""
    parser = argparse.ArgumentParser(prog="perception_bench", description=__doc__.splitlines()[0])
    parser.add_argument("--bag", default="lwr_s2_camera", help="camera bag (default: the shipped one)")
    parser.add_argument("--seconds", type=float, default=20.0, help="measured window [s]")
    parser.add_argument("--json", action="store_true", help="the figures as JSON")
    parser.add_argument("--external", action="store_true", help="the probe also times the clouds' receipt")
    parser.add_argument("--voxels", action="store_true", help="time the two voxelizations")
    parser.add_argument("--spheres", action="store_true", help="controller step time vs voxel size")
    parser.add_argument("--offline", action="store_true", help="the node's work per frame without DDS")
    parser.add_argument(
        "--cloud-input", action="store_true", help="the controller's intake of a 400-sphere cloud"
    )
    parser.add_argument(
        "--push",
        type=int,
        metavar="SEEDS",
        help="a ball pushed at the forearm, seen only through the camera, SEEDS seeds: qp, avoidance none, "
        "qp without thickness",
    )
    parser.add_argument("--size", default="640x480", help="--push: camera image WIDTHxHEIGHT")
    parser.add_argument(
        "--order", default="sorted", help="--push (ideal loop): the clouds numbered sorted, shuffled or fresh"
    )
    parser.add_argument("--task", action="store_true", help="lwr_s2 with the camera watching the arm alone")
    parser.add_argument("--system", action="store_true", help="--push through the processes (real time, DDS)")
    parser.add_argument("--record", metavar="BAG", help="record the camera stream into BAG and exit")
    parser.add_argument("--stream-seconds", type=float, default=3.0, help="--record: seconds of frames")
    args = parser.parse_args(argv if argv is not None else strip_ros_args(sys.argv[1:]))
    if args.record:
        from reldist_ros.bench.camera_stream import record_camera_stream

        summary = record_camera_stream(args.record, seconds=args.stream_seconds)
        print(
            f"{args.record}: {summary.frames} frames, {summary.joint_states} joint states, "
            f"{summary.bytes / 1e6:.1f} MB"
        )
        return 0
    if args.task:
        return _task(args.size)
    if args.push:
        return _push_system(args.push, args.size) if args.system else _push(args.push, args.size, args.order)
    from reldist_ros.bench import perception

    if args.cloud_input:
        print("\n".join(perception.cloud_input_timing()))
        return 0
    if args.voxels or args.spheres or args.offline:
        frames = perception.recorded_frames(args.bag)
        lines = (perception.offline_timing(args.bag) if args.offline else []) + (
            perception.voxel_timing(frames) if args.voxels else []
        )
        lines += perception.sphere_cost(frames) if args.spheres else []
        print("\n".join(lines))
        return 0
    figures = perception.measure(args.bag, args.seconds, external=args.external)
    print(json.dumps(dataclasses.asdict(figures)) if args.json else "\n".join(figures.lines()))
    return 0


def _push(seeds: int, size: str, order: str = "sorted") -> int:
    from reldist_ros.bench.camera_push import CLOUD_ORDERS, forearm_push, run_camera_push
    from reldist_ros.bench.robot import Robot

    if order not in CLOUD_ORDERS:
        print(f"perception_bench: --order {order!r}: one of {list(CLOUD_ORDERS)}", file=sys.stderr)
        return 2

    width, height = (int(x) for x in size.split("x"))
    robot = Robot("lwr")
    print(
        f"ball (12 cm) pushed at the forearm at 0.5 m/s, seen only through a {width} x {height} camera"
        f"; clouds numbered {order}"
    )
    for seed in range(seeds):
        case = forearm_push(robot, seed)
        for law, thickness in (("qp", None), ("off", None), ("qp", 0.0)):
            r = run_camera_push(robot, case, law, size=(width, height), thickness=thickness, order=order)
            what = f"{law:>3}{' thickness 0' if thickness == 0.0 else ''}"
            print(
                f"  seed {seed} {what}: min clearance {1e3 * r.min_clearance:+.1f} mm, "
                f"{r.collision_samples} collision samples, {r.frames} frames, "
                f"at most {r.max_spheres} spheres, arm spheres within 2 cm: {r.self_spheres_near}"
            )
    robot.world.close()
    return 0


def _task(size: str) -> int:
    from reldist_ros.bench.camera_push import run_camera_task

    width, height = (int(x) for x in size.split("x"))
    print(f"lwr_s2_moving (12 s), the camera ({width} x {height}, 30 Hz) watching the arm alone")
    for camera in (False, True):
        r = run_camera_task(camera=camera, size=(width, height))
        print(
            f"  {'with' if camera else 'without'} the camera: "
            f"tip error mean {1e3 * r.tip_error_mean:.3f} mm, max {1e3 * r.tip_error_max:.3f} mm; "
            f"{r.frames} frames, {r.spheres} spheres reached the controller, "
            f"{r.near} within 2 cm of the arm's spheres"
        )
    return 0


def _num(x: float | None, digits: int) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _push_system(seeds: int, size: str) -> int:
    import tempfile
    from pathlib import Path

    from reldist_ros.bench.camera_push import forearm_push, run_system_camera_push
    from reldist_ros.bench.robot import Robot

    width, height = (int(x) for x in size.split("x"))
    robot = Robot("lwr")
    print(
        f"ball (12 cm) pushed at the forearm at 0.5 m/s through sim + controller + camera "
        f"({width} x {height}) + perception processes, real time; the controller sees no marker"
    )
    with tempfile.TemporaryDirectory(prefix="perception_bench_") as tmp:
        for seed in range(seeds):
            case = forearm_push(robot, seed)
            for law in ("qp", "off"):
                clearance, hits, info = run_system_camera_push(robot, case, law, Path(tmp), (width, height))
                print(
                    f"  seed {seed} {law:>3}: min clearance {1e3 * clearance:+.1f} mm, "
                    f"{hits} collision samples; control rate {info['control_rate_hz']:.0f} Hz, "
                    f"longest command gap {_num(info.get('command_gap_max_ms'), 1)} ms, peak commanded "
                    f"acceleration {_num(info.get('peak_accel_ratio'), 2)} x a_max "
                    f"({_num(info.get('drive_accel_ratio'), 2)} as the drive judges it, "
                    f"{info.get('drive_faults', '-')} refused), "
                    f"{_num(info.get('reversals_per_s'), 1)} reversals/s; load {os.getloadavg()[0]:.1f}",
                    flush=True,
                )
    robot.world.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
