"""The text of a robot file (robots/<name>.yaml) and of its parameter file (config/<name>.yaml).

:func:`robot_yaml` writes a :class:`RobotDraft` in the exact layout of the shipped robot files
(``reldist_ros/core/config.py`` reads it), with comments that say how each part was made;
:func:`params_yaml` the ROS 2 parameter file beside it (the LWR's and iiwa's: ``robot: <name>``
for both nodes, every law parameter at its default). Offsets are rounded to 0.1 mm and radii
rounded up by as much, so that rounding never uncovers the geometry. No rclpy here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from reldist_ros.core.limits import JointLimitSpec

STEP = 1e-4  # [m] the offsets' and radii's resolution
PEN_BACK = 0.10  # [m] the second task point, back along the tool axis


@dataclass(frozen=True)
class SphereGroup:
    """The fitted spheres of one link and the figures of their fit."""

    link: str
    kinds: tuple[str, ...]  # the collision pieces (mesh, box, cylinder, sphere)
    centres: Sequence[Sequence[float]]  # [m] link frame
    radii: Sequence[float]  # [m]
    protrusion_median: float  # [m]
    protrusion_max: float  # [m]


@dataclass(frozen=True)
class RobotDraft:
    """Everything a robot file says."""

    name: str
    urdf: str  # the URI written
    base: str
    tip: str
    tool: tuple[float, float, float]  # [m] tip frame
    joints: tuple[str, ...]
    locked: dict[str, float]
    home: tuple[float, ...]
    home_note: str  # how home was chosen, its sigma_min
    limits: dict[str, JointLimitSpec]
    limits_note: str  # where the limits come from
    spheres: tuple[SphereGroup, ...]
    fit_note: str  # how the spheres were fitted
    target_position: tuple[float, float, float]
    target_orientation: tuple[float, float, float, float]  # (x, y, z, w)
    command: str  # the make_robot command line
    uncovered: tuple[str, ...] = field(default_factory=tuple)  # links without spheres


def robot_yaml(d: RobotDraft) -> str:
    """The robot file's text."""
    lines = [
        f"# {d.name}: made by make_robot from {d.urdf} (chain {d.base} -> {d.tip}).",
        "#",
        f"#   {d.command}",
        "#",
        "# The task is the LWR's (robots/lwr.yaml, Sec. IV-A): a virtual pen on the tip frame, its tip",
        "# (pen_tip, at the tool offset) on the target and a second point (pen_back, 10 cm back along",
        "# the tip frame's z axis) 10 cm behind it, so that the pen keeps the target's z axis. The pen",
        "# is not in the URDF: it has no collision geometry and no collision spheres.",
        "#",
        "# Units: metres, radians, seconds. The world frame is the URDF's root link frame.",
        "robot:",
        f"  name: {d.name}",
        f"  urdf: {d.urdf}",
        "",
        f"  # Controlled joints: the movable joints of the URDF chain {d.base} -> {d.tip}, base first.",
        f"  joints: {_names(d.joints)}",
        "  # Every other movable joint of the URDF, held at 0 (inside its limits).",
        "  locked_joints:" + (" {}" if not d.locked else ""),
    ]
    lines += [f"    {j}: {_num(v)}" for j, v in d.locked.items()]
    lines += ["", *_comment(d.home_note, "  "), f"  home: [{', '.join(_num(v, 4) for v in d.home)}]", ""]
    lines += [*_comment(d.limits_note, "  "), "  joint_limits:"]
    lines += [f"    {j}: {_limit(d.limits[j])}" for j in d.joints]
    lines += ["", *_comment(d.fit_note, "  "), "  points:", *sphere_lines(d.spheres)]
    if d.uncovered:
        lines.append(
            f"    # No spheres (no collision geometry, or left out: --moving-only): {', '.join(d.uncovered)}."
        )
    back = (d.tool[0], d.tool[1], d.tool[2] - PEN_BACK)
    lines += [
        "    # Task points (radius 0: not collision spheres): the tool tip, and 10 cm back on its axis.",
        f"    - {{name: pen_tip, frame: {d.tip}, offset: {_vec(d.tool)}, radius: 0.0}}",
        f"    - {{name: pen_back, frame: {d.tip}, offset: {_vec(back)}, radius: 0.0}}",
        "",
        "  # The target is the tip frame's pose at home (its z axis is the pen direction, back -> tip).",
        "  targets:",
        f"    - {{name: target, topic: target, position: {_vec(d.target_position, 6)}, "
        f"orientation: {_vec(d.target_orientation, 8)}}}",
        "  goals:",
        "    - {name: tip, point: pen_tip, target: target, offset: [0.0, 0.0, 0.0], weight: 1.0, k: 10.0}",
        "    - {name: pen_axis, point: pen_back, target: target, offset: [0.0, 0.0, -0.10], "
        "weight: 0.1, k: 10.0}",
        "  link_edges: none",
        "  report: {tip_goal: tip, axis_goal: pen_axis}",
    ]
    return "\n".join(lines) + "\n"


def sphere_lines(groups: Sequence[SphereGroup], rename: Sequence[tuple[str, str]] = ()) -> list[str]:
    """The ``points:`` entries of the spheres, a comment line per link with its figures.

    A sphere is named ``<link>_<i>``, with the first of ``rename``'s (prefix, replacement)
    pairs that fits the link applied (``("left_", "l_")``: ``l_upper_shoulder_0``).
    """
    lines = []
    for g in groups:
        lines.append(
            f"    # {g.link} ({', '.join(g.kinds)}): {len(g.radii)} spheres, protrusion median "
            f"{g.protrusion_median * 1e3:.1f} mm, max {g.protrusion_max * 1e3:.1f} mm."
        )
        stem = next((new + g.link[len(old) :] for old, new in rename if g.link.startswith(old)), g.link)
        for i, (c, r) in enumerate(zip(g.centres, g.radii, strict=True)):
            lines.append(
                f"    - {{name: {stem}_{i}, frame: {g.link}, offset: {_vec(c)}, radius: {_radius(r)}}}"
            )
    return lines


def params_yaml(name: str, robot_file: str) -> str:
    """The parameter file: ``robot: <name>`` for the controller and the sim, defaults otherwise."""
    return "\n".join(
        [
            f"# ROS 2 parameters of {name} (made by make_robot; the robot is described in {robot_file}).",
            "# See config/lwr.yaml for how this file is used; only what differs from the defaults is",
            "# listed, so every law parameter is at its default.",
            "/**/reldist_controller:",
            "  ros__parameters:",
            f"    robot: {name}",
            "",
            "/**/reldist_sim:",
            "  ros__parameters:",
            f"    robot: {name}",
            "",
        ]
    )


def rounded_radius(r: float) -> float:
    """``r`` rounded up to STEP, plus the most the centre's rounding can move it (STEP sqrt(3) / 2)."""
    return math.ceil((r + STEP * math.sqrt(3) / 2) / STEP - 1e-9) * STEP


def _radius(r: float) -> str:
    return f"{rounded_radius(r):.4f}"


def _num(v: float, digits: int = 4) -> str:
    text = f"{v:.{digits}f}".rstrip("0")
    return text + "0" if text.endswith(".") else text


def _vec(v: Sequence[float], digits: int = 4) -> str:
    return "[" + ", ".join(_num(float(x), digits) for x in v) + "]"


def _names(names: Sequence[str]) -> str:
    return "[" + ", ".join(names) + "]"


def _limit(spec: JointLimitSpec) -> str:
    parts = []
    if spec.max_velocity is not None:
        parts.append(f"has_velocity_limits: true, max_velocity: {_num(spec.max_velocity)}")
    parts.append(f"has_acceleration_limits: true, max_acceleration: {_num(spec.max_acceleration or 0.0)}")
    parts.append(f"has_jerk_limits: true, max_jerk: {_num(spec.max_jerk or 0.0)}")
    return "{" + ", ".join(parts) + "}"


def _comment(text: str, indent: str, width: int = 96) -> list[str]:
    """``text`` as comment lines of at most ``width`` characters."""
    out: list[str] = []
    for paragraph in text.split("\n"):
        line = indent + "#"
        for word in paragraph.split():
            if len(line) + 1 + len(word) > width and line != indent + "#":
                out.append(line)
                line = indent + "#"
            line += " " + word
        out.append(line)
    return out
