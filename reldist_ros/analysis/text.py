"""The readable text of a run's metrics: the block the ``report`` command prints per run.

:func:`format_block` turns one summary (:func:`reldist_ros.analysis.metrics.summarise`) into
lines: the whole-run figures, those by phase when obstacles were present, and the commanded
motion with the robot file's limits. :func:`short_names` shortens joint names for the text and
the plots' legends (``lwr_joint_1`` -> ``1``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

from reldist_ros.analysis.metrics import PHASES, RECOVERED_MM


def _pm(mean: float | None, sd: float | None, unit: str, digits: int) -> str:
    if mean is None:
        return "n/a"
    return f"{mean:.{digits}f} ± {sd:.{digits}f} {unit}"


def format_block(m: dict[str, Any]) -> str:
    """A readable block of one run's metrics."""
    clearance = (
        "n/a (no clearance data)" if m["min_clearance_mm"] is None else f"{m['min_clearance_mm']:.1f} mm"
    )
    rate = "n/a" if m["control_rate_hz"] is None else f"{m['control_rate_hz']:.1f} Hz"
    end = m.get("input_end_s")
    until = "to the end" if end is None else f"to the last input message at {end:.3f} s"
    whole = "whole run" if end is None else "whole run to the last input"
    lines = [
        f"{m['bag']}  (robot {m['robot']})",
        f"  measured after the first {m['settle_s']:g} s (settle: the approach from home is skipped) "
        f"{until}, {m['samples']} joint_states samples",
        f"  tip error           {_pm(m['tip_error_mm_mean'], m['tip_error_mm_sd'], 'mm', 3)}",
        f"  orientation offset  {_pm(m['orientation_deg_mean'], m['orientation_deg_sd'], 'deg', 2)}",
        f"  min clearance       {clearance} ({whole})",
        f"  collision samples   {m['collision_samples']} (sim/clearance < 0, {whole})",
    ]
    if m.get("min_self_clearance_mm") is not None:
        lines.append(
            f"  arm-arm clearance   {m['min_self_clearance_mm']:.1f} mm, "
            f"{m['self_collision_samples']} samples < 0 (sim/self_clearance, {whole})"
        )
    lines += [
        f"  control rate        {rate} (joint_commands per second of sim time)",
        f"  duration            {m['duration_s']:.3f} s (first to last joint_states stamp)",
    ]
    if m.get("refused_markers"):
        lines.append(
            f"  refused markers     {m['refused_markers']} (the controller drops them: not obstacles)"
        )
    if m.get("drive_faults") is not None:
        lines.append(
            f"  refused commands    {m['drive_faults']} (the sim's strict drive refused and held: "
            "sim/status limit_faults)"
        )
    ph = m.get("phases")
    if ph is not None:
        lines.append(
            f"  by phase (obstacles present {ph['obstacle_from_s']:.2f}-{ph['obstacle_to_s']:.2f} s):"
        )
        for name in PHASES:
            lines.append(f"    {name:<7} {_phase_line(ph[name])}")
    lines += _motion_lines(m.get("motion"), whole)
    if m["samples"] == 0:
        lines.insert(2, f"  warning: no joint_states sample after {m['settle_s']:g} s; lower --settle")
    return "\n".join(lines)


def _motion_lines(mo: dict[str, Any] | None, whole: str) -> list[str]:
    """The commanded-motion lines of the text block (:func:`motion_summary`)."""
    if mo is None:
        return ["  commanded motion    n/a (no joint_commands velocities)"]
    short = short_names(mo["joints"])

    def joint(r: dict[str, Any], key: str) -> str:
        return "joint " + short[mo["joints"].index(r[key])]

    def peak(r: dict[str, Any]) -> str:
        return (
            f"{r['peak_accel']:.1f} rad/s^2 ({joint(r, 'peak_accel_joint')} at {r['peak_accel_t']:.2f} s), "
            f"{r['peak_accel_ratio']:.2f} x a_max ({joint(r, 'peak_accel_ratio_joint')})"
        )

    def reversals(r: dict[str, Any]) -> str:
        if r["reversals_total"] == 0:
            return "none"
        return (
            f"{r['reversal_rate']:.1f}/s ({joint(r, 'reversal_rate_joint')}), {r['reversals_total']} in all"
        )

    def values(key: str) -> str:
        return "/".join(f"{x:.3g}" for x in mo[key])

    r = mo["run"]
    scale = "" if mo["acceleration_scale"] == 1.0 else f"; acceleration_scale {mo['acceleration_scale']:g}"
    lines = [
        f"  commanded motion    (joint_commands velocities, per step; {whole})",
        f"    peak |a|          {peak(r)}",
        f"    as the drive      {_drive_line(mo)}",
        f"    jerk p99          {r['jerk_p99']:.3g} rad/s^3 (max {r['jerk_max']:.3g})",
        f"    reversals         {reversals(r)} (a joint's a from one half-wave to the next of the other "
        f"sign, both beyond {mo['reversal_step']:g} rad/s^2)",
        f"    limits            a_max {values('a_max')} rad/s^2, j_max {values('j_max')} rad/s^3, "
        f"v_max {values('v_max')} rad/s (robot file, joints {'/'.join(short)}{scale})",
    ]
    if mo["phases"] is not None:
        lines.append("  commanded motion by phase:")
        for name in PHASES:
            p = mo["phases"][name]
            text = (
                "fewer than 3 commands"
                if p is None
                else f"peak |a| {peak(p)}; jerk p99 {p['jerk_p99']:.3g} rad/s^3; reversals {reversals(p)}"
            )
            lines.append(f"    {name:<7} {text}")
    return lines


def _drive_line(mo: dict[str, Any]) -> str:
    """The peak as the strict drive judges the commands (a start-over from the joints' velocity)."""
    ratio = mo.get("drive_peak_ratio")
    if ratio is None:
        return "n/a (no joint_states velocities)"
    return f"{ratio:.2f} x a_max (each command against the last, or the velocity of the state it answers)"


def short_names(joints: Sequence[str]) -> list[str]:
    """Joint names without their common prefix (lwr_joint_1 -> 1), for legends and text."""
    prefix = os.path.commonprefix(list(joints)) if len(joints) > 1 else ""  # noqa: RUF071 (characters)
    cut = max(prefix.rfind(c) for c in "_/-. ") + 1  # at a separator: joint_1, joint_10 -> 1, 10
    return [j[cut:] for j in joints]


def _phase_line(row: dict[str, Any]) -> str:
    if row["samples"] == 0 and row["min_clearance_mm"] is None:
        return "no samples"
    tip = "tip n/a"
    if row["tip_error_mm_mean"] is not None:
        spread = _pm(row["tip_error_mm_mean"], row["tip_error_mm_sd"], "mm", 3)
        tip = f"tip {spread} (max {row['tip_error_mm_max']:.3f})"
    ori = (
        "" if row["orientation_deg_mean"] is None else f", orientation {row['orientation_deg_mean']:.2f} deg"
    )
    clear = "n/a" if row["min_clearance_mm"] is None else f"{row['min_clearance_mm']:.1f} mm"
    text = f"{tip}{ori}, min clearance {clear}, collision samples {row['collision_samples']}"
    if row.get("min_self_clearance_mm") is not None:
        text += f", arm-arm {row['min_self_clearance_mm']:.1f} mm"
    if "recovered_s" in row:
        back = "not back" if row["recovered_s"] is None else f"back in {row['recovered_s']:.2f} s"
        text += f", tip < {RECOVERED_MM:g} mm: {back}"
    return text
