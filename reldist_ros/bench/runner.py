"""The push benchmark's run: every case, its counterfactual, the laws and the oracle.

**Counterfactual.** Every case is first run with avoidance ``off`` (the arm simply tracks its
target) and must penetrate: PyBullet clearance < 0 on the real link geometry. A case that does
not is a bug of the generator and raises :class:`GeneratorError`; it is never kept.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.bench.cases import DEFAULT_SPEEDS, KINDS, ROBOTS, make_case
from reldist_ros.bench.core_run import run_core
from reldist_ros.bench.errors import GeneratorError, SystemRunError
from reldist_ros.bench.laws import available_laws, law_overrides
from reldist_ros.bench.metrics import aggregate, trace_metrics
from reldist_ros.bench.processes import Launched
from reldist_ros.bench.robot import Robot
from reldist_ros.bench.schedule import Case
from reldist_ros.bench.system_runs import LEAD_IN, run_system_case, write_case_bag
from reldist_ros.bench.tables import cell

FloatArray = npt.NDArray[np.float64]

MODES = ("core", "lockstep", "realtime")


@dataclass
class Options:
    """What to run."""

    mode: str = "core"
    robots: Sequence[str] = ROBOTS
    kinds: Sequence[str] = KINDS
    speeds: Sequence[float] = DEFAULT_SPEEDS
    seeds: Sequence[int] = (0,)
    laws: Sequence[str] = field(default_factory=available_laws)
    oracle: str = "needed"  # "needed" | "always"
    out: Path | None = None  # lock-step / real-time bags
    sim_params: dict[str, Any] = field(default_factory=dict)  # sim node overrides (lock-step / real time)
    controller_params: dict[str, Any] = field(
        default_factory=dict
    )  # ... and the controller's (after the law's)
    busy: int = 0  # CPU-burning processes kept running through the whole bench (a busy machine)


def run_case(robot: Robot, case: Case, opts: Options, log: Callable[[str], None]) -> dict[str, Any]:
    """The counterfactual, the laws and (if needed) the oracle on one case; its result dict."""
    cache: dict[int, float] = {}
    off = run_core(robot, case, "off", stop_on_collision=True, fixed_cache=cache)
    off_m = trace_metrics(off, case, robot)
    off_m["penetrates_at_s"] = float(off.t[-1])
    if off_m["success"]:
        raise GeneratorError(
            f"{case.name}: with avoidance off the arm keeps {off_m['min_clearance_mm']:.1f} mm of clearance; "
            "every case must penetrate (generator bug)"
        )
    result: dict[str, Any] = {
        "case": case.name,
        "robot": case.robot,
        "kind": case.kind,
        "speed": case.speed,
        "seed": case.seed,
        "point": case.point,
        "note": case.note,
        "duration_s": case.duration,
        "t_on_s": case.t_on,
        "t_off_s": case.t_off,
        "off": off_m,
        "laws": {},
    }
    bag_in = None
    if opts.mode != "core":
        assert opts.out is not None
        bag_in = opts.out / case.name / "input"
        bag_in.parent.mkdir(parents=True, exist_ok=True)
        write_case_bag(case, robot, bag_in, lead_in=LEAD_IN[opts.mode])

    def system_run(law: str) -> dict[str, Any]:
        assert opts.out is not None and bag_in is not None
        trace, extra = run_system_case(
            robot,
            case,
            law,
            bag_in,
            opts.out / case.name / law,
            opts.mode == "realtime",
            opts.sim_params,
            opts.controller_params,
        )
        return trace_metrics(trace, case, robot) | extra

    if bag_in is not None:
        sys_off = system_run("off")
        if sys_off["success"]:
            raise GeneratorError(
                f"{case.name}: in {opts.mode} with avoidance off the arm keeps "
                f"{sys_off['min_clearance_mm']:.1f} mm of clearance; every case must penetrate"
            )
        result["off_system"] = sys_off
    for law in opts.laws:
        if bag_in is None:
            result["laws"][law] = trace_metrics(run_core(robot, case, law, fixed_cache=cache), case, robot)
        else:  # (the law "off" is the counterfactual's run: its output folder is taken)
            result["laws"][law] = result["off_system"] if law == "off" else system_run(law)
    for law, m in result["laws"].items():
        if m.get("clearance_gap_s", 0.0) > 0.02:
            log(f"{case.name} {law}: the recording has a {m['clearance_gap_s']:.3f} s hole in sim/clearance")
    escaped = any(m["success"] for m in result["laws"].values())
    if opts.oracle == "always" or not escaped:
        o = trace_metrics(run_core(robot, case, "oracle", oracle=True, fixed_cache=cache), case, robot)
        result["oracle"] = o
        result["escapable"] = bool(o["success"] or escaped)
    else:
        result["oracle"] = None
        result["escapable"] = True
    summary = ", ".join(f"{law} {cell(m['min_clearance_mm'])}" for law, m in result["laws"].items())
    oracle_txt = "" if result["oracle"] is None else f", oracle {cell(result['oracle']['min_clearance_mm'])}"
    log(
        f"{case.name}: off hits at {off_m['penetrates_at_s']:.2f} s; min clearance [mm] {summary}{oracle_txt}"
        f"{'' if result['escapable'] else '  (unescapable)'}"
    )
    return result


@contextlib.contextmanager
def busy_machine(n: int) -> Iterator[list[Any]]:
    """``n`` processes that burn a core each (plain ``while True``, niceness 0) while inside.

    Yields their :class:`~reldist_ros.bench.processes.Launched`; they are stopped on the way out.
    """
    burners = [Launched([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield burners
    finally:
        for b in burners:
            b.stop(timeout=2.0)
            b.close()


def _run_cases(
    opts: Options, log: Callable[[str], None]
) -> tuple[list[dict[str, Any]], list[dict[str, str]]]:
    """Every case of ``opts``: the results, and the cases left out (with the reason)."""
    results: list[dict[str, Any]] = []
    skipped: list[dict[str, str]] = []
    for name in opts.robots:
        robot = Robot(name)
        try:
            for kind in opts.kinds:
                for seed in opts.seeds:
                    for speed in opts.speeds:
                        case = make_case(robot, kind, speed, seed)
                        if case is None:
                            continue
                        try:
                            results.append(run_case(robot, case, opts, log))
                        except SystemRunError as exc:  # a loaded machine: the case is left out, said
                            log(f"{case.name}: not run ({exc})")
                            skipped.append({"case": case.name, "reason": str(exc)})
        finally:
            robot.close()
    return results, skipped


def run_bench(opts: Options, log: Callable[[str], None] = lambda s: None) -> dict[str, Any]:
    """Generate and run every case of ``opts``; the JSON-ready result."""
    t0 = time.perf_counter()
    load_before = os.getloadavg()
    for law in opts.laws:
        law_overrides(law)  # unknown laws fail before anything runs
    with busy_machine(opts.busy):
        results, skipped = _run_cases(opts, log)
    return {
        "mode": opts.mode,
        "robots": list(opts.robots),
        "kinds": list(opts.kinds),
        "speeds": list(opts.speeds),
        "seeds": list(opts.seeds),
        "laws": list(opts.laws),
        "sim_params": dict(opts.sim_params),
        "controller_params": dict(opts.controller_params),
        "busy": opts.busy,
        "cases": results,
        "rows": aggregate(results, opts.laws),
        "skipped": skipped,  # system runs that could not be made (e.g. a controller too slow to start)
        "wall_s": round(time.perf_counter() - t0, 1),
        # the 1/5/15-min load averages at the start and the end (the machine is shared)
        "load_average": {"start": list(load_before), "end": list(os.getloadavg())},
    }
