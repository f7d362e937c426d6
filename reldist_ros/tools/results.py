"""Regenerate docs/RESULTS.md: the measured figures of this package, each with its command.

    results                       # everything (about 20-30 min on a 2-core machine)
    results --skip safety loop    # leave sections out
    results --out docs/RESULTS.md

Sections:

* ``scenarios``: every shipped input bag replayed into sim + controller in lock-step sim time
  (``run_system``, as ``demo --replay`` does), once with the default controller and once with
  ``avoidance:=none`` (the counterfactual: obstacles ignored), metrics by ``report``;
* ``table1``: the controller step rate against the space size X (``bench``, the paper's Table I);
* ``safety``: the push benchmark in the ideal loop (``safety_bench``, default cases);
* ``loop``: the sim <-> controller loop over DDS against an echo node (``loop_bench``, rounds
  alternating between the two so that the machine's noise hits both).

No test asserts a speed: these are figures of the machine they ran on, dated and named.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from reldist_ros.bench.processes import exe_path, strip_ros_args
from reldist_ros.core.config import share_dir

SECTIONS = ("scenarios", "table1", "safety", "loop")
OFF = {"avoidance": "none"}


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()} cores, {cpu}, Python {platform.python_version()}"


def _commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=share_dir(),
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _mm(x: Any, digits: int = 1) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def shipped_bags() -> list[Path]:
    """The installed input bags, by name."""
    return sorted(p for p in (share_dir() / "bags").iterdir() if (p / "metadata.yaml").is_file())


def scenarios(work: Path, log: Callable[[str], None]) -> str:
    """Every shipped bag replayed with the default controller and with avoidance:=none."""
    from reldist_ros.analysis.metrics import summarise
    from reldist_ros.analysis.run import read_run
    from reldist_ros.bench.system import run_system
    from reldist_ros.scenarios import NAMES

    rows = [
        "| scenario | tip error [mm] | orientation [deg] | min clearance [mm] | collision samples "
        "| during the obstacles: tip mean / max [mm] "
        "| avoidance none: min clearance [mm], collision samples |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for bag in shipped_bags():
        robot = NAMES.get(bag.name)
        if robot is None:
            continue
        figures = {}
        for label, params in (("default", None), ("none", OFF)):
            out = work / f"{bag.name}_{label}"
            log(f"scenarios: {bag.name} ({label})")
            run = run_system(robot, out, replay=bag, controller_params=params, timeout=600.0)
            if not run.ok:
                raise RuntimeError(f"{bag.name} ({label}) did not run to its end")
            figures[label] = summarise(read_run(out), settle=1.0)
        m, off = figures["default"], figures["none"]
        during = (m.get("phases") or {}).get("during") or {}
        obstacles = m.get("phases") is not None
        tip = f"{_mm(m['tip_error_mm_mean'], 2)} ± {_mm(m['tip_error_mm_sd'], 2)}"
        orientation = f"{_mm(m['orientation_deg_mean'])} ± {_mm(m['orientation_deg_sd'])}"
        clearance = _mm(m["min_clearance_mm"]) if obstacles else "(no obstacle)"
        tip_during = (
            f"{_mm(during.get('tip_error_mm_mean'), 2)} / {_mm(during.get('tip_error_mm_max'), 2)}"
            if during
            else "-"
        )
        counterfactual = f"{_mm(off['min_clearance_mm'])}, {off['collision_samples']}" if obstacles else "-"
        rows.append(
            f"| {bag.name} | {tip} | {orientation} | {clearance} | {m['collision_samples']} | {tip_during} "
            f"| {counterfactual} |"
        )
    return "\n".join(rows)


def table1(log: Callable[[str], None]) -> str:
    """The paper's Table I: step rate against X = M + E (bench)."""
    from reldist_ros.bench.table1 import SIZES, bench_model, measure

    log("table1: bench")
    model = bench_model("lwr")
    rows = measure(model, list(SIZES), 1.0)
    head = "| X = M + E | " + " | ".join(str(r["X"]) for r in rows) + " |"
    sep = "| --- " * (len(rows) + 1) + "|"
    ours = "| reldist_ros [Hz] | " + " | ".join(f"{r['rate_hz']:,.0f}".replace(",", " ") for r in rows) + " |"
    paper = (
        "| paper, 2015 [Hz] | "
        + " | ".join(f"{r['paper_hz']:.0f}" if r["paper_hz"] else "-" for r in rows)
        + " |"
    )
    return "\n".join((head, sep, ours, paper))


def safety(log: Callable[[str], None]) -> str:
    """The push benchmark, ideal loop, default cases (safety_bench)."""
    from reldist_ros.bench.runner import Options, run_bench
    from reldist_ros.bench.tables import markdown

    log("safety: safety_bench (core)")
    result = run_bench(Options(), log=lambda s: None)
    return markdown(result["rows"], kinds=False)


def loop(log: Callable[[str], None], rounds: int = 2) -> str:
    """The real-time loop against its floor: echo node and controller alternately, 500 Hz."""
    runs: dict[str, list[dict[str, Any]]] = {"echo": [], "controller": []}
    for i in range(rounds):
        for name in ("echo", "controller"):
            log(f"loop: loop_bench {name}, round {i + 1}/{rounds}")
            command = [str(exe_path("loop_bench")), "--rate", "500", "--seconds", "10", "--json"]
            out = subprocess.run(
                command + (["--echo"] if name == "echo" else []), capture_output=True, text=True, timeout=600
            )
            if out.returncode == 0 and out.stdout.strip():
                runs[name].append(json.loads(out.stdout.strip().splitlines()[-1]))
    lines = [
        "| node (one row per round) | answered [Hz] | missed | round trip p50 / p99 [ms] | step [us] |",
        "| --- | --- | --- | --- | --- |",
    ]
    for name, results in runs.items():
        for d in results:
            step = d.get("step_time_us")
            lines.append(
                f"| {name} | {d['rate_hz']:.0f} | {100 * d['missed_fraction']:.0f} % "
                f"| {d['latency_p50_ms']:.2f} / {d['latency_p99_ms']:.2f} "
                f"| {'-' if name == 'echo' or step is None else f'{step:.0f}'} |"
            )
    return "\n".join(lines)


COMMANDS = {
    "scenarios": "`bash scripts/run.sh results` (or `pytest test/system/test_system.py -s`, or one bag: "
    "`bash scripts/run.sh demo --replay bags/<name>`)",
    "table1": "`bash scripts/run.sh bench`",
    "safety": "`bash scripts/run.sh safety_bench` (`--speeds 0.25 0.5 0.75 1.0 1.5` for all speeds, "
    "`--mode lockstep|realtime` through the running system, `--json`)",
    "loop": "`bash scripts/run.sh loop_bench --rate 500 [--echo]`, alternating",
}
TITLES = {
    "scenarios": "The paper's experiments, replayed (lock-step sim time)",
    "table1": "Table I: controller step rate (one thread)",
    "safety": "Pushes in the ideal loop (successes / escapable cases, clearance on the real link geometry)",
    "loop": "The real-time loop over DDS, 500 Hz",
}


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``results``."""
    parser = argparse.ArgumentParser(prog="results", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/RESULTS.md", help="file to write (default docs/RESULTS.md)")
    parser.add_argument("--skip", nargs="*", default=[], choices=SECTIONS, help="sections to leave out")
    args = parser.parse_args(argv if argv is not None else strip_ros_args(sys.argv[1:]))

    def log(text: str) -> None:
        print(f"results: {text}", file=sys.stderr, flush=True)

    parts = [
        "# Measured results",
        "",
        f"Generated by `bash scripts/run.sh results` on {datetime.date.today().isoformat()}, commit "
        f"{_commit()}, on {_machine()}. Each section names the command that reproduces it. Figures of "
        "speed belong to this machine and its load; closed-loop figures are in lock-step sim time and "
        "do not depend on load.",
    ]
    with tempfile.TemporaryDirectory(prefix="reldist_results_") as tmp:
        for name in SECTIONS:
            if name in args.skip:
                continue
            body = {
                "scenarios": lambda: scenarios(Path(tmp), log),
                "table1": lambda: table1(log),
                "safety": lambda: safety(log),
                "loop": lambda: loop(log),
            }[name]()
            parts += ["", f"## {TITLES[name]}", "", f"Command: {COMMANDS[name]}", "", body]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(parts) + "\n")
    log(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
