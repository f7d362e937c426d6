"""trap_bench: local minima of the reactive law, and the recovery along an OMPL path (issue 12).

The cases, runs and tables are :mod:`reldist_ros.bench.traps`.

    trap_bench                          # LWR and Baxter, seeds 0 1 2
    trap_bench --robots lwr --seeds 0 1 2 3 4
    trap_bench --planners               # offline: every OMPL planner on every case
    trap_bench --json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

from reldist_ros.bench.processes import strip_ros_args
from reldist_ros.bench.traps import (
    DURATION,
    KINDS,
    REACTIVE_DURATION,
    TrapCase,
    aggregate,
    check_case,
    compare_planners,
    make_case,
    markdown,
    run,
    show,
)
from reldist_ros.core.params import PLANNERS


def _planners(
    cases: Sequence[TrapCase], args: argparse.Namespace, log: Callable[[str], None], t0: float
) -> int:
    """``--planners``: the offline comparison of the OMPL planners, printed."""
    rows = compare_planners(cases, PLANNERS, args.repeats, args.plan_time, log)
    result: dict[str, Any] = {"planners": rows, "wall_s": time.perf_counter() - t0}
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        log("\n| planner | runs | success | time p50 / p95 [s] | path length [rad] (median) |")
        log("|---|---|---|---|---|")
        for r in rows:
            log(
                f"| {r['planner']} | {r['runs']} | {show(r['success_rate'], '{:.0%}')} | "
                f"{show(r['time_s_p50'])} / {show(r['time_s_p95'])} | {show(r['path_rad_median'])} |"
            )
    return 0


def main(argv: list[str] | None = None) -> int:
    """Command line: see the module docstring."""
    ap = argparse.ArgumentParser(prog="trap_bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", nargs="+", default=["lwr", "baxter"], choices=sorted(KINDS))
    ap.add_argument("--kinds", nargs="+", default=None, help="subset of the kinds (default: all)")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--planner", default="RRTConnect", choices=PLANNERS)
    ap.add_argument("--planners", action="store_true", help="offline comparison of the OMPL planners")
    ap.add_argument("--repeats", type=int, default=3, help="--planners: runs per case and planner")
    ap.add_argument("--plan-time", type=float, default=1.0, help="--planners: search time [s]")
    ap.add_argument("--json", action="store_true", help="a machine-readable dict instead of the tables")
    args = ap.parse_args(strip_ros_args(sys.argv[1:] if argv is None else argv))

    def log(text: str) -> None:
        print(text, file=sys.stderr if args.json else sys.stdout, flush=True)

    cases = [
        make_case(robot, kind, seed)
        for robot in args.robots
        for kind in KINDS[robot]
        if args.kinds is None or kind in args.kinds
        for seed in args.seeds
    ]
    t0 = time.perf_counter()
    if args.planners:
        return _planners(cases, args, log, t0)
    runs, skipped = [], {}
    for case in cases:
        ok, why, _ = check_case(case)
        if not ok:
            skipped[case.name] = why
            log(f"{case.name}: skipped ({why})")
            continue
        for mode in ("detect", "plan"):
            duration = DURATION if mode == "plan" else REACTIVE_DURATION
            r = run(case, mode, duration=duration, paced=mode == "plan", planner=args.planner)
            runs.append(r)
            log(
                f"{case.name} {mode}: success {r['success']}, final {r['final_error_mm']:.1f} mm, "
                f"time {show(r['time_to_goal_s'])} s, plans {r['plan_times_s']}, "
                f"clearance {r['min_clearance_sphere_mm']:.1f} / "
                f"{show(r['min_clearance_pybullet_mm'], '{:.1f}')} mm, "
                f"loop {show(r['loop_rate_hz_planning'], '{:.0f}')} Hz, "
                f"peak a/a_max {show(r['peak_accel_ratio'])}, rev/s {show(r['reversals_per_s'])}"
            )
    rows = aggregate(runs)
    result = {"rows": rows, "runs": runs, "skipped": skipped, "wall_s": time.perf_counter() - t0}
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        log("\n" + markdown(rows))
        log(f"\n{len(runs) // 2} trap cases, {len(skipped)} skipped, {result['wall_s']:.0f} s wall")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
