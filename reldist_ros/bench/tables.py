"""The push benchmark's markdown tables."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.bench.metrics import CHAIN_STAGES

FloatArray = npt.NDArray[np.float64]


def cell(x: float | None, digits: int = 1) -> str:
    """A table cell: ``-`` for None, ``never`` for infinity, else ``x`` to ``digits`` places."""
    if x is None:
        return "-"
    if math.isinf(x):
        return "never"
    return f"{x:.{digits}f}"


def markdown(rows: Sequence[dict[str, Any]], kinds: bool = True) -> str:
    """The rows as a markdown table (``kinds``: per kind, else the 'all' rows only)."""
    head = (
        "| robot | kind | speed [m/s] | law | success | unesc. | min clr p5 [mm] | p50 [mm] | "
        "tip during [mm] | tip after [mm] | back [s] | posture back | posture p50 [rad] | displ. [mm] | "
        "arm-arm p50 [mm] | peak a/a_max | jerk p99 [rad/s^3] | rev/s |"
    )
    lines = [head, "|" + "---|" * 18]
    for r in rows:
        if (r["kind"] == "all") == kinds:
            continue
        success = f"{r['successes']}/{r['escapable']}" if r["escapable"] else "-"
        back = cell(r["back_s"], 2) + (
            f" ({r['not_back']} never)" if r["not_back"] and r["back_s"] != math.inf else ""
        )
        lines.append(
            f"| {r['robot']} | {r['kind']} | {r['speed']:g} | {r['law']} | {success} | {r['unescapable']} | "
            f"{cell(r['min_clearance_p5_mm'])} | {cell(r['min_clearance_p50_mm'])} | "
            f"{cell(r['tip_during_mm'])} | {cell(r['tip_after_mm'], 2)} | {back} | "
            f"{r.get('posture_back', 0)}/{r.get('posture_cases', 0)} | "
            f"{cell(r.get('posture_p50_rad'), 3)} | {cell(r['displacement_mm'], 0)} | "
            f"{cell(r.get('self_clearance_p50_mm'))} | {peak_cell(r.get('peak_accel_ratio_max'), r)} | "
            f"{cell(r.get('jerk_p99_max'), 0)} | {cell(r.get('reversals_per_s_max'), 2)} |"
        )
    return "\n".join(lines)


def peak_cell(ratio: float | None, m: dict[str, Any], joint: str | None = None) -> str:
    """Peak |a| / a_max of the commands, its joint, and as the drive judged them where they differ.

    ``m``'s ``drive_accel_ratio`` (or ``drive_accel_ratio_max``, a row's): a system run's commands
    judged as the strict drive judges them (a start-over after the drive's own stop against
    the joints' velocity, bench/metrics.py ``motion_columns``).
    """
    text = cell(ratio, 2) + (f" ({joint})" if joint else "")
    drive = m.get("drive_accel_ratio", m.get("drive_accel_ratio_max"))
    if drive is not None and ratio is not None and abs(drive - ratio) > 0.005:
        text += f"; drive {cell(drive, 2)}"
    return text


def case_markdown(results: Sequence[dict[str, Any]]) -> str:
    """One row per case and law: escapable, clearance, the commanded motion, back and posture.

    ``escapable``: the oracle's verdict ("yes*": a law kept clear, and the oracle was not run or
    collided); ``off hits at``: the counterfactual (avoidance none) stopped at its first
    penetration.
    """
    head = (
        "| case | escapable | oracle min clr [mm] | off hits at [s] | law | min clr [mm] | collides | "
        "peak a/a_max (joint) | jerk p99 [rad/s^3] | rev/s (joint) | back [s] | posture [rad] | "
        "posture back | accel. viol. / refused |"
    )
    lines = [head, "|" + "---|" * 14]
    for c in results:
        o = c.get("oracle")
        if not c["escapable"]:
            esc = "no"
        elif o is None or not o["success"]:
            esc = "yes*"  # by a law that kept clear (the oracle not run, or it collided)
        else:
            esc = "yes"
        off = c["off"]
        for law, m in c["laws"].items():
            peak = peak_cell(m.get("peak_accel_ratio"), m, m.get("peak_accel_joint"))
            rev = cell(m.get("reversals_per_s"), 2) + (
                f" ({m['reversal_joint']})" if m.get("reversal_joint") else ""
            )
            back = "never" if m["back_s"] is None else cell(m["back_s"], 2)
            posture_back = "-" if m.get("posture_back") is None else ("yes" if m["posture_back"] else "no")
            violations = m.get("accel_violations")
            violations = m.get("drive_faults") if violations is None else violations
            lines.append(
                f"| {c['case']} | {esc} | {cell(None if o is None else o['min_clearance_mm'])} | "
                f"{cell(off.get('penetrates_at_s'), 2)} | {law} | {cell(m['min_clearance_mm'])} | "
                f"{'no' if m['success'] else 'yes'} | {peak} | {cell(m.get('jerk_p99'), 0)} | {rev} | "
                f"{back} | "
                f"{cell(m.get('posture_rad'), 3)} | {posture_back} | {cell(violations, 0)} |"
            )
    return "\n".join(lines)


def chain_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The reaction chain per robot x law x speed (real time; the 'all' rows), p50 / p95 [ms]."""
    head = (
        "| robot | speed [m/s] | law | stamp->receipt | receipt->state | state->command | "
        "command->state | total | worst command gap [ms] | rate p50 [Hz] |"
    )
    lines = [head, "|" + "---|" * 10]
    for r in rows:
        if r["kind"] != "all" or r.get("chain_total_p50_ms") is None:
            continue
        cells = " | ".join(
            f"{cell(r[f'chain_{k}_p50_ms'])} / {cell(r[f'chain_{k}_p95_ms'])}" for k in CHAIN_STAGES
        )
        lines.append(
            f"| {r['robot']} | {r['speed']:g} | {r['law']} | {cells} | {cell(r['command_gap_max_ms'])} | "
            f"{cell(r['control_rate_hz_p50'], 0)} |"
        )
    return "\n".join(lines)
