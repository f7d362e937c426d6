"""Alternating rounds of ``loop_bench``: so that a change of the machine's load hits every setting alike.

:func:`compare_executors` (``--compare-executors``) measures every listed executor once a
round, the order rotating from round to round; :func:`compare_echo` (``--compare``,
``--compare-realtime``) runs the echo node and the controller once a round, the order
alternating (with ``compare_realtime``: each also with the real-time settings). Both print a
line per run as it ends, then the medians.
"""

from __future__ import annotations

import os
import sys
from dataclasses import replace
from typing import Any

import numpy as np

from reldist_ros.bench.loop_measure import run_once
from reldist_ros.bench.loop_options import LoopOptions
from reldist_ros.bench.loop_tables import (
    COMPARE_KEYS,
    COMPARED,
    alongside_text,
    compare_figures,
    compare_medians,
    realtime_text,
)


def compare_executors(opts: LoopOptions, kinds: list[str], rounds: int) -> dict[str, list[dict[str, Any]]]:
    """``rounds`` rounds over ``kinds`` (rotating order); a line per run and the medians; the runs."""
    results: dict[str, list[dict[str, Any]]] = {k: [] for k in kinds}
    header = f"{'round':>5} {'executor':>8} " + " ".join(
        f"{label:>{len(fmt.format(0))}}" for _, label, _, fmt in COMPARED
    )
    print(
        f"loop_bench {opts.robot}: {opts.rate:.0f} Hz, {opts.seconds:.0f} s per run, "
        f"{opts.obstacles} obstacles, executors {kinds}, {rounds} rounds"
        + (", ECHO node instead of the controller" if opts.echo else ""),
        flush=True,
    )
    print(header, flush=True)
    for r in range(rounds):
        for kind in kinds[r % len(kinds) :] + kinds[: r % len(kinds)]:
            result = run_once(replace(opts, executor=kind))
            if result is None:
                print(f"{r:>5} {kind:>8} no commands received", flush=True)
                continue
            results[kind].append(result)
            cells = " ".join(fmt.format(scale * result[key]) for key, _, scale, fmt in COMPARED)
            print(f"{r:>5} {kind:>8} {cells}", flush=True)
    print("median:")
    for kind, runs in results.items():
        if runs:
            cells = " ".join(
                fmt.format(scale * float(np.median([run[key] for run in runs])))
                for key, _, scale, fmt in COMPARED
            )
            print(f"{'':>5} {kind:>8} {cells}  ({len(runs)} runs)")
    return results


def compare_echo(
    opts: LoopOptions, rounds: int, out: Any = None
) -> tuple[dict[str, list[dict[str, float]]], dict[str, dict[str, float]]]:
    """``rounds`` rounds, each running the echo node and the controller once (order alternating).

    Prints a line per run and the medians to ``out`` (None: stdout); the runs' figures per node
    (:func:`~reldist_ros.bench.loop_tables.compare_figures`) and their medians.
    """
    out = sys.stdout if out is None else out
    names = ["echo", "controller"] + (["echo_rt", "controller_rt"] if opts.compare_realtime else [])
    runs: dict[str, list[dict[str, float]]] = {n: [] for n in names}
    print(
        f"loop_bench {opts.robot}: {opts.rate:.0f} Hz, {opts.seconds:.0f} s per run, "
        f"{opts.obstacles} obstacles, executor {opts.executor}, echo and controller alternately, "
        f"{rounds} rounds; {realtime_text(opts)}, load {os.getloadavg()[0]:.2f}"
        + (f"; alongside every run: {opts.alongside}" if opts.alongside else ""),
        file=out,
        flush=True,
    )
    header = " ".join(f"{label:>{len(fmt.format(0))}}" for _, label, fmt in COMPARE_KEYS)
    print(f"{'round':>5} {'node':>13} {header}", file=out, flush=True)
    for r in range(rounds):
        for name in _order(r, opts.compare_realtime):
            run = replace(
                opts, echo=name.startswith("echo"), realtime=name.endswith("_rt") or not opts.compare_realtime
            )
            result = run_once(run)
            if result is None:
                print(f"{r:>5} {name:>13} no commands received", file=out, flush=True)
                continue
            fig = compare_figures(result, opts.rate)
            runs[name].append(fig)
            cells = " ".join(fmt.format(fig[key]) for key, _, fmt in COMPARE_KEYS)
            print(f"{r:>5} {name:>13} {cells}", file=out, flush=True)
            if opts.alongside:
                print(f"{'':>19} {opts.alongside}: {alongside_text(fig)}", file=out, flush=True)
    medians = compare_medians(runs)
    print("median:", file=out)
    for name, fig in medians.items():
        cells = " ".join(fmt.format(fig[key]) for key, _, fmt in COMPARE_KEYS)
        print(f"{'':>5} {name:>13} {cells}  ({fig['runs']} runs)", file=out)
        if opts.alongside:
            print(f"{'':>19} {opts.alongside}: {alongside_text(fig)}", file=out)
    for name in ("controller", "controller_rt"):
        if "answered_vs_echo" in medians.get(name, {}):
            print(f"{name} / echo{name[10:]} answered: {medians[name]['answered_vs_echo']:.3f}", file=out)
    print(f"load average at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}", file=out)
    return runs, medians


def _order(r: int, compare_realtime: bool) -> list[str]:
    """The nodes of round ``r``: echo and controller alternating, the real-time ones too."""
    order = ["echo", "controller"] if r % 2 == 0 else ["controller", "echo"]
    if compare_realtime:  # the real-time settings on and off, alternating too
        order = [f"{n}_rt" for n in order] + order if r % 2 else order + [f"{n}_rt" for n in order]
    return order
