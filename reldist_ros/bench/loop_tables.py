"""The tables of ``loop_bench``: one run's text, the sections, and the columns of the compared rounds.

:data:`COMPARED` are the columns of ``--compare-executors`` (a run's own figures),
:data:`COMPARE_KEYS` those of ``--compare`` (:func:`compare_figures` of a run), whose medians
(:func:`compare_medians`) set each controller beside the echo node of the same settings.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from reldist_ros.bench.loop_options import LoopOptions

COMPARED = (  # (key, label, scale, format) of the --compare-executors table
    ("rate_hz", "rate Hz", 1.0, "{:8.1f}"),
    ("missed_fraction", "missed %", 100.0, "{:8.2f}"),
    ("latency_p50_ms", "rt p50 ms", 1.0, "{:9.3f}"),
    ("latency_p99_ms", "rt p99 ms", 1.0, "{:9.3f}"),
    ("controller_latency_us_p50", "ctl p50 us", 1.0, "{:10.0f}"),
    ("controller_latency_us_p99", "ctl p99 us", 1.0, "{:10.0f}"),
    ("sim_cpu_fraction", "sim CPU %", 100.0, "{:9.1f}"),
    ("controller_cpu_fraction", "ctl CPU %", 100.0, "{:9.1f}"),
    ("machine_gap_fraction", "host lost %", 100.0, "{:11.1f}"),
)


COMPARE_KEYS = (  # (JSON key, label, format) of --compare
    ("answered_hz", "answered Hz", "{:11.1f}"),
    ("missed_fraction", "missed", "{:7.3f}"),
    ("p50_ms", "p50 ms", "{:7.3f}"),
    ("p99_ms", "p99 ms", "{:7.3f}"),
    ("cpu_us_per_cycle", "CPU us/cycle", "{:12.0f}"),
    ("cpu_us_per_cycle_p50", "ctl CPU p50", "{:11.0f}"),
    ("cpu_us_per_cycle_p99", "ctl CPU p99", "{:11.0f}"),
    ("step_time_us", "step us", "{:7.0f}"),
    ("machine_gap_fraction", "host lost", "{:9.3f}"),
)


ALONGSIDE_KEYS = (  # (JSON key, label, format) of the perception node beside the loop (--alongside)
    ("perception_ms_p50", "perception p50 ms", "{:.1f}"),
    ("perception_ms_p95", "p95 ms", "{:.1f}"),
    ("perception_ms_max", "max ms", "{:.1f}"),
    ("perception_cpu_fraction", "CPU of a core", "{:.2f}"),
    ("perception_in_hz", "clouds in Hz", "{:.1f}"),
    ("perception_out_hz", "out Hz", "{:.1f}"),
    ("perception_spheres", "spheres", "{:.0f}"),
    ("replay_cpu_fraction", "replay CPU", "{:.2f}"),
)


def alongside_text(fig: dict[str, float]) -> str:
    """The perception node's figures of a run or a median, in a line ('' without them)."""
    return ", ".join(f"{label} {fmt.format(fig[key])}" for key, label, fmt in ALONGSIDE_KEYS if key in fig)


def compare_figures(result: dict[str, Any], rate: float) -> dict[str, float]:
    """The --compare figures of one run (with the perception node's beside it, where it ran)."""
    answered = result["rate_hz"]
    nan = math.nan
    own = not result.get("echo", False)  # an echo run has no controller status (a stale one is not its)
    side = {key: float(result[key]) for key, _, _ in ALONGSIDE_KEYS if key in result}
    return side | {
        "answered_hz": answered,
        "missed_fraction": result["missed_fraction"],
        "p50_ms": result["latency_p50_ms"],
        "p99_ms": result["latency_p99_ms"],
        # The process's CPU per answered state (both nodes, same measure).
        "cpu_us_per_cycle": result["controller_cpu_fraction"] / answered * 1e6 if answered > 0 else math.nan,
        "cpu_us_per_cycle_p50": result.get("controller_cpu_us_p50", nan) if own else nan,
        "cpu_us_per_cycle_p99": result.get("controller_cpu_us_p99", nan) if own else nan,
        "step_time_us": result["step_time_us"] if own else nan,
        "machine_gap_fraction": result["machine_gap_fraction"],
        "rate_hz": rate,
    }


def compare_medians(runs: dict[str, list[dict[str, float]]]) -> dict[str, dict[str, float]]:
    """The median of every figure per node of ``--compare`` (its ``runs`` too), and ``answered_vs_echo``.

    Each controller's answered rate over that of the echo node of the same settings (``_rt``
    or not), where both have runs.
    """
    medians = {
        name: {k: float(np.median([f[k] for f in figs])) for k in figs[0]} | {"runs": len(figs)}
        for name, figs in runs.items()
        if figs
    }
    for suffix in ("", "_rt"):
        if f"echo{suffix}" in medians and f"controller{suffix}" in medians:
            medians[f"controller{suffix}"]["answered_vs_echo"] = (
                medians[f"controller{suffix}"]["answered_hz"] / medians[f"echo{suffix}"]["answered_hz"]
            )
    return medians


def sections_lines(result: dict[str, Any]) -> list[str]:
    """The text of ``loop_bench --sections``.

    ``result``: :func:`~reldist_ros.bench.sections.measure_sections`'s medians.
    """
    out = {k: result[k] for k in ("back_to_back", "spaced")}
    lines = [
        f"loop_bench --sections {result['robot']}: the controller's state callback in this process, "
        f"{result['states']} states back to back and spaced at {result['rate_hz']:.0f} Hz "
        f"(idle: {result['idle']}); median per section [us], load {os.getloadavg()[0]:.1f}",
        f"{'section':>20} {'back to back':>13} {'spaced':>8}",
    ]
    for label in out["back_to_back"]:
        lines.append(
            f"{label:>20} {out['back_to_back'][label]:>13.1f} {out['spaced'].get(label, math.nan):>8.1f}"
        )
    return lines


def realtime_text(opts: LoopOptions) -> str:
    """The real-time settings of a run in words."""
    if not (opts.thread_priority or opts.cpu_affinity or opts.sim_thread_priority or opts.sim_cpu_affinity):
        return "no real-time settings"
    return (
        ("every other run " if opts.compare_realtime else "")
        + f"echo/controller thread_priority {opts.thread_priority} "
        f"cpu_affinity {opts.cpu_affinity or 'any'}, sim thread_priority {opts.sim_thread_priority} "
        f"cpu_affinity {opts.sim_cpu_affinity or 'any'}"
    )


def result_lines(opts: LoopOptions, result: dict[str, Any]) -> list[str]:
    """The figures of one run (:func:`~reldist_ros.bench.loop_measure.run_once`), as text."""
    lines = []
    lines.append(
        f"loop_bench {opts.robot}: target {opts.rate:.0f} Hz for {result['seconds']:.1f} s, "
        f"{opts.obstacles} obstacles at {opts.obstacle_rate:.0f} Hz"
        + (" (PointCloud2)" if opts.cloud and opts.obstacles else "")
        + (", ECHO node instead of the controller" if opts.echo else "")
        + f", executor {opts.executor}"
    )
    lines.append(
        f"  machine: a busy loop lost {100 * result['machine_gap_fraction']:.1f} % of 2 s in gaps > 1 ms "
        f"(longest {result['machine_gap_max_ms']:.1f} ms) just before the run"
    )
    lines.append(
        f"  achieved rate      {result['rate_hz']:9.1f} Hz  (states {result['state_rate_hz']:.1f} Hz)"
    )
    lines.append(
        f"  missed cycles      {100 * result['missed_fraction']:9.2f} %  "
        f"(answered within their period: {100 * result['in_period_fraction']:.1f} % of the states)"
    )
    lines.append(
        f"  round trip p50 / p99 / max  {result['latency_p50_ms']:.3f} / "
        f"{result['latency_p99_ms']:.3f} / {result['latency_max_ms']:.3f} ms"
        "  (state published -> its command received)"
    )
    lines.append(
        f"  CPU: sim + load {100 * result['sim_cpu_fraction']:.1f} %, "
        f"{'echo' if opts.echo else 'controller'} {100 * result['controller_cpu_fraction']:.1f} % of one core"
    )
    if not opts.echo:
        lines.append(
            f"  in the controller: step {result['step_time_us']:.0f} us, state -> command "
            f"p50 / p99 {result['controller_latency_us_p50']:.0f} / "
            f"{result['controller_latency_us_p99']:.0f} us"
        )
    if opts.alongside:
        lines.append(f"  alongside, {opts.alongside}: {alongside_text(result)}")
    return lines
