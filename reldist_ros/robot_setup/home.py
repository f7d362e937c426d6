"""The home pose make_robot chooses: well conditioned, away from the joint limits, self-collision free.

:func:`tip_jacobian` is the 6-D Jacobian (linear rows at the tool point, then angular, world
frame) of the tip frame with its tool offset, from Pinocchio on a
:class:`~reldist_ros.core.robot.RobotModel`. :func:`choose_home` maximises its smallest
singular value sigma_min over the joint box shrunk by ``margin`` (a fraction of each joint's
range) from each limit, less a penalty outside the shipped robots' task (:func:`task_penalty`:
the pen within 30 degrees of straight down, its tip 15 cm above the base plane and 30 cm out
from the base's axis): seeded random configurations, the best refined by Nelder-Mead (scipy),
the first one that :class:`PoseCheck` passes kept. :class:`PoseCheck` asks PyBullet: no two
links closer than 1 cm unless they are adjacent (a joint between them, as MoveIt's SRDF
"Adjacent"; links without geometry are passed through) or already touch at the reference pose
(MoveIt's "Default"), and no moving link below the base plane z = 0. No rclpy here.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pinocchio as pin
import pybullet as pb
from scipy.optimize import minimize

from reldist_ros.core.exceptions import ConfigError
from reldist_ros.core.robot import RobotModel
from reldist_ros.sim.world import World

FloatArray = npt.NDArray[np.float64]

DEFAULT_MARGIN = 0.1  # the fraction of each joint's range kept from either limit
SEEDS = 256  # random configurations tried
REFINED = 8  # the best of them refined
SELF_CLEARANCE = 0.01  # [m] non-adjacent links at least this far apart at home
FLOOR = 0.0  # [m] moving links above this height (the base plane)
# The task of the shipped robots (a pen orthogonal to a surface below): the search prefers the
# tool's z axis within TOOL_TILT of straight down, its tip TIP_HEIGHT above the base plane
# and TIP_REACH out.
TOOL_TILT = math.radians(30.0)
TIP_HEIGHT = 0.15  # [m]
TIP_REACH = 0.3  # [m] from the base's z axis (in front of the robot, not above its base)
PENALTY = 10.0  # per unit of cosine or metre outside those


@dataclass(frozen=True)
class Home:
    """The chosen home and how well conditioned it is."""

    q: FloatArray  # (nv,) [rad] command order
    sigma_min: float  # smallest singular value of the 6-D tip Jacobian
    penalty: float  # the task penalty there (0: pen down, tip high enough)
    tried: int  # configurations evaluated


def tip_jacobian(model: RobotModel, frame: str, tool: Sequence[float], q: FloatArray) -> FloatArray:
    """(6, nv) [linear at the tool point; angular] world-frame Jacobian of ``frame`` + ``tool``."""
    pm = model.model
    data = model.data
    qm = np.zeros(pm.nq)
    qm[model_order(model)] = q
    pin.framesForwardKinematics(pm, data, qm)
    fid = pm.getFrameId(frame)
    jac = pin.computeFrameJacobian(pm, data, qm, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    arm = data.oMf[fid].rotation @ np.asarray(tool, dtype=float)  # tool offset, world frame
    skew = np.array([[0.0, -arm[2], arm[1]], [arm[2], 0.0, -arm[0]], [-arm[1], arm[0], 0.0]])
    linear = jac[:3] - skew @ jac[3:]  # v_tool = v + omega x arm
    out = np.vstack([linear, jac[3:]])
    return np.asarray(out[:, model_order(model)], dtype=float)


def model_order(model: RobotModel) -> npt.NDArray[np.intp]:
    """Perm (nv,): the model's dof index of each joint in command order."""
    pm = model.model
    return np.array([pm.joints[pm.getJointId(j)].idx_q for j in model.joint_names], dtype=np.intp)


def sigma_min(model: RobotModel, frame: str, tool: Sequence[float], q: FloatArray) -> float:
    """The smallest singular value of :func:`tip_jacobian`."""
    return float(np.linalg.svd(tip_jacobian(model, frame, tool, q), compute_uv=False)[-1])


def task_penalty(model: RobotModel, frame: str, tool: Sequence[float], q: FloatArray) -> float:
    """The penalty of a pose outside the task: 0 when it is inside.

    Inside: the pen points down within TOOL_TILT, its tip TIP_HEIGHT above the base plane and
    TIP_REACH out from the base's z axis.
    """
    placement = model.frame_placement(q, frame)
    tip = placement[:3, :3] @ np.asarray(tool, dtype=float) + placement[:3, 3]
    down = -float(placement[2, 2])  # cos of the tool z axis to straight down
    reach = float(np.hypot(tip[0], tip[1]))
    misses = (math.cos(TOOL_TILT) - down, TIP_HEIGHT - float(tip[2]), TIP_REACH - reach)
    return PENALTY * sum(max(0.0, m) for m in misses)


def score(model: RobotModel, frame: str, tool: Sequence[float], q: FloatArray) -> float:
    """What the search maximises: sigma_min less the task penalty."""
    return sigma_min(model, frame, tool, q) - task_penalty(model, frame, tool, q)


def choose_home(
    model: RobotModel,
    frame: str,
    tool: Sequence[float],
    check: Callable[[FloatArray], bool] | None = None,
    margin: float = DEFAULT_MARGIN,
    seed: int = 0,
) -> Home:
    """The best-conditioned configuration inside the limits shrunk by ``margin`` that ``check`` passes."""
    span = model.q_upper - model.q_lower
    lo, hi = model.q_lower + margin * span, model.q_upper - margin * span
    rng = np.random.default_rng(seed)
    seeds = rng.uniform(lo, hi, size=(SEEDS, model.nv))
    values = np.array([score(model, frame, tool, q) for q in seeds])
    tried = SEEDS
    found: list[tuple[float, FloatArray]] = []
    for i in np.argsort(-values)[:REFINED]:
        res = minimize(
            lambda q: -score(model, frame, tool, np.clip(q, lo, hi)),
            seeds[i],
            method="Nelder-Mead",
            bounds=list(zip(lo, hi, strict=True)),
            options={"maxfev": 150 * model.nv, "xatol": 1e-4, "fatol": 1e-6},
        )
        tried += int(res.nfev)
        q = np.clip(np.asarray(res.x, dtype=float), lo, hi)
        found.append((score(model, frame, tool, q), q))
    found += [(float(values[i]), seeds[i]) for i in np.argsort(-values)]
    for _, q in sorted(found, key=lambda vq: -vq[0]):
        if check is None or check(q):
            return Home(q, sigma_min(model, frame, tool, q), task_penalty(model, frame, tool, q), tried)
    raise ConfigError(
        f"no home found: none of {len(found)} configurations inside the limits (margin {margin:g} "
        "of each range) is free of self-collision and above the base plane; give --home"
    )


class PoseCheck:
    """PyBullet's verdict on a pose: self-collision free and above the base plane (module text)."""

    def __init__(self, world: World, reference: FloatArray) -> None:
        self.world = world
        client, body = world.client, world.robot
        n = pb.getNumJoints(body, physicsClientId=client)
        parent = {i: int(pb.getJointInfo(body, i, physicsClientId=client)[16]) for i in range(n)}
        geometric = [i for i in range(-1, n) if pb.getCollisionShapeData(body, i, physicsClientId=client)]
        has = set(geometric)

        def up(i: int) -> int:  # the nearest ancestor with geometry (-2: none)
            i = parent.get(i, -2)
            while i not in has and i != -2 and i != -1:
                i = parent.get(i, -2)
            return i if i in has else -2

        adjacent = {(i, up(i)) for i in geometric} | {(up(i), i) for i in geometric}
        pairs = [
            (a, b) for k, a in enumerate(geometric) for b in geometric[k + 1 :] if (a, b) not in adjacent
        ]
        world.reset(reference)
        self.pairs = [(a, b) for a, b in pairs if self._distance(a, b) > 0.0]
        self.default_pairs = len(pairs) - len(self.pairs)  # touching at the reference: not checked
        moving = {world.link_index(name) for name in world.moving_links}
        self.moving = [i for i in geometric if i in moving]

    def _distance(self, a: int, b: int, reach: float = SELF_CLEARANCE) -> float:
        points = pb.getClosestPoints(
            self.world.robot,
            self.world.robot,
            reach,
            linkIndexA=a,
            linkIndexB=b,
            physicsClientId=self.world.client,
        )
        return min((p[8] for p in points), default=reach)

    def __call__(self, q: FloatArray) -> bool:
        """True if ``q`` is self-collision free (by SELF_CLEARANCE) with every moving link above FLOOR."""
        self.world.reset(q)
        client, body = self.world.client, self.world.robot
        for i in self.moving:
            if pb.getAABB(body, i, physicsClientId=client)[0][2] < FLOOR:
                return False
        return all(self._distance(a, b) >= SELF_CLEARANCE for a, b in self.pairs)
