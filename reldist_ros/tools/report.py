"""Reproduce Figs. 8 and 10: tip error, orientation offset and clearance of recorded runs.

The ``report`` command: for each recorded run (a bag folder, one run each) it prints the
run's metrics as a text block, or as JSON with ``--json`` (an object, or a list for several
bags), and writes the PNG figures beside the (first) bag or into ``--out``. The work is the
library's, in :mod:`reldist_ros.analysis`:

* reading a run (topics, robot identification, the time series): :mod:`~reldist_ros.analysis.run`
  (``--robot``, ``--world-frame``), the targets' and obstacles' tracks in
  :mod:`~reldist_ros.analysis.tracks`;
* the metrics (from ``--settle`` seconds to the last input; by phase; the commanded motion):
  :mod:`~reldist_ros.analysis.metrics`, and their text block :mod:`~reldist_ros.analysis.text`;
* the figures: :mod:`~reldist_ros.analysis.plots` (skipped with ``--no-plots``).

A bad bag or argument exits with status 2 and one line on stderr, no traceback.

    report BAG [BAG ...] [--json] [--settle S] [--no-plots] [--out DIR] [--robot NAME]
           [--world-frame FRAME]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from reldist_ros.analysis.metrics import DEFAULT_SETTLE, summarise
from reldist_ros.analysis.plots import write_plots
from reldist_ros.analysis.run import DEFAULT_WORLD_FRAME, read_run
from reldist_ros.analysis.text import format_block
from reldist_ros.bench.processes import strip_ros_args
from reldist_ros.core.exceptions import ReldistError


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``report`` executable (exit 2 on a bad bag, one line, no traceback)."""
    parser = argparse.ArgumentParser(prog="report", description=__doc__.splitlines()[0])
    parser.add_argument("bags", nargs="+", metavar="BAG", help="bag folders (one run each)")
    parser.add_argument(
        "--json", action="store_true", help="print JSON (an object, or a list for several bags)"
    )
    parser.add_argument(
        "--settle",
        type=float,
        default=DEFAULT_SETTLE,
        help=f"skip the first S seconds of each run (the approach from home; default {DEFAULT_SETTLE})",
    )
    parser.add_argument("--no-plots", action="store_true", help="write no PNG")
    parser.add_argument(
        "--out", type=Path, default=None, help="folder for the PNGs (default: beside the bag)"
    )
    parser.add_argument("--robot", default=None, help="robot name (default: from the joint names)")
    parser.add_argument(
        "--world-frame",
        default=DEFAULT_WORLD_FRAME,
        help="the controller's world_frame: targets and markers in another frame are refused "
        f"as the controller refuses them (default {DEFAULT_WORLD_FRAME})",
    )
    args = parser.parse_args(argv if argv is not None else strip_ros_args(sys.argv[1:]))
    if not (math.isfinite(args.settle) and args.settle >= 0):
        print(f"report: error: --settle must be a finite number >= 0, got {args.settle}", file=sys.stderr)
        return 2
    try:
        runs = [read_run(bag, args.robot, args.world_frame) for bag in args.bags]
        metrics = [summarise(run, args.settle) for run in runs]
        plots = [] if args.no_plots else write_plots(runs, args.settle, args.out)
    except ReldistError as exc:
        print(f"report: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(metrics[0] if len(metrics) == 1 else metrics, indent=2))
        for p in plots:
            print(f"report: wrote {p}", file=sys.stderr)
        return 0
    print("\n\n".join(format_block(m) for m in metrics))
    if plots:
        print("\nplots:")
        for p in plots:
            print(f"  {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
