"""The report's figures (PNG, matplotlib's Agg canvas): matplotlib is imported here only.

* :func:`plot_series`: tip error and orientation offset over time (Fig. 8a/b, 10a/b; one line
  per run), and the clearance over time, zoomed on the closest 200 mm, with each run's minimum
  and the controller's d_s (``safety_distance``: config/<robot>.yaml or the default, as a bag
  does not record parameters);
* :func:`plot_snapshot`: per run, the scene at the closest approach rendered by PyBullet
  (:mod:`reldist_ros.analysis.scene`) with the obstacle spheres and the current edges drawn on
  top (goal edges green, obstacle edges red, Fig. 5);
* :func:`plot_motion`: per run, the commanded joint velocities and accelerations over time
  with +-v_max and +-a_max and the obstacles' time shaded (``<bag>_motion.png``);
* :func:`write_plots`: all of them for a set of runs, named as the ``report`` command names them.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.analysis.metrics import closest_approach, joint_limits, motion_summary, run_number
from reldist_ros.analysis.quiet import quiet_stdout
from reldist_ros.analysis.run import Run, find_goal, goal_vertices
from reldist_ros.analysis.scene import Camera, Scene, snapshot_camera, snapshot_edges
from reldist_ros.analysis.text import short_names

FloatArray = npt.NDArray[np.float64]

_GOAL_RGB = (0.0, 0.75, 0.0)  # goal edges (Fig. 5)
_OBSTACLE_RGB = (0.9, 0.0, 0.0)  # obstacle edges (Fig. 5)


def _figure(title: str, ylabel: str) -> tuple[Any, Any]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 3.6), dpi=100, layout="constrained")
    ax = fig.add_subplot()
    ax.set_title(title)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    return fig, ax


def plot_series(runs: Sequence[Run], settle: float, out: Path, stem: str) -> list[Path]:
    """Tip error, orientation offset and clearance over time; one line per run."""
    paths = []
    specs = [
        ("tip_error", "Tip position error", "error [mm]", lambda s: (s.t, s.tip_error_mm)),
        ("orientation", "Tool axis orientation offset", "offset [deg]", lambda s: (s.t, s.orientation_deg)),
        (
            "clearance",
            "Clearance (PyBullet, robot to obstacles)",
            "clearance [mm]",
            lambda s: (s.clearance_t, s.clearance_mm),
        ),
    ]
    for suffix, title, ylabel, get in specs:
        fig, ax = _figure(title, ylabel)
        for run in runs:
            x, y = get(run.series)
            if suffix == "clearance":
                y = np.where(np.isfinite(y), y, np.nan)
            ax.plot(x, y, linewidth=1.0, label=run.name)
        if suffix == "clearance":
            ax.axhline(0.0, color="k", linewidth=0.8)
            _clearance_guides(ax, runs)
        ax.axvline(settle, color="0.5", linestyle="--", linewidth=0.8, label=f"settle {settle:g} s")
        if suffix == "clearance":  # zoomed on the closest approach: the curve fills the axes
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
        else:
            ax.legend(loc="best", fontsize="small")
        path = out / f"{stem}_{suffix}.png"
        fig.savefig(path)
        paths.append(path)
    return paths


CLEARANCE_ZOOM_MM = 200.0  # [mm] the clearance plot shows this much above the smallest clearance
CLEARANCE_BELOW_MM = 10.0  # [mm] and this much below it (at least down to 0)


def _clearance_guides(ax: Any, runs: Sequence[Run]) -> None:
    """d_s as a dashed line, each run's minimum marked, the y axis on the closest 200 mm."""
    lows = []
    for k, run in enumerate(runs):
        s = run.series
        finite = np.isfinite(s.clearance_mm)
        if not finite.any():
            continue
        j = int(np.argmin(np.where(finite, s.clearance_mm, np.inf)))
        lows.append(float(s.clearance_mm[j]))
        label = f"min {s.clearance_mm[j]:.1f} mm at {s.clearance_t[j]:.2f} s"
        ax.plot(s.clearance_t[j], s.clearance_mm[j], "v", color=f"C{k}", markersize=6, label=label)
    drawn = set()
    for run in runs:
        d_s, source = run_number(run.spec, "safety_distance")
        if (d_s, source) in drawn:
            continue
        drawn.add((d_s, source))
        where = "default" if source == "default" else source
        label = f"d_s = {1000.0 * d_s:g} mm\n(safety_distance, {where};\nthe run's value is not recorded)"
        ax.axhline(1000.0 * d_s, color="tab:red", linestyle="--", linewidth=1.0, label=label)
    if lows:
        low = min(lows)
        ax.set_ylim(min(0.0, low - CLEARANCE_BELOW_MM), low + CLEARANCE_ZOOM_MM)


def _joint_colours(n: int) -> list[Any]:
    """One colour per joint: matplotlib's cycle (C0-C9), tab20 beyond ten joints."""
    from matplotlib import colormaps

    return [f"C{k}" for k in range(n)] if n <= 10 else [colormaps["tab20"](k % 20) for k in range(n)]


def _obstacle_spans(run: Run) -> list[tuple[float, float]]:
    """(from, to) [s] of each stretch of joint-state samples with an obstacle present."""
    t = run.series.t
    live = run.obstacles.present(t).astype(np.int8)
    if not live.any():
        return []
    change = np.diff(np.concatenate([[0], live, [0]]))
    starts, ends = np.nonzero(change == 1)[0], np.nonzero(change == -1)[0] - 1
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends, strict=True)]


def _limit_lines(
    ax: Any, limits: FloatArray, short: Sequence[str], colours: Sequence[Any], unit: str
) -> None:
    """+-limit of every joint, dashed in its colour; joints that share a value share the line.

    A line shared by n joints is dashed in their n colours in turn, labelled with the joints.
    """
    groups: dict[float, list[int]] = {}
    for k, value in enumerate(limits.tolist()):
        groups.setdefault(value, []).append(k)
    for value, joints in groups.items():
        n = len(joints)
        for i, k in enumerate(joints):
            style = (4.0 * i, (4.0, 4.0 * (2 * n - 1)))  # n = 1: plain dashes
            label = f"±{value:.3g} {unit} (joints {', '.join(short[j] for j in joints)})" if i == 0 else None
            for sign in (1.0, -1.0):
                ax.axhline(sign * value, color=colours[k], linestyle=style, linewidth=1.0, label=label)
                label = None


SYMLOG_ABOVE = 3.0  # the acceleration axis turns symlog (linear within +-a_max) past this x a_max


def plot_motion(run: Run, path: Path) -> Path | None:
    """Commanded joint velocity and acceleration over time; None without command velocities.

    Two stacked panels, one line per joint (its per-step acceleration at the step's mid-time,
    :func:`reldist_ros.analysis.motion.accelerations`), the robot file's +-v_max and +-a_max
    dashed in the joints' colours, and the time with obstacles present shaded: chatter is the
    acceleration alternating every period, a step a single spike through the a_max lines.
    When the accelerations go past SYMLOG_ABOVE x a_max, their axis is linear within +-a_max
    and logarithmic beyond, so that both the limits and the spikes can be read. The title
    gives the report's figures (:func:`motion_summary`: to the end of the input).
    """
    from matplotlib.figure import Figure

    from reldist_ros.analysis.motion import accelerations

    s = run.series
    mo = motion_summary(run)
    if mo is None:
        return None
    t, v = s.command_velocity_t, s.command_velocity
    t_a, a = accelerations(t, v)
    v_max, a_max, _ = joint_limits(run.spec)
    short = short_names(run.spec.joints)
    colours = _joint_colours(len(short))
    fig = Figure(figsize=(10.0, 6.4), dpi=100, layout="constrained")
    ax_v, ax_a = fig.subplots(2, 1, sharex=True)
    spans = _obstacle_spans(run)
    panels = ((ax_v, t, v, v_max, "rad/s", "velocity"), (ax_a, t_a, a, a_max, "rad/s²", "acceleration"))
    for ax, x, y, limits, unit, what in panels:
        for k in range(y.shape[1]):
            ax.plot(x, y[:, k], color=colours[k], linewidth=0.8, label=f"joint {short[k]}")
        _limit_lines(ax, limits, short, colours, unit)
        for n, (lo, hi) in enumerate(spans):
            ax.axvspan(lo, hi, color="0.9", zorder=0, label="obstacles present" if n == 0 else None)
        ax.set_ylabel(f"commanded {what} [{unit}]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    if a.size and float(np.max(np.abs(a))) > SYMLOG_ABOVE * float(np.max(a_max)):
        ax_a.set_yscale("symlog", linthresh=float(np.max(a_max)))
        ax_a.set_ylabel("commanded acceleration [rad/s²]\n(linear within ±a_max, log beyond)")
    ax_v.set_title(f"{run.name}: commanded joint motion (joint_commands)")
    r = mo["run"]
    rate = "none"
    if r["reversals_total"]:
        rate = f"{r['reversal_rate']:.1f}/s (joint {short[mo['joints'].index(r['reversal_rate_joint'])]})"
    worst = short[mo["joints"].index(r["peak_accel_ratio_joint"])]
    ax_a.set_title(
        f"to the last input: peak |a| {r['peak_accel']:.3g} rad/s² = {r['peak_accel_ratio']:.2f} x a_max "
        f"(joint {worst}); jerk p99 {r['jerk_p99']:.3g} rad/s³; reversals {rate}",
        fontsize=9,
    )
    ax_a.set_xlabel("time [s]")
    fig.savefig(path)
    return path


def _draw_obstacles(ax: Any, camera: Camera, obstacles: dict[Hashable, tuple[FloatArray, float]]) -> None:
    """The obstacle spheres as circles of their projected radius (the render does not show them)."""
    from matplotlib.patches import Circle

    radii = sorted(1000.0 * r for _, r in obstacles.values())
    if not radii:
        return
    size = f"r {radii[0]:.0f} mm" if radii[0] == radii[-1] else f"r {radii[0]:.0f}-{radii[-1]:.0f} mm"
    label: str | None = f"obstacles ({len(radii)}, {size})"
    for centre, radius in obstacles.values():
        image = camera.circle(centre, radius)
        if image is None:
            continue
        (x, y), r_px = image
        ax.add_patch(
            Circle(
                (x, y),
                r_px,
                facecolor=(*_OBSTACLE_RGB, 0.18),
                edgecolor=_OBSTACLE_RGB,
                linewidth=1.2,
                label=label,
            )
        )
        label = None


def plot_snapshot(run: Run, path: Path, width: int = 640, height: int = 480) -> Path:
    """Render the scene at the closest approach with the obstacles and edges drawn on top (Fig. 5)."""
    from matplotlib.figure import Figure

    i, what = closest_approach(run)
    t = float(run.series.t[i])
    obstacles = run.obstacles.at(t)
    positions, goal_edges, obstacle_edges = snapshot_edges(run, i)
    tip_goal = find_goal(run.spec, run.spec.report.tip_goal)
    tip_vertex = goal_vertices(run.spec, tip_goal, positions[None], run.series.t[i : i + 1], run.targets)[0]

    # Frame the virtual points (with their spheres), the goal vertices and the obstacles: the
    # arms, not Baxter's pedestal.
    radii = np.array([p.radius for p in run.spec.points])[:, None]
    lo, hi = np.min(positions - radii, axis=0), np.max(positions + radii, axis=0)
    for a, b in goal_edges:
        lo, hi = np.minimum(lo, np.minimum(a, b)), np.maximum(hi, np.maximum(a, b))
    for centre, radius in obstacles.values():
        lo, hi = np.minimum(lo, centre - radius), np.maximum(hi, centre + radius)
    with quiet_stdout():
        scene = Scene(run.spec)
    try:
        scene.set(run.q[i], obstacles)
        scene.sphere(tip_vertex, 0.012, (0.0, 0.8, 0.0, 1.0))
        camera = snapshot_camera(scene, (lo, hi), width, height)
        image = scene.render(camera)
    finally:
        scene.close()

    fig = Figure(figsize=(width / 100.0, height / 100.0), dpi=100)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.imshow(image)
    ax.set_xlim(0, width)
    ax.set_ylim(height, 0)
    ax.axis("off")
    _draw_obstacles(ax, camera, obstacles)
    for edges, rgb, label in (
        (goal_edges, _GOAL_RGB, "goal edges"),
        (obstacle_edges, _OBSTACLE_RGB, "obstacle edges"),
    ):
        for k, (a, b) in enumerate(edges):
            px, front = camera.project(np.array([a, b]))
            if front.all():
                ax.plot(px[:, 0], px[:, 1], color=rgb, linewidth=1.2, label=label if k == 0 else None)
    s = run.series
    clearance = ""
    if s.clearance_t.size:
        j = int(np.searchsorted(s.clearance_t, t, side="right")) - 1
        if j >= 0 and math.isfinite(s.clearance_mm[j]):
            clearance = f", clearance {s.clearance_mm[j]:.1f} mm"
    ax.set_title(f"{run.name}: {what} at t = {t:.2f} s{clearance}", fontsize=9, y=0.94)
    if goal_edges or obstacle_edges or obstacles:
        ax.legend(loc="lower right", fontsize="small")
    fig.savefig(path)
    return path


def write_plots(runs: Sequence[Run], settle: float, out: Path | None) -> list[Path]:
    """All PNGs of the runs; into ``out`` or beside the (first) bag. Returns their paths."""
    folder = out if out is not None else runs[0].bag.resolve().parent
    folder.mkdir(parents=True, exist_ok=True)
    stem = runs[0].name if len(runs) == 1 else "report"
    paths = plot_series(runs, settle, folder, stem)
    used: set[str] = set()
    for run in runs:
        where = out if out is not None else run.bag.resolve().parent
        name = f"{run.name}_snapshot"
        k = 1
        while name in used:
            k += 1
            name = f"{run.name}_{k}_snapshot"
        used.add(name)
        paths.append(plot_snapshot(run, where / f"{name}.png"))
        motion = plot_motion(run, where / f"{name.removesuffix('_snapshot')}_motion.png")
        if motion is not None:
            paths.append(motion)
    return paths
