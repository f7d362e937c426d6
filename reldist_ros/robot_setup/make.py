"""make_robot's pipeline: a URDF in, a robot file and its parameter file out.

:func:`make_robot` reads the chain base -> tip (:func:`read_chain`), the limits (the URDF's
velocities, a MoveIt ``joint_limits.yaml`` or conservative defaults for acceleration and
jerk), fits the collision spheres of every link with collision geometry
(:mod:`~reldist_ros.robot_setup.fit`), chooses home (:mod:`~reldist_ros.robot_setup.home`),
puts the target at the home tip pose, measures the protrusion against PyBullet at home and
writes the two files (:mod:`~reldist_ros.robot_setup.writer`), then loads the robot file back
(``core/config.py``, ``core/robot.py``) and checks that home meets its goals.
:func:`sphere_report` measures any robot file's spheres the same way (``--report-only``).
No rclpy here.
"""

from __future__ import annotations

import math
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pinocchio as pin
import pybullet as pb

from reldist_ros.core.config import (
    PARAMS_SUFFIX,
    GoalSpec,
    PointSpec,
    ReportSpec,
    RobotSpec,
    TargetSpec,
    example_robot_data_share,
    load_robot_file,
    quaternion_matrix,
    share_dir,
)
from reldist_ros.core.exceptions import ConfigError
from reldist_ros.core.limits import JointLimitSpec, load_joint_limits_file
from reldist_ros.core.robot import RobotModel
from reldist_ros.robot_setup import fit, home, writer
from reldist_ros.sim.world import World

FloatArray = npt.NDArray[np.float64]
Log = Callable[[str], None]

DEFAULT_ACCELERATION = 10.0  # [rad/s^2] when no joint_limits.yaml gives one (issue #17: <= 20)
DEFAULT_JERK = 5000.0  # [rad/s^3] (full acceleration in 2 ms, as the shipped robots)
MOVABLE = ("revolute", "prismatic", "continuous")


@dataclass(frozen=True)
class Chain:
    """The controlled chain of a URDF and what is locked."""

    base: str
    tip: str
    joints: tuple[str, ...]  # movable joints base -> tip
    locked: dict[str, float]  # every other 1-dof movable joint: 0 (clipped into its limits)
    velocity: dict[str, float]  # [rad/s or m/s] the URDF's velocity limit of each chain joint
    links: tuple[str, ...]  # every link of the URDF
    moving: tuple[str, ...]  # the links a chain joint moves (below its first movable joint)


@dataclass(frozen=True)
class MakeOptions:
    """The command line of make_robot."""

    urdf: str
    tip: str
    name: str
    out: Path
    # where the parameter file goes as <name>.yaml (default: <out>/<name>.params.yaml, beside the
    # robot file, where core/config.robot_params_file finds it)
    config_dir: Path | None = None
    tool: tuple[float, float, float] = (0.0, 0.0, 0.0)
    base: str | None = None
    home: tuple[float, ...] | None = None
    joint_limits: str | None = None
    limits_source: str = ""  # a citation for the joint_limits.yaml's values, written in the comment
    slack: float = fit.DEFAULT_SLACK
    spacing: float = fit.DEFAULT_SPACING
    sphere_cost: float = fit.DEFAULT_SPHERE_COST
    max_spheres: int = fit.DEFAULT_MAX_SPHERES
    moving_only: bool = False  # fit only the links a chain joint moves (not a fixed torso, pedestal)
    command: str = ""


@dataclass(frozen=True)
class SphereReport:
    """A robot file's spheres against PyBullet's geometry at home."""

    spheres: int
    median: float  # [m] protrusion of the union's outer surface
    p90: float  # [m]
    maximum: float  # [m]


@dataclass(frozen=True)
class MadeRobot:
    """What make_robot wrote and measured."""

    robot_file: Path
    params_file: Path
    fits: tuple[fit.LinkFit, ...]
    home: home.Home | None  # None: given
    sigma_min: float
    report: SphereReport
    seconds: dict[str, float] = field(default_factory=dict)  # [s] by phase


# --- the URDF ------------------------------------------------------------------------------
def resolve_urdf(uri: str) -> tuple[Path, str]:
    """(the URDF's path, the URI the robot file names it by) for a path or a URI.

    ``package://reldist_ros/``, ``package://example-robot-data/`` and other ament packages,
    ``example-robot-data://``, ``pybullet_data://`` or a file path.
    """
    import pybullet_data

    roots = {
        "example-robot-data://": example_robot_data_share,
        "pybullet_data://": lambda: Path(pybullet_data.getDataPath()),
    }
    if uri.startswith("package://"):
        path = fit.mesh_file(uri, Path.cwd(), "--urdf")
    else:
        path = next((root() / uri[len(s) :] for s, root in roots.items() if uri.startswith(s)), Path(uri))
    if not path.is_file():
        raise ConfigError(f"--urdf {uri!r}: {path} does not exist")
    path = path.resolve()
    for scheme, root in [("package://reldist_ros/", share_dir), *roots.items()]:
        try:
            return path, scheme + str(path.relative_to(root().resolve()))
        except (ValueError, ConfigError):
            continue
    return path, str(path)


def read_chain(urdf: Path, tip: str, base: str | None = None) -> Chain:
    """The chain ``base`` (default: the root link) -> ``tip``; errors name the link and list them."""
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ConfigError(f"{urdf}: cannot read the URDF ({exc})") from None
    links = tuple(str(link.get("name")) for link in root.iter("link"))
    joints = list(root.iter("joint"))
    by_child = {_child(j): j for j in joints}
    roots = [link for link in links if link not in by_child]
    for what, link in (("--tip", tip), ("--base", base)):
        if link is not None and link not in links:
            raise ConfigError(f"{what} {link!r} is not a link of {urdf}; its links are: {', '.join(links)}")
    start = base if base is not None else roots[0]
    chain: list[ET.Element] = []
    link = tip
    while link != start:
        if link not in by_child:
            raise ConfigError(f"--tip {tip!r} is not below --base {start!r} in {urdf}")
        joint = by_child[link]
        chain.append(joint)
        link = _parent(joint)
    chain.reverse()
    movable = [j for j in chain if j.get("type") in MOVABLE]
    for j in movable:
        if j.get("type") == "continuous":
            raise ConfigError(
                f"joint {j.get('name')!r} is continuous: the controller needs position limits "
                "(make it revolute with <limit lower upper>)"
            )
    if not movable:
        raise ConfigError(f"the chain {start} -> {tip} of {urdf} has no movable joint")
    names = tuple(str(j.get("name")) for j in movable)
    velocity = {}
    for j in movable:
        v = _limit(j, "velocity")
        if v is None or not math.isfinite(v) or v <= 0:
            raise ConfigError(
                f"joint {j.get('name')!r} of {urdf} has no velocity limit > 0 (<limit velocity=...>)"
            )
        velocity[str(j.get("name"))] = v
    locked = {}
    for j in joints:
        if j.get("type") in ("revolute", "prismatic") and j.get("name") not in names:
            lo, hi = _limit(j, "lower"), _limit(j, "upper")
            locked[str(j.get("name"))] = float(
                np.clip(0.0, lo if lo is not None else 0.0, hi if hi is not None else 0.0)
            )
    children: dict[str, list[str]] = {}
    for j in joints:
        children.setdefault(_parent(j), []).append(_child(j))
    moving, todo = [], [_child(movable[0])]
    while todo:
        link = todo.pop()
        moving.append(link)
        todo += children.get(link, [])
    return Chain(start, tip, names, locked, velocity, links, tuple(m for m in links if m in set(moving)))


def _child(joint: ET.Element) -> str:
    element = joint.find("child")
    return str(element.get("link")) if element is not None else ""


def _parent(joint: ET.Element) -> str:
    element = joint.find("parent")
    return str(element.get("link")) if element is not None else ""


def _limit(joint: ET.Element, key: str) -> float | None:
    element = joint.find("limit")
    value = None if element is None else element.get(key)
    return None if value is None else float(value)


def joint_limits(chain: Chain, path: str | None) -> tuple[dict[str, JointLimitSpec], list[str]]:
    """Per joint: the file's limits, defaults where it gives none; and the joints defaulted."""
    given = load_joint_limits_file(path, chain.joints) if path else {}
    out, defaulted = {}, []
    for j in chain.joints:
        spec = given.get(j, JointLimitSpec())
        if spec.max_acceleration is None or spec.max_jerk is None:
            defaulted.append(j)
        out[j] = JointLimitSpec(
            spec.max_velocity,
            spec.max_acceleration if spec.max_acceleration is not None else DEFAULT_ACCELERATION,
            spec.max_jerk if spec.max_jerk is not None else DEFAULT_JERK,
        )
    return out, defaulted


# --- the pipeline --------------------------------------------------------------------------
def make_robot(opts: MakeOptions, log: Log = print) -> MadeRobot:
    """Write ``<out>/<name>.yaml`` and its parameter file; see the module docstring.

    The parameter file is ``<out>/<name>.params.yaml``, or ``<config_dir>/<name>.yaml``.
    """
    if not opts.name.replace("_", "").isalnum():
        raise ConfigError(f"--name {opts.name!r}: letters, digits and _ only (it is the robot: parameter)")
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    urdf, uri = resolve_urdf(opts.urdf)
    chain = read_chain(urdf, opts.tip, opts.base)
    limits, defaulted = joint_limits(chain, opts.joint_limits)
    log(f"make_robot: {urdf}: chain {chain.base} -> {chain.tip}, joints {', '.join(chain.joints)}")

    fits = _fit_links(urdf, opts, chain.moving if opts.moving_only else None)
    seconds["fit"] = sum(f.seconds for f in fits)
    spec = _spec(opts.name, urdf, chain, limits, fits, opts.tool, None)
    model = RobotModel(spec)
    world = World(urdf, chain.joints, chain.locked)
    try:
        t1 = time.perf_counter()
        chosen, q_home = _home(model, chain, opts, world, log)
        seconds["home"] = time.perf_counter() - t1
        q_home = np.round(q_home, 4)
        s_min = home.sigma_min(model, chain.tip, opts.tool, q_home)
        groups = _protrusions(world, q_home, fits, log)
    finally:
        world.close()
    placement = model.frame_placement(q_home, chain.tip)
    position = placement[:3, :3] @ np.asarray(opts.tool) + placement[:3, 3]
    quat = pin.Quaternion(placement[:3, :3]).normalized()
    draft = writer.RobotDraft(
        name=opts.name,
        urdf=uri,
        base=chain.base,
        tip=chain.tip,
        tool=opts.tool,
        joints=chain.joints,
        locked=chain.locked,
        home=tuple(float(v) for v in q_home),
        home_note=_home_note(chosen, s_min, position),
        limits=limits,
        limits_note=_limits_note(opts, defaulted, chain),
        spheres=groups,
        fit_note=_fit_note(opts, fits),
        target_position=(float(position[0]), float(position[1]), float(position[2])),
        target_orientation=(float(quat.x), float(quat.y), float(quat.z), float(quat.w)),
        command=opts.command or f"make_robot --urdf {opts.urdf} --tip {opts.tip} --name {opts.name}",
        uncovered=tuple(link for link in chain.links if link not in {f.link for f in fits}),
    )
    opts.out.mkdir(parents=True, exist_ok=True)
    robot_file = opts.out / f"{opts.name}.yaml"
    params_file = (
        opts.config_dir / f"{opts.name}.yaml"
        if opts.config_dir is not None
        else opts.out / f"{opts.name}{PARAMS_SUFFIX}"
    )
    params_file.parent.mkdir(parents=True, exist_ok=True)
    robot_file.write_text(writer.robot_yaml(draft))
    params_file.write_text(writer.params_yaml(opts.name, f"robots/{opts.name}.yaml"))
    report = check_written(robot_file, log)
    seconds["total"] = time.perf_counter() - t0
    log(
        f"make_robot: wrote {robot_file} and {params_file} in {seconds['total']:.1f} s "
        f"(fit {seconds['fit']:.1f} s)"
    )
    return MadeRobot(robot_file, params_file, tuple(fits), chosen, s_min, report, seconds)


def _fit_links(urdf: Path, opts: MakeOptions, only: Sequence[str] | None) -> list[fit.LinkFit]:
    fits = []
    for link, pieces in fit.link_geometry(urdf).items():
        if only is not None and link not in only:
            continue
        f = fit.fit_link(link, pieces, opts.slack, opts.spacing, opts.sphere_cost, opts.max_spheres)
        if f.coverage < 1.0:
            raise ConfigError(f"link {link!r}: the spheres enclose only {f.coverage:.4f} of its samples")
        fits.append(f)
    return fits


def _spec(
    name: str,
    urdf: Path,
    chain: Chain,
    limits: dict[str, JointLimitSpec],
    fits: Sequence[fit.LinkFit],
    tool: Sequence[float],
    q_home: FloatArray | None,
) -> RobotSpec:
    """A RobotSpec of the spheres and the task points (home: mid-range if None), for the model."""
    points = [
        PointSpec(f"{f.link}_{i}", f.link, (float(c[0]), float(c[1]), float(c[2])), float(r))
        for f in fits
        for i, (c, r) in enumerate(zip(f.centres, f.radii, strict=True))
    ]
    points.append(PointSpec("pen_tip", chain.tip, (tool[0], tool[1], tool[2]), 0.0))
    full = pin.buildModelFromUrdf(str(urdf))
    lo = np.array([full.lowerPositionLimit[full.joints[full.getJointId(j)].idx_q] for j in chain.joints])
    hi = np.array([full.upperPositionLimit[full.joints[full.getJointId(j)].idx_q] for j in chain.joints])
    q = 0.5 * (lo + hi) if q_home is None else q_home
    return RobotSpec(
        name=name,
        urdf=urdf,
        joints=chain.joints,
        locked_joints=dict(chain.locked),
        home=tuple(float(v) for v in q),
        points=tuple(points),
        targets=(TargetSpec("target", "target", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),),
        goals=(GoalSpec("tip", "pen_tip", "target", None, (0.0, 0.0, 0.0), 1.0, 10.0, 0.0),),
        link_edges=(),
        report=ReportSpec("tip", None),
        joint_limits=limits,
    )


def _home(
    model: RobotModel, chain: Chain, opts: MakeOptions, world: World, log: Log
) -> tuple[home.Home | None, FloatArray]:
    if opts.home is not None:
        q = np.asarray(opts.home, dtype=float)
        if q.shape != (model.nv,):
            raise ConfigError(f"--home: expected {model.nv} values ({', '.join(chain.joints)}), got {len(q)}")
        for j, v, lo, hi in zip(chain.joints, q, model.q_lower, model.q_upper, strict=True):
            if not lo <= v <= hi:
                raise ConfigError(f"--home: joint {j!r} = {v:g} is outside its limits [{lo:g}, {hi:g}]")
        return None, q
    check = home.PoseCheck(world, np.clip(np.zeros(model.nv), model.q_lower, model.q_upper))
    chosen = home.choose_home(model, chain.tip, opts.tool, check)
    log(
        f"make_robot: home {np.round(chosen.q, 4).tolist()}: smallest singular value of the 6-D tip "
        f"Jacobian {chosen.sigma_min:.3f} ({chosen.tried} configurations tried; {len(check.pairs)} link "
        f"pairs checked for self-collision, {check.default_pairs} touching at the reference pose left out)"
    )
    return chosen, chosen.q


def _protrusions(
    world: World, q: FloatArray, fits: Sequence[fit.LinkFit], log: Log
) -> tuple[writer.SphereGroup, ...]:
    """Each link's spheres against its own geometry (PyBullet, at ``q``), printed per link."""
    world.reset(q)
    groups = []
    log(
        f"{'link':24s} {'spheres':>7s} {'samples':>8s} {'coverage':>8s} "
        f"{'protrusion median / max [mm]':>30s} {'fit [s]':>7s}"
    )
    for f in fits:
        pos, quat = world.link_pose(f.link)
        rot = np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3)
        radii = np.array([writer.rounded_radius(r) for r in f.radii])
        centres = np.round(f.centres, 4)
        pr = fit.protrusion(world, fit.outer_surface(centres, radii) @ rot.T + pos, [f.link])
        groups.append(
            writer.SphereGroup(
                f.link, f.kinds, centres.tolist(), radii.tolist(), float(np.median(pr)), float(pr.max())
            )
        )
        log(
            f"{f.link:24s} {len(f.radii):7d} {f.samples:8d} {f.coverage:8.4f} "
            f"{np.median(pr) * 1e3:16.1f} / {pr.max() * 1e3:5.1f}       {f.seconds:7.1f}"
        )
    return tuple(groups)


def _home_note(chosen: home.Home | None, s_min: float, tip: FloatArray) -> str:
    where = f"tip at ({tip[0]:.3f}, {tip[1]:.3f}, {tip[2]:.3f}) m"
    if chosen is None:
        return (
            f"Home [rad]: given (--home); {where}. Smallest singular value of the 6-D tip Jacobian "
            f"here: {s_min:.3f}."
        )
    return (
        f"Home [rad]: chosen by make_robot, the largest smallest singular value of the 6-D tip "
        f"Jacobian (tool point) found in the joint box {home.DEFAULT_MARGIN:g} of each range away from "
        f"the limits ({home.SEEDS} seeds, the best {home.REFINED} refined by Nelder-Mead), with the pen "
        f"within {math.degrees(home.TOOL_TILT):g} degrees of straight down and its tip "
        f"{home.TIP_HEIGHT * 100:g} cm above z = 0 and {home.TIP_REACH * 100:g} cm out from the "
        "base's z axis (the task"
        + ("" if chosen.penalty == 0 else f", missed by a penalty of {chosen.penalty:.3f}")
        + f"), free of self-collision (non-adjacent links {home.SELF_CLEARANCE * 100:g} cm apart) and "
        f"above z = 0: {s_min:.3f}; {where}."
    )


def _limits_note(opts: MakeOptions, defaulted: Sequence[str], chain: Chain) -> str:
    text = (
        "Acceleration [rad/s^2] and jerk [rad/s^3] limits, in the layout of a MoveIt / ros2_control "
        "joint_limits.yaml (a user's own file overrides them: parameter joint_limits_file). Velocity "
        "limits are the URDF's."
    )
    if opts.joint_limits:
        text += f" From {opts.joint_limits}" + (f" ({opts.limits_source})." if opts.limits_source else ".")
    if defaulted:
        every = len(defaulted) == len(chain.joints)
        text += (
            f" {'No' if every else 'For ' + ', '.join(defaulted) + ' no'} acceleration or jerk limit "
            "was given, so "
            f"these are make_robot's conservative defaults, {DEFAULT_ACCELERATION:g} rad/s^2 (at most 20 as "
            f"issue #17 asks) and {DEFAULT_JERK:g} rad/s^3 (full acceleration in 2 ms)."
        )
    return text


def _fit_note(opts: MakeOptions, fits: Sequence[fit.LinkFit]) -> str:
    n = sum(len(f.radii) for f in fits)
    return (
        "Collision spheres (offsets [m] in the link frames) enclose PyBullet's collision geometry of "
        "each link: meshes as the convex hull of their vertices plus PyBullet's 1 mm margin, boxes, "
        "spheres and (implicit) cylinders exactly, in the link frame with the collision origin. Fitted "
        f"per link by make_robot (reldist_ros/robot_setup/fit.py): samples at most {opts.spacing * 1e3:g} mm "
        f"apart on that geometry, a greedy set cover of candidate spheres inside it, each sample at "
        f"least {opts.slack * 1e3:g} mm inside a sphere, then Lloyd-like rounds moving each sphere to "
        f"where it protrudes least, then each shrunk to what only it covers; {n} "
        "spheres in all. Protrusion: how far the union's surface lies outside the link's geometry "
        "(PyBullet's closest points)."
    )


# --- refitting a robot file's spheres ------------------------------------------------------
def refit(
    spec: RobotSpec, opts: MakeOptions, rename: Sequence[tuple[str, str]] = (), log: Log = print
) -> tuple[list[str], SphereReport]:
    """Fitted spheres for the links check_robot covers: their lines, and the refitted robot's report.

    The links are check_robot's (:func:`~reldist_ros.robot_setup.check.covered_links`,
    ``auto``): every link a controlled joint moves and every fixed one that carries a sphere,
    those with collision geometry. The lines (:func:`writer.sphere_lines`) replace the file's
    spheres of those links; a sphere that covers something the URDF does not have (a held
    tool) is the user's to keep. The report is :func:`sphere_report`'s, of the file with its
    spheres on those links replaced.
    """
    from reldist_ros.robot_setup.check import covered_links  # check imports the loop: only here

    geometry = fit.link_geometry(spec.urdf)
    model = RobotModel(spec)
    world = World.from_spec(spec)
    try:
        links = [link for link in covered_links(spec, world) if link in geometry]
        fits = []
        for link in links:
            f = fit.fit_link(
                link, geometry[link], opts.slack, opts.spacing, opts.sphere_cost, opts.max_spheres
            )
            if f.coverage < 1.0:
                raise ConfigError(f"link {link!r}: the spheres enclose only {f.coverage:.4f} of its samples")
            fits.append(f)
        groups = _protrusions(world, model.home, fits, log)
    finally:
        world.close()
    points = [
        PointSpec(f"{g.link}_{i}", g.link, (c[0], c[1], c[2]), r)
        for g in groups
        for i, (c, r) in enumerate(zip(g.centres, g.radii, strict=True))
    ]
    kept = [p for p in spec.points if p.radius == 0 or p.frame not in links]
    report = sphere_report(replace(spec, points=tuple(points + kept)), log)
    return writer.sphere_lines(groups, rename), report


# --- checks --------------------------------------------------------------------------------
def check_written(robot_file: Path, log: Log = print) -> SphereReport:
    """Load the written file back, check that home meets its goals; its sphere report."""
    spec = load_robot_file(robot_file)
    model = RobotModel(spec)
    state = model.compute(model.home)
    for goal in spec.goals:
        t = spec.target(str(goal.target))
        g = np.asarray(t.position) + quaternion_matrix(t.orientation) @ np.asarray(goal.offset)
        error = float(np.linalg.norm(state.positions[spec.point_index(goal.point)] - g))
        if error > 1e-3:
            raise ConfigError(f"{robot_file}: goal {goal.name!r} is {error * 1e3:.2f} mm off at home")
    return sphere_report(spec, log)


def sphere_report(spec: RobotSpec, log: Log = print) -> SphereReport:
    """The union of a robot's collision spheres at home against all of PyBullet's geometry."""
    model = RobotModel(spec)
    collision = model.radii > 0
    if not np.any(collision):
        log(f"{spec.name}: no collision spheres (no link has collision geometry): obstacles are not avoided")
        return SphereReport(0, 0.0, 0.0, 0.0)
    world = World.from_spec(spec)
    try:
        world.reset(model.home)
        centres = model.compute(model.home).positions[collision]
        radii = model.radii[collision]
        pr = fit.protrusion(world, fit.outer_surface(centres, radii), None)
    finally:
        world.close()
    report = SphereReport(
        int(collision.sum()), float(np.median(pr)), float(np.percentile(pr, 90)), float(pr.max())
    )
    log(
        f"{spec.name}: {report.spheres} spheres at home, protrusion beyond the robot's collision geometry: "
        f"median {report.median * 1e3:.1f} mm, p90 {report.p90 * 1e3:.1f} mm, "
        f"max {report.maximum * 1e3:.1f} mm"
    )
    return report
