"""A tracked person as cylinders walking into the LWR's cell: the scenario ``lwr_person`` (issue 20).

In the paper's real experiments a person is tracked (XSENS) and becomes a set of obstacles.
Here the person is what a motion-capture bridge (XSENS MVN or OptiTrack to ROS) publishes:
one Marker CYLINDER per body segment (pose and scale in the world frame, stamped with the
capture instant, a stable id per segment: ns ``person``, ids 0-15 in :data:`SEGMENTS`' order),
the whole body in one MarkerArray per frame, at the scenario node's ``obstacle_rate`` (50 Hz,
the capture rate; a body that stands still is sent once a second). The controller estimates
each segment's velocity from the stamps of its id (core/obstacle_input.py).

The body: an adult of 1.75 m, segment lengths from Winter's anthropometric table (fractions of
the height: thigh 0.245, shank 0.246, upper arm 0.186, forearm 0.146, hand 0.108, foot 0.152);
16 cylinders: pelvis, torso, shoulder girdle, head (with the neck), and on each side upper arm,
forearm, hand, thigh, shin and foot. :func:`body` poses them from a few body parameters
(:class:`BodyPose`): where the person stands and faces, the phase and amplitude of a walk cycle
(hips, knees, the arms swinging against the legs, the pelvis on the stance leg), how far the
trunk leans forward, and where the right wrist is (two-bone inverse kinematics, the elbow down
and out), so that every segment keeps its length and moves smoothly.

The cell. World = the LWR's base frame (z up). The LWR stands on a pedestal: the floor is at
FLOOR = -0.6 m, so the welding table's top (z = 0.21, config/scenes/lwr_table.yaml; not loaded
by the scenario) is at 0.81 m, a workbench's height. The arm works in the x-z plane (y = 0), the
pen on its weld target at (0.55, 0, 0.25).

Timeline of ``lwr_person`` (18.5 s; the weld target holds still at the robot file's pose):

* 0 - 1 s: nobody in the capture volume.
* 1.0 - 4.0 s: the person walks in along -y, facing the arm, from 2 m away to where it stops
  beside the table, its pelvis at (0.44, 0.70) (1.0 m/s at most; the walk cycle's amplitude
  follows the speed, so the legs come together as it stops).
* 4.5 - 5.7 s: it raises its right hand in front of it (wrist to READY) and leans forward 20
  degrees.
* 5.7 - 8.2 s: it pushes the hand across the LWR's task, along -y at the height of the elbow:
  the wrist from READY to REACH, the hand through where the elbow joins the upper arm and the
  forearm at home, its fingertips 8 cm past the arm's plane (the wrist at 0.25 m/s at most).
* 8.2 - 10.2 s: it holds the hand there, still.
* 10.2 - 12.2 s: it draws the hand back to READY; 12.2 - 13.4 s: lowers it and straightens up.
* 13.6 - 14.8 s: it turns round (to its left, facing +x on the way).
* 14.8 - 17.8 s: it walks off along +y to where it came from; its markers are deleted at 18 s.

Only the right hand, forearm and upper arm come near the arm (within 10 cm of a collision
sphere at home); they move at most 0.6 m/s and the arm escapes them by swinging the elbow away
(-y, the way the hand pushes) with the pen on its target: test/bench/test_person.py shows the
counterfactual (avoidance ``none`` collides) and the shipped Session keeping clear.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from reldist_ros.core.config import RobotSpec
from reldist_ros.scenarios.base import FloatArray, Scenario, Scene, SceneShape, Stage, smoothstep, vec3

PERSON_NS = "person"  # marker namespace of the tracked person's segments
FLOOR = -0.6  # [m] world z of the floor (the LWR on a 60 cm pedestal)

# Body dimensions [m], an adult of 1.75 m (Winter's fractions of the height).
THIGH, SHIN, ANKLE = 0.43, 0.43, 0.07  # hip to knee, knee to ankle, ankle above the sole
HIP_HALF = 0.09  # hip joints +-0.09 m to the side of the pelvis centre
TRUNK = 0.50  # hip axis to the shoulders' centre
SHOULDER_HALF = 0.19  # shoulder joints to the side of the trunk axis
UPPER, FORE, HAND = 0.30, 0.26, 0.19  # shoulder to elbow, elbow to wrist, wrist to fingertips
FOOT_BACK, FOOT_FRONT = 0.05, 0.20  # the foot from behind the ankle to the toes

# Walking.
STRIDE = 1.3  # [m] a stride (two steps) at full amplitude
HIP_SWING = 0.35  # [rad] hip flexion amplitude
KNEE_SWING = 0.55  # [rad] knee flexion in the swing phase
ARM_SWING = 0.3  # [rad] shoulder flexion amplitude, against the leg of the same side
ELBOW_BEND = 0.4  # [rad] elbow flexion of a hanging arm

# Where things happen (world frame) and when [s].
START = np.array([0.44, 2.70])  # [m] where the person is first tracked (its pelvis, on the floor)
STOP = np.array([0.44, 0.70])  # [m] where it stands beside the table
READY = np.array([0.25, 0.33, 0.64])  # [m] the right wrist raised in front of the person
REACH = np.array([0.25, 0.11, 0.63])  # [m] the right wrist at the end of the reach
LEAN = 0.35  # [rad] trunk lean while reaching (20 degrees)
T_APPEAR, T_STOP = 1.0, 4.0  # walking in
T_RAISE, T_PUSH, T_HOLD, T_BACK, T_LOWER, T_DOWN = 4.5, 5.7, 8.2, 10.2, 12.2, 13.4
T_TURN, T_TURNED = 13.6, 14.8  # turning round
T_OFF, T_GONE = 17.8, 18.0  # walked off; markers deleted
DURATION = 18.5

FACING_IN = -0.5 * math.pi  # heading (angle of the facing direction from +x) walking in: -y


@dataclass(frozen=True)
class Segment:
    """One body segment: a cylinder of ``radius`` between two of the body's points."""

    name: str
    radius: float  # [m]


SEGMENTS = (
    Segment("pelvis", 0.11),
    Segment("torso", 0.14),
    Segment("shoulders", 0.06),
    Segment("head", 0.09),
    Segment("upper_arm_r", 0.05),
    Segment("forearm_r", 0.04),
    Segment("hand_r", 0.045),
    Segment("upper_arm_l", 0.05),
    Segment("forearm_l", 0.04),
    Segment("hand_l", 0.045),
    Segment("thigh_r", 0.08),
    Segment("shin_r", 0.055),
    Segment("foot_r", 0.045),
    Segment("thigh_l", 0.08),
    Segment("shin_l", 0.055),
    Segment("foot_l", 0.045),
)
SEGMENT_IDS = {s.name: i for i, s in enumerate(SEGMENTS)}


@dataclass(frozen=True)
class BodyPose:
    """The few numbers :func:`body` poses the person from."""

    root: FloatArray  # (2,) [m] the pelvis centre's x, y (world)
    heading: float  # [rad] the facing direction's angle from +x
    phase: float  # [rad] walk cycle of the right leg
    gait: float  # walk cycle amplitude in [0, 1] (0: standing)
    lean: float = 0.0  # [rad] trunk forward lean about the hip axis
    wrist_r: FloatArray | None = None  # (3,) [m] right wrist target (None: the arm hangs, swinging)
    reach: float = 0.0  # in [0, 1]: how far the right elbow is turned from hanging to down and out


def _unit(v: FloatArray) -> FloatArray:
    return v / float(np.linalg.norm(v))


def _leg(hip: FloatArray, f: FloatArray, phase: float, gait: float) -> tuple[FloatArray, FloatArray]:
    """(knee, ankle) of a leg at ``phase`` of the walk cycle (world), hip flexion forward."""
    flex = gait * HIP_SWING * math.sin(phase)
    knee_flex = gait * KNEE_SWING * (0.5 + 0.5 * math.cos(phase)) ** 2  # bent while swinging forward
    down = np.array([0.0, 0.0, -1.0])
    knee = hip + THIGH * (math.sin(flex) * f + math.cos(flex) * down)
    ankle = knee + SHIN * (math.sin(flex - knee_flex) * f + math.cos(flex - knee_flex) * down)
    return knee, ankle


def _hip_height(phase: float, gait: float) -> float:
    """[m] the hip joints' height over the floor: the longer (stance) leg stands on it."""
    heights = []
    for p in (phase, phase + math.pi):
        flex = gait * HIP_SWING * math.sin(p)
        knee_flex = gait * KNEE_SWING * (0.5 + 0.5 * math.cos(p)) ** 2
        heights.append(THIGH * math.cos(flex) + SHIN * math.cos(flex - knee_flex) + ANKLE)
    return max(heights)


def _hanging_arm(
    shoulder: FloatArray, f: FloatArray, out: FloatArray, swing: float
) -> tuple[FloatArray, FloatArray]:
    """(elbow, wrist) of an arm hanging from ``shoulder``, swung forward by ``swing`` [rad]."""
    down = np.array([0.0, 0.0, -1.0])
    upper = _unit(math.sin(swing) * f + math.cos(swing) * down + 0.08 * out)
    bend = swing + ELBOW_BEND
    fore = _unit(math.sin(bend) * f + math.cos(bend) * down + 0.08 * out)
    elbow = shoulder + UPPER * upper
    return elbow, elbow + FORE * fore


def two_bone(shoulder: FloatArray, wrist: FloatArray, pole: FloatArray) -> FloatArray:
    """The elbow (3,) [m] of an arm from ``shoulder`` to ``wrist``, bent towards ``pole``.

    The wrist is brought within 99.9 % of the arm's reach (a target beyond it is not reached).
    """
    d_vec = wrist - shoulder
    d = min(float(np.linalg.norm(d_vec)), 0.999 * (UPPER + FORE))
    u = _unit(d_vec)
    a = (UPPER**2 - FORE**2 + d**2) / (2.0 * d)
    h = math.sqrt(max(UPPER**2 - a**2, 0.0))
    n = _unit(pole - (pole @ u) * u)
    return shoulder + a * u + h * n


def body(pose: BodyPose) -> dict[str, tuple[FloatArray, FloatArray]]:
    """The segments' end points (start (3,), end (3,)) [m], world frame, by segment name."""
    f = np.array([math.cos(pose.heading), math.sin(pose.heading), 0.0])  # forward
    left = np.array([-f[1], f[0], 0.0])
    up = np.array([0.0, 0.0, 1.0])
    hip_z = FLOOR + _hip_height(pose.phase, pose.gait)
    pelvis = np.array([pose.root[0], pose.root[1], hip_z])
    axis = math.cos(pose.lean) * up + math.sin(pose.lean) * f  # the trunk's
    neck = pelvis + TRUNK * axis
    segs: dict[str, tuple[FloatArray, FloatArray]] = {
        "pelvis": (pelvis - 0.17 * left + 0.03 * axis, pelvis + 0.17 * left + 0.03 * axis),
        "torso": (pelvis + 0.08 * axis, neck),
        "shoulders": (neck - 0.22 * left, neck + 0.22 * left),
        "head": (neck + 0.06 * axis, neck + 0.32 * axis),
    }
    for side, sign, phase in (("r", -1.0, pose.phase), ("l", 1.0, pose.phase + math.pi)):
        out = sign * left
        shoulder = neck + SHOULDER_HALF * out
        elbow, wrist = _hanging_arm(shoulder, f, out, -pose.gait * ARM_SWING * math.sin(phase))
        if side == "r" and pose.wrist_r is not None:
            pole = (1.0 - pose.reach) * (elbow - shoulder) + pose.reach * (0.6 * out - 0.8 * up)
            wrist = pose.wrist_r
            elbow = two_bone(shoulder, wrist, pole)
            wrist = elbow + FORE * _unit(wrist - elbow)
        hand = wrist + HAND * _unit(wrist - elbow)
        hip = pelvis + sign * HIP_HALF * left
        knee, ankle = _leg(hip, f, phase, pose.gait)
        sole = ankle - 0.035 * up
        segs[f"upper_arm_{side}"] = (shoulder, elbow)
        segs[f"forearm_{side}"] = (elbow, wrist)
        segs[f"hand_{side}"] = (wrist, hand)
        segs[f"thigh_{side}"] = (hip, knee)
        segs[f"shin_{side}"] = (knee, ankle)
        segs[f"foot_{side}"] = (sole - FOOT_BACK * f, sole + FOOT_FRONT * f)
    return segs


def _orientation(axis: FloatArray, reference: FloatArray) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w) of the frame with z along ``axis`` and x towards ``reference``."""
    z = _unit(axis)
    x = _unit(reference - (reference @ z) * z)
    y = (z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0])  # z x x
    q = pin.Quaternion(np.column_stack((x, y, z))).coeffs()  # (x, y, z, w)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def cylinders(pose: BodyPose) -> dict[Hashable, SceneShape]:
    """The person at ``pose`` as Marker CYLINDERs, keyed (PERSON_NS, segment id)."""
    f = np.array([math.cos(pose.heading), math.sin(pose.heading), 0.0])
    left = np.array([-f[1], f[0], 0.0])
    ends = body(pose)
    out: dict[Hashable, SceneShape] = {}
    for i, seg in enumerate(SEGMENTS):
        a, b = ends[seg.name]
        # The segment frame's x: forward for the segments across the body, else to the left.
        reference = f if seg.name in ("pelvis", "shoulders") else left
        d = 2.0 * seg.radius
        out[(PERSON_NS, i)] = SceneShape(
            "cylinder", vec3(0.5 * (a + b)), _orientation(b - a, reference),
            (d, d, float(np.linalg.norm(b - a))),
        )  # fmt: skip
    return out


def _walked(t: float) -> tuple[FloatArray, float, float, float]:
    """(root (2,) [m], heading [rad], distance walked [m], speed [m/s]) at ``t``."""
    span = float(np.linalg.norm(STOP - START))
    walk_in, walk_out = T_STOP - T_APPEAR, T_OFF - T_TURNED
    if t < T_TURN:
        s = (t - T_APPEAR) / walk_in
        u = smoothstep(s)
        v = 6.0 * s * (1.0 - s) * span / walk_in if 0.0 < s < 1.0 else 0.0
        return START + u * (STOP - START), FACING_IN, u * span, v
    turn = smoothstep((t - T_TURN) / (T_TURNED - T_TURN))
    heading = FACING_IN + math.pi * turn  # to the left, through +x
    s = (t - T_TURNED) / walk_out
    u = smoothstep(s)
    v = 6.0 * s * (1.0 - s) * span / walk_out if 0.0 < s < 1.0 else 0.0
    return STOP + u * (START - STOP), heading, (1.0 + u) * span, v


def _rise(t: float, t0: float, t1: float) -> float:
    """0 before ``t0``, 1 after ``t1``, smoothly between."""
    return smoothstep((t - t0) / (t1 - t0))


def person_pose(t: float) -> BodyPose:
    """The person's :class:`BodyPose` at scenario time ``t`` [s] (the timeline of the docstring)."""
    root, heading, walked, speed = _walked(t)
    v_peak = 1.5 * float(np.linalg.norm(STOP - START)) / (T_STOP - T_APPEAR)
    gait = min(1.0, speed / v_peak)
    phase = 2.0 * math.pi * walked / STRIDE
    raised = _rise(t, T_RAISE, T_PUSH) * (1.0 - _rise(t, T_LOWER, T_DOWN))  # 0 -> 1 -> 0
    pushed = _rise(t, T_PUSH, T_HOLD) * (1.0 - _rise(t, T_BACK, T_LOWER))
    if raised <= 0.0:
        return BodyPose(root, heading, phase, gait)
    hanging = body(BodyPose(root, heading, phase, gait, raised * LEAN))["forearm_r"][1]
    wrist = hanging + raised * (READY - hanging) + pushed * (REACH - READY)
    return BodyPose(root, heading, phase, gait, raised * LEAN, wrist, raised)


def present(t: float) -> bool:
    """Whether the person is in the capture volume at ``t`` [s]."""
    return T_APPEAR <= t < T_GONE


def person_scenarios(spec: RobotSpec, seed: int) -> dict[str, Scenario]:
    """The LWR's person scenario (``seed`` unused: the person is the same every run)."""
    stage = Stage.of(spec)
    targets = stage.at(stage.p0)

    def scene(t: float) -> Scene:
        if not present(t):
            return Scene(targets)
        return Scene(targets, shapes=cylinders(person_pose(t)))

    name = "lwr_person"
    description = "a tracked person (16 cylinders) walks in, reaches across the arm, walks off"
    return {name: Scenario(name, "lwr", DURATION, description, scene)}


NAMES: dict[str, str] = {"lwr_person": "lwr"}  # scenario -> robot
BUILDERS: dict[str, Callable[[RobotSpec, int], dict[str, Scenario]]] = {"lwr": person_scenarios}
