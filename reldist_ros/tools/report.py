"""Reproduce Figs. 8 and 10: tip error, orientation offset and clearance of recorded runs.

A run is a bag recorded from the controller and the simulator (topics relative to one
namespace: ``joint_states``, ``joint_commands``, ``target``, ``obstacles``, ``sim/clearance``).
For each bag, over the ``joint_states`` samples from ``--settle`` seconds (the approach from
home is skipped) to the end of the input, the last target or obstacle message (what a
recording holds after it depends only on how fast the system was stopped):

* **tip error** [mm]: ``|FK(p_tip) - v_tip|``, p_tip the point of the robot file's
  ``report.tip_goal`` and v_tip its goal vertex: ``target_position + R(target) @ offset``
  with the target pose at the sample's time (the latest message at or before it, interpolated
  linearly towards the next one when that follows within 0.1 s) (the robot file's initial pose
  before the first one), or, for an ``attach`` goal, the attached robot point from FK
  (Baxter's bottle tip above the cup);
* **orientation offset** [deg]: the angle between the tool axis ``FK(p_tip) - FK(p_axis)``
  and the desired axis ``v_tip - v_axis`` (``report.axis_goal``; Sec. IV-A's pen axis);

and over the whole run up to the end of the input:

* **min clearance** [mm] of ``sim/clearance`` (PyBullet's robot-obstacle distance) and the
  number of its samples below zero (collision samples);
* **min arm-arm clearance** [mm] of ``sim/self_clearance`` (PyBullet's distance between the
  links of different self-collision groups: Baxter's two arms) and its samples below zero,
  when the run has that topic (None otherwise);
* **control rate** [Hz]: ``(n - 1) / (t_last - t_first)`` of the ``joint_commands`` stamps
  (sim time; a command re-sent with its stamp counts once), and the **duration** [s] from
  the first to the last ``joint_states`` stamp;

and the same **by phase** (``phases``): before, during and after the obstacles (from the
first to the last sample at which one is present), with the largest tip error and orientation
offset of each phase, and how long after the obstacles left the tip took to come back below
1 mm for good;

and the **commanded motion** (``motion``, :mod:`reldist_ros.analysis.motion`) of the
``joint_commands`` velocities up to the end of the input, and by the same phases: the peak
per-step acceleration [rad/s^2] and its joint, its ratio to the robot file's a_max, the 99th
percentile of |jerk| [rad/s^3], and reversals (a joint's acceleration from one half-wave to
the next of the other sign, both beyond 10 rad/s^2: chatter) per second, with the limits
(v_max, a_max, j_max).
None when the commands carry no velocities.

Inputs count as the controller takes them: targets and markers go through the controller's
own validation (:mod:`reldist_ros.nodes.inputs`: the world frame ``--world-frame``, unit
quaternions, SPHERE markers with 0 < radius <= the obstacle limit, a key once per message);
what it refuses is not a target or an obstacle here (``refused_markers`` counts the markers).

Means and standard deviations are over samples, one per joint-state stamp (a state published
again is the same sample; population sd, ddof = 0). Times are header
stamps where a topic has them (all non-zero, or any on a run recorded with ``/clock``, whose
sim time starts at 0), else log times; markers: each message's latest stamp, else its log
time.

Plots (PNG, Agg): tip error and orientation offset over time (Fig. 8a/b, 10a/b; one line per
bag); clearance over time, zoomed on the closest 200 mm, with each run's minimum and the
controller's d_s (``safety_distance``: config/<robot>.yaml or the default, as a bag does not
record parameters); per run, a snapshot of the scene at the closest approach rendered by
PyBullet with the obstacle spheres and the current edges drawn on top (goal edges green,
obstacle edges red, Fig. 5), and the commanded joint velocities and accelerations over time
with +-v_max and +-a_max and the obstacles' time shaded (``<bag>_motion.png``).

    report BAG [BAG ...] [--json] [--settle S] [--no-plots] [--out DIR] [--robot NAME]
           [--world-frame FRAME]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.analysis.metrics import (
    DEFAULT_SETTLE,
    closest_approach,
    joint_limits,
    motion_summary,
    run_number,
    summarise,
)
from reldist_ros.analysis.quiet import quiet_stdout
from reldist_ros.analysis.run import DEFAULT_WORLD_FRAME, Run, find_goal, goal_vertices, read_run
from reldist_ros.analysis.text import format_block, short_names
from reldist_ros.core.config import RobotSpec
from reldist_ros.core.exceptions import ReldistError
from reldist_ros.tools.launch import strip_ros_args

FloatArray = npt.NDArray[np.float64]

_GOAL_RGB = (0.0, 0.75, 0.0)  # goal edges (Fig. 5)
_OBSTACLE_RGB = (0.9, 0.0, 0.0)  # obstacle edges (Fig. 5)


# --------------------------------------------------------------------------------------------
# Plots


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


@dataclass(frozen=True)
class Camera:
    """PyBullet view and projection matrices (column-major lists of 16) and the image size."""

    view: tuple[float, ...]
    projection: tuple[float, ...]
    width: int
    height: int

    def project(self, points: FloatArray) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        """Pixel coordinates (N, 2) (x right, y down) of world points (N, 3) and which are in front."""
        v = np.array(self.view).reshape(4, 4, order="F")
        p = np.array(self.projection).reshape(4, 4, order="F")
        h = np.hstack([points, np.ones((len(points), 1))]) @ (p @ v).T  # (N, 4) clip coordinates
        front = h[:, 3] > 1e-9
        w = np.where(front, h[:, 3], 1.0)
        ndc = h[:, :2] / w[:, None]
        px = np.column_stack([(ndc[:, 0] + 1.0) * 0.5 * self.width, (1.0 - ndc[:, 1]) * 0.5 * self.height])
        return px, front

    def circle(self, centre: FloatArray, radius: float) -> tuple[FloatArray, float] | None:
        """The image of a sphere (centre (3,) [m], radius [m]): pixel centre (2,), radius [px].

        The radius is that of the sphere's rim across the line of sight (the camera's up axis);
        None when the centre is behind the camera.
        """
        up = np.array(self.view).reshape(4, 4, order="F")[1, :3]  # camera up, world frame
        px, front = self.project(np.array([centre, centre + radius * up]))
        if not front.all():
            return None
        return px[0], float(np.linalg.norm(px[1] - px[0]))


class _Scene:
    """A PyBullet scene for the snapshot: the sim's World if available, else a bare client."""

    def __init__(self, spec: RobotSpec) -> None:
        import pybullet as pb

        self.pb = pb
        self.world: Any = None
        try:
            from reldist_ros.sim.world import World

            self.world = World.from_spec(spec)
            self.client = int(self.world.client)
            self.robot = int(self.world.robot)
        except (ImportError, AttributeError, TypeError):
            self.world = None
            self.client = pb.connect(pb.DIRECT)
            self.robot = pb.loadURDF(str(spec.urdf), useFixedBase=True, physicsClientId=self.client)
        self.joints = {}
        for i in range(pb.getNumJoints(self.robot, physicsClientId=self.client)):
            info = pb.getJointInfo(self.robot, i, physicsClientId=self.client)
            self.joints[info[1].decode()] = i
        self.spec = spec

    def set(self, q: FloatArray, obstacles: dict[Hashable, tuple[FloatArray, float]]) -> None:
        pb = self.pb
        if self.world is not None:
            self.world.reset(q)
            for key, (centre, radius) in obstacles.items():
                self.world.upsert_obstacle(key, centre, radius)
            return
        for name, value in self.spec.locked_joints.items():
            pb.resetJointState(self.robot, self.joints[name], value, physicsClientId=self.client)
        for name, value in zip(self.spec.joints, q, strict=True):
            pb.resetJointState(self.robot, self.joints[name], float(value), physicsClientId=self.client)
        for centre, radius in obstacles.values():
            self.sphere(centre, radius, (0.9, 0.1, 0.1, 0.5))

    def sphere(self, centre: FloatArray, radius: float, rgba: Sequence[float]) -> None:
        pb = self.pb
        shape = pb.createVisualShape(
            pb.GEOM_SPHERE, radius=radius, rgbaColor=list(rgba), physicsClientId=self.client
        )
        pb.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=shape,
            basePosition=[float(c) for c in centre],
            physicsClientId=self.client,
        )

    def render(self, camera: Camera) -> npt.NDArray[np.uint8]:
        pb = self.pb
        _, _, rgba, _, _ = pb.getCameraImage(
            camera.width,
            camera.height,
            viewMatrix=list(camera.view),
            projectionMatrix=list(camera.projection),
            renderer=pb.ER_TINY_RENDERER,
            physicsClientId=self.client,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(camera.height, camera.width, 4)[:, :, :3]

    def close(self) -> None:
        if self.world is not None:
            self.world.close()
        else:
            self.pb.disconnect(physicsClientId=self.client)


def snapshot_edges(
    run: Run, i: int
) -> tuple[FloatArray, list[tuple[FloatArray, FloatArray]], list[tuple[FloatArray, FloatArray]]]:
    """Points (M, 3), goal edges and obstacle edges (pairs of world points) at joint state ``i``.

    Obstacle edges join a collision point to an obstacle centre while their surface distance
    is below the controller's influence distance (``obstacle_influence``, 0.3 m by default),
    as the controller activates them.
    """
    from reldist_ros.core.robot import RobotModel

    spec = run.spec
    model = RobotModel(spec)
    positions = np.array(model.compute(run.q[i]).positions)  # (M, 3)
    t = run.series.t[i : i + 1]
    goal_edges = []
    for g in spec.goals:
        vertex = goal_vertices(spec, g, positions[None], t, run.targets)[0]
        goal_edges.append((positions[spec.point_index(g.point)], vertex))
    influence = float(spec.controller.get("obstacle_influence", 0.3))
    obstacle_edges = []
    for centre, radius in run.obstacles.at(float(t[0])).values():
        for j, p in enumerate(spec.points):
            if p.radius > 0 and np.linalg.norm(positions[j] - centre) - p.radius - radius < influence:
                obstacle_edges.append((positions[j], centre))
    return positions, goal_edges, obstacle_edges


def _snapshot_camera(scene: _Scene, bounds: tuple[FloatArray, FloatArray], width: int, height: int) -> Camera:
    """A camera looking at the box ``bounds`` (lo (3,), hi (3,) [m]) from the front left, all in view."""
    lo, hi = bounds
    fov = 50.0  # [deg] vertical
    distance = 0.5 * float(np.linalg.norm(hi - lo)) / math.tan(math.radians(fov) / 2.0)
    pb = scene.pb
    view = pb.computeViewMatrixFromYawPitchRoll(
        cameraTargetPosition=((lo + hi) / 2.0).tolist(),
        distance=distance,
        yaw=50.0,
        pitch=-20.0,
        roll=0.0,
        upAxisIndex=2,
        physicsClientId=scene.client,
    )
    proj = pb.computeProjectionMatrixFOV(
        fov=fov,
        aspect=width / height,
        nearVal=0.05,
        farVal=4.0 * distance + 5.0,
        physicsClientId=scene.client,
    )
    return Camera(tuple(view), tuple(proj), width, height)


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
        scene = _Scene(run.spec)
    try:
        scene.set(run.q[i], obstacles)
        scene.sphere(tip_vertex, 0.012, (0.0, 0.8, 0.0, 1.0))
        camera = _snapshot_camera(scene, (lo, hi), width, height)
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


# --------------------------------------------------------------------------------------------
# Command line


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
