"""The push benchmark: seeded obstacles that would hit the arm, run per control law (issue #10).

The library is :mod:`reldist_ros.bench` (cases, laws, loop, oracle, metrics, tables,
system_runs, runner); its specification: docs/safety_bench.md.

    safety_bench                                  # default core run (speeds 0.5 1.0, seed 0)
    safety_bench --speeds 0.25 0.5 0.75 1.0 1.5   # the full core run (add --seeds 0 1 2 ...)
    safety_bench --mode lockstep --robots lwr --kinds push --speeds 0.5 1.0
    safety_bench --json                           # a machine-readable dict instead of the tables
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.bench.cases import DEFAULT_SPEEDS, KINDS, ROBOTS
from reldist_ros.bench.laws import LAW_ORDER, available_laws
from reldist_ros.bench.processes import strip_ros_args
from reldist_ros.bench.runner import MODES, Options, run_bench
from reldist_ros.bench.tables import case_markdown, chain_markdown, markdown
from reldist_ros.core.exceptions import ReldistError

FloatArray = npt.NDArray[np.float64]


def _name_values(parser: argparse.ArgumentParser, option: str, items: Sequence[str]) -> dict[str, Any]:
    """``option``'s ``NAME=VALUE`` strings as a dict, VALUE read as YAML (a parser error if malformed)."""
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            parser.error(f"{option} {item!r}: expected NAME=VALUE")
        out[name] = yaml.safe_load(value)
    return out


def _parser() -> argparse.ArgumentParser:
    """The command line's arguments."""
    parser = argparse.ArgumentParser(prog="safety_bench", description=__doc__.splitlines()[0])
    parser.add_argument("--mode", choices=MODES, default="core", help="core (default), lockstep or realtime")
    parser.add_argument(
        "--robots", nargs="+", default=list(ROBOTS), help=f"robots (default {' '.join(ROBOTS)})"
    )
    parser.add_argument(
        "--kinds", nargs="+", default=list(KINDS), choices=KINDS, help="case kinds (default all)"
    )
    parser.add_argument(
        "--speeds",
        nargs="+",
        type=float,
        default=list(DEFAULT_SPEEDS),
        help="hand speeds [m/s] (default 0.5 1.0)",
    )
    parser.add_argument("--seeds", nargs="+", type=int, default=[0], help="seeds (default 0)")
    parser.add_argument(
        "--laws", nargs="+", default=None, help=f"laws (default: those available of {LAW_ORDER})"
    )
    parser.add_argument(
        "--oracle",
        choices=("needed", "always"),
        default="needed",
        help="run the oracle on every case or only where a law collided",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="bag folder of lockstep/realtime (default runs/safety_bench_<time>)",
    )
    parser.add_argument(
        "--sim-param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a sim node parameter for lockstep/realtime runs (repeatable; VALUE read as YAML)",
    )
    parser.add_argument(
        "--controller-param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a controller parameter for lockstep/realtime runs, after the law's (repeatable; YAML)",
    )
    parser.add_argument(
        "--busy",
        type=int,
        default=0,
        metavar="N",
        help="keep N CPU-burning processes running through the bench (a busy machine; default 0)",
    )
    parser.add_argument("--json", action="store_true", help="print a JSON dict instead of the tables")
    return parser


def _print_tables(result: dict[str, Any], opts: Options) -> None:
    """The result as the tables a person reads."""
    load = result["load_average"]
    print(
        f"\nsafety_bench, mode {opts.mode}, pid {os.getpid()}, {result['wall_s']} s wall, load average "
        f"{load['start'][0]:.2f} at the start, {load['end'][0]:.2f} at the end "
        f"(15 min: {load['end'][2]:.2f})\n"
    )
    print(markdown(result["rows"], kinds=False))
    print()
    print(markdown(result["rows"], kinds=True))
    print("\nper case (escapable: the acceleration-limited oracle; off: the counterfactual):\n")
    print(case_markdown(result["cases"]))
    if opts.mode == "realtime":
        print("\nreaction chain (real time), p50 / p95 [ms]:\n")
        print(chain_markdown(result["rows"]))
    for s in result["skipped"]:
        print(f"\nnot run: {s['case']}: {s['reason'].splitlines()[0]}")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``safety_bench`` executable."""
    parser = _parser()
    args = parser.parse_args(argv if argv is not None else strip_ros_args(sys.argv[1:]))
    out = args.out
    if args.mode != "core" and out is None:
        out = Path("runs") / f"safety_bench_{datetime.now().strftime('%Y%m%d_%H%M%S')}"
    opts = Options(
        mode=args.mode,
        robots=args.robots,
        kinds=args.kinds,
        speeds=args.speeds,
        seeds=args.seeds,
        laws=args.laws if args.laws is not None else available_laws(),
        oracle=args.oracle,
        out=out,
        sim_params=_name_values(parser, "--sim-param", args.sim_param),
        controller_params=_name_values(parser, "--controller-param", args.controller_param),
        busy=args.busy,
    )
    log = (lambda s: print(s, file=sys.stderr, flush=True)) if args.json else (lambda s: print(s, flush=True))
    try:
        result = run_bench(opts, log)
    except ReldistError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    result["command"] = "safety_bench " + " ".join(argv if argv is not None else sys.argv[1:])
    if args.json:
        print(json.dumps(result))
        return 0
    _print_tables(result, opts)
    return 0


if __name__ == "__main__":
    sys.exit(main())
