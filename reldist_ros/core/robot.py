"""Robot model on Pinocchio: virtual points and their position Jacobians in one pass.

:class:`RobotModel` owns the forward kinematics. ``compute(q)`` runs
``pinocchio.computeJointJacobians`` once (it includes the forward kinematics) and returns a
read-only :class:`PointState` holding, for all M virtual points at once,

* ``positions`` (M, 3) [m], world frame, and
* ``jacobians`` (M, 3, nv), the position Jacobians J^eff of Eq. (8), world frame.

Point Jacobians are assembled from Pinocchio's world-frame joint Jacobian ``data.J`` (6, nv):
the linear velocity of a world point p moved by dof k is ``v_k + omega_k x p`` (``data.J``
holds the spatial velocity at the world origin), masked to the dofs that support the point's
parent joint. Every edge reads this state; no edge recomputes kinematics.

With the numba kernels (reldist_ros/core/kernels.py) the same state comes from
``kernels.chain_state``: the reduced model's chain of revolute and prismatic joints (its
placements and axes taken from Pinocchio at start-up) in one compiled pass, which saves
reading Pinocchio's placements joint by joint; the tests compare it to this pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from reldist_ros.core import kernels
from reldist_ros.core.config import RobotSpec
from reldist_ros.core.exceptions import ConfigError, FrameNotFound, JointNotFound
from reldist_ros.core.limits import limit_arrays

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
# (joint parents, kinds, dofs, axes, placement rotations, translations, joint of each dof)
Chain = tuple[IntArray, IntArray, IntArray, FloatArray, FloatArray, FloatArray, IntArray]

# (3, 9): p @ _SKEW_MAP reshaped to (3, 3) is the cross-product matrix [p]x.
_SKEW_MAP = np.zeros((3, 9))
_SKEW_MAP[2, 1], _SKEW_MAP[1, 2] = -1.0, 1.0  # row 0: (0, -z, y)
_SKEW_MAP[2, 3], _SKEW_MAP[0, 5] = 1.0, -1.0  # row 1: (z, 0, -x)
_SKEW_MAP[1, 6], _SKEW_MAP[0, 7] = -1.0, 1.0  # row 2: (-y, x, 0)


@kernels.quick_init
@dataclass(frozen=True)
class PointState:
    """Positions and Jacobians of all virtual points at one configuration (read-only)."""

    q: FloatArray  # (nv,) [rad]
    positions: FloatArray  # (M, 3) [m], world frame
    jacobians: FloatArray  # (M, 3, nv), world frame


class RobotModel:
    """A URDF reduced to the controlled joints, with virtual points attached to frames."""

    def __init__(self, spec: RobotSpec) -> None:
        """Build the reduced Pinocchio model of ``spec`` and attach its virtual points."""
        self.spec = spec
        names, model = _reduced_model(spec)
        self.urdf_joint_names: tuple[str, ...] = tuple(names)  # every joint of the URDF
        self.model = model
        self.data = model.createData()
        self.nv = model.nv

        # Controlled joints in the model's own order; commands use spec.joints order.
        self._perm = _command_order(model, spec)
        self.joint_names: tuple[str, ...] = spec.joints
        self.q_lower, self.q_upper, self.v_max, self.a_max, self.j_max = _joint_limits(
            model, self._perm, spec
        )
        self.home = np.asarray(spec.home, dtype=float)
        _check_home(model, spec, self.home, self.q_lower, self.q_upper)

        points = _Points.attach(model, spec, self._perm)
        self.point_names: tuple[str, ...] = points.names
        self.radii = points.radii  # (M,) [m]
        self._parents = points.parents  # (M,)
        self._offsets_h = points.offsets_h  # (M, 4, 1) homogeneous offsets in joint frames
        self._support = points.support[:, None, :]  # (M, 1, nv)
        self._support_2d = points.support  # (M, nv), the kernel's
        self._offsets = np.ascontiguousarray(self._offsets_h[:, :3, 0])  # (M, 3), the kernel's
        self._q_model = np.zeros(self.nv)
        self._identity = bool(np.all(self._perm == np.arange(self.nv)))
        self._chain = self._chain_arrays()

    @property
    def num_points(self) -> int:
        """M, the number of virtual points."""
        return len(self.point_names)

    def point_index(self, name: str) -> int:
        """Index of a virtual point by name."""
        return self.spec.point_index(name)

    def compute(self, q: npt.ArrayLike) -> PointState:
        """Positions (M, 3) and Jacobians (M, 3, nv) of all points at ``q`` (command order)."""
        q = np.array(q, dtype=float)  # a copy: the state keeps its own q
        if q.shape != (self.nv,):
            raise ValueError(f"q must have shape ({self.nv},), got {q.shape}")
        if kernels.ACTIVE.numba:
            return self._compute_compiled(q)
        if self._identity:
            pin.computeJointJacobians(self.model, self.data, q)
            jac6 = self.data.J  # (6, nv)
        else:
            qm = self._q_model
            qm[self._perm] = q
            pin.computeJointJacobians(self.model, self.data, qm)
            jac6 = self.data.J[:, self._perm]  # (6, nv), command order
        placements = np.array([x.homogeneous for x in self.data.oMi.tolist()])  # (njoints, 4, 4)
        positions = (placements[self._parents] @ self._offsets_h)[:, :3, 0]  # (M, 3)
        skew = (positions @ _SKEW_MAP).reshape(-1, 3, 3)  # (M, 3, 3) [p]x
        # v_p = v + omega x p = v - [p]x omega
        jacobians = (jac6[:3] - skew @ jac6[3:]) * self._support  # (M, 3, nv)
        positions.flags.writeable = False
        jacobians.flags.writeable = False
        return PointState(q=q, positions=positions, jacobians=jacobians)

    def _chain_arrays(self) -> Chain | None:
        """The chain as arrays for kernels.chain_state; None if a joint is of another type.

        Revolute (RX, RY, RZ, RevoluteUnaligned) and prismatic (PX, PY, PZ,
        PrismaticUnaligned) joints, one dof each; the axes are read off Pinocchio's own
        joint Jacobian at the neutral configuration (world axis = placement rotation @ axis).
        """
        model = self.model
        nj = model.njoints
        kind = np.zeros(nj, dtype=np.intp)
        dof = np.zeros(nj, dtype=np.intp)
        axis = np.zeros((nj, 3))
        rot = np.zeros((nj, 3, 3))
        pos = np.zeros((nj, 3))
        joint_of_dof = np.zeros(self.nv, dtype=np.intp)
        data = model.createData()
        pin.computeJointJacobians(model, data, pin.neutral(model))
        for i in range(1, nj):
            joint = model.joints[i]
            name = joint.shortname()
            if joint.nv != 1:
                return None
            if name in ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"):
                kind[i] = 1
                world = data.J[3:, joint.idx_v]
            elif name in ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"):
                kind[i] = 2
                world = data.J[:3, joint.idx_v]
            else:
                return None
            axis[i] = data.oMi[i].rotation.T @ world
            dof[i] = joint.idx_q
            joint_of_dof[joint.idx_v] = i
            rot[i] = model.jointPlacements[i].rotation
            pos[i] = model.jointPlacements[i].translation
        parents = np.array(model.parents, dtype=np.intp)
        return (parents, kind, dof, axis, rot, pos, joint_of_dof)

    def _compute_compiled(self, q: FloatArray) -> PointState:
        """compute() by kernels.chain_state: the chain's kinematics and the point Jacobians."""
        chain = self._chain
        if chain is not None:
            qm = q if self._identity else self._q_model
            if not self._identity:
                qm[self._perm] = q
            positions, jacobians = kernels.chain_state(
                qm, *chain, self._perm, self._parents, self._offsets, self._support_2d
            )
            positions.flags.writeable = False
            jacobians.flags.writeable = False
            return PointState(q=q, positions=positions, jacobians=jacobians)
        if self._identity:
            pin.computeJointJacobians(self.model, self.data, q)
        else:
            self._q_model[self._perm] = q
            pin.computeJointJacobians(self.model, self.data, self._q_model)
        placements = np.array([x.homogeneous for x in self.data.oMi.tolist()])  # (njoints, 4, 4)
        positions, jacobians = kernels.point_state(
            placements, self.data.J, self._perm, self._parents, self._offsets, self._support_2d
        )
        positions.flags.writeable = False
        jacobians.flags.writeable = False
        return PointState(q=q, positions=positions, jacobians=jacobians)

    def frame_placement(self, q: npt.ArrayLike, frame: str) -> FloatArray:
        """Homogeneous (4, 4) world placement of ``frame`` at ``q`` (not for the hot path)."""
        if not self.model.existFrame(frame):
            raise FrameNotFound(frame, [f.name for f in self.model.frames])
        qm = np.zeros(self.nv)
        qm[self._perm] = np.asarray(q, dtype=float)
        pin.framesForwardKinematics(self.model, self.data, qm)
        return np.array(self.data.oMf[self.model.getFrameId(frame)].homogeneous)

    def clamp(self, q: npt.ArrayLike) -> FloatArray:
        """``q`` clipped into the joint position limits."""
        return np.clip(np.asarray(q, dtype=float), self.q_lower, self.q_upper)

    def random_configuration(self, rng: np.random.Generator, margin: float = 0.0) -> FloatArray:
        """A uniform random configuration inside the limits shrunk by ``margin`` [rad]."""
        return rng.uniform(self.q_lower + margin, self.q_upper - margin)


def _where(spec: RobotSpec) -> str:
    """The robot file's name in an error ("<file> robot"), or the robot's name."""
    return f"{spec.source} robot" if spec.source is not None else f"{spec.name} robot"


def _reduced_model(spec: RobotSpec) -> tuple[list[str], pin.Model]:
    """(every joint name of the URDF, the Pinocchio model reduced to ``spec.joints``).

    The locked joints are held at their values, every other joint at the neutral one; raises
    JointNotFound / ConfigError for joints that the URDF does not have or cannot reduce, naming
    the robot file's field.
    """
    where = _where(spec)
    try:
        full = pin.buildModelFromUrdf(str(spec.urdf))
    except (RuntimeError, ValueError, OSError) as exc:
        raise ConfigError(f"{where}.urdf: Pinocchio cannot read {spec.urdf}: {exc}") from None
    names = [full.names[i] for i in range(1, full.njoints)]
    for i, j in enumerate(spec.joints):
        if j not in names:
            raise JointNotFound(j, names, f"{where}.joints[{i}] (URDF {spec.urdf})")
    for j in spec.locked_joints:
        if j not in names:
            raise JointNotFound(j, names, f"{where}.locked_joints.{j} (URDF {spec.urdf})")
        if j in spec.joints:
            raise ConfigError(
                f"{where}.locked_joints.{j}: joint {j!r} is both controlled (joints) and locked"
            )
    q_ref = pin.neutral(full)
    for j, value in spec.locked_joints.items():
        jid = full.getJointId(j)
        if full.joints[jid].nq != 1:
            raise ConfigError(
                f"{where}.locked_joints.{j}: a locked joint must have one dof; {j!r} is a "
                f"{full.joints[jid].shortname()} ({full.joints[jid].nq} coordinates)"
            )
        q_ref[full.joints[jid].idx_q] = value
    lock_ids = [full.getJointId(n) for n in names if n not in spec.joints]
    model = pin.buildReducedModel(full, lock_ids, q_ref) if lock_ids else full
    if model.nq != model.nv:
        other = [
            f"{model.names[i]} ({model.joints[i].shortname()})"
            for i in range(1, model.njoints)
            if model.joints[i].nq != model.joints[i].nv
        ]
        raise ConfigError(
            f"{where}.joints: only revolute/prismatic joints with limits are supported; {other} are not "
            "(a URDF 'continuous' joint: give it limits, type 'revolute')"
        )
    return names, model


def _unit(model: pin.Model, joint: str) -> str:
    """The position unit of a joint: m for a prismatic one (JointModelPX, ...), else rad."""
    return "m" if model.joints[model.getJointId(joint)].shortname().startswith("JointModelP") else "rad"


def _check_home(
    model: pin.Model, spec: RobotSpec, home: FloatArray, q_lower: FloatArray, q_upper: FloatArray
) -> None:
    """ConfigError naming each joint whose home value is outside its position limits."""
    outside = [
        f"home[{i}] {joint} = {home[i]:.6g} {_unit(model, joint)} is outside its limits "
        f"[{q_lower[i]:.6g}, {q_upper[i]:.6g}]"
        for i, joint in enumerate(spec.joints)
        if not q_lower[i] <= home[i] <= q_upper[i]
    ]
    if outside:
        raise ConfigError(
            f"{_where(spec)}.home is outside the joint limits (the URDF's): " + "; ".join(outside)
        )


def _command_order(model: pin.Model, spec: RobotSpec) -> IntArray:
    """The permutation (nv,) from command order to the model's: perm[i] = the index of ``spec.joints[i]``."""
    model_joint_names = [model.names[i] for i in range(1, model.njoints)]
    if sorted(model_joint_names) != sorted(spec.joints):
        raise ConfigError(
            f"{_where(spec)}.joints: the reduced model's joints {model_joint_names} "
            f"are not {list(spec.joints)}"
        )
    return np.array([model.joints[model.getJointId(j)].idx_q for j in spec.joints])


def _joint_limits(
    model: pin.Model, perm: IntArray, spec: RobotSpec
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """(q_lower, q_upper [rad], v_max [rad/s], a_max [rad/s^2], j_max [rad/s^3]), command order.

    Positions and velocities from the URDF; acceleration and jerk limits from the robot file
    (core/limits.py), where a declared max_velocity lowers the URDF's.
    """
    q_lower = model.lowerPositionLimit[perm].copy()  # (nv,) [rad]
    q_upper = model.upperPositionLimit[perm].copy()  # (nv,) [rad]
    v_max = model.velocityLimit[perm].copy()  # (nv,) [rad/s]
    where = _where(spec)
    unbounded = [
        f"{j} [{q_lower[i]:.6g}, {q_upper[i]:.6g}]"
        for i, j in enumerate(spec.joints)
        if not (np.isfinite(q_lower[i]) and np.isfinite(q_upper[i]) and q_lower[i] < q_upper[i])
    ]
    if unbounded:
        raise ConfigError(
            f"{where}.joints: every controlled joint needs finite position limits lower < upper in the "
            f"URDF ({spec.urdf}); these have not: {unbounded}"
        )
    slow = [
        f"{j} ({v_max[i]:.6g})"
        for i, j in enumerate(spec.joints)
        if not (np.isfinite(v_max[i]) and v_max[i] > 0)
    ]
    if slow:
        raise ConfigError(
            f"{where}.joints: every controlled joint needs a velocity limit > 0 in the URDF "
            f"({spec.urdf}: <limit velocity=...>); these have not: {slow}"
        )
    v_max, a_max, j_max = limit_arrays(spec.joint_limits, spec.joints, v_max, f"{where}.joint_limits")
    return q_lower, q_upper, v_max, a_max, j_max


@dataclass(frozen=True)
class _Points:
    """The robot file's virtual points on the reduced model (see :meth:`attach`)."""

    names: tuple[str, ...]
    radii: FloatArray  # (M,) [m]
    parents: IntArray  # (M,) the parent joint of each point
    offsets_h: FloatArray  # (M, 4, 1) homogeneous offsets in the parent joint frames
    support: FloatArray  # (M, nv): support[m, k] = 1 if dof k (command order) moves point m

    @classmethod
    def attach(cls, model: pin.Model, spec: RobotSpec, perm: IntArray) -> _Points:
        """Each point of ``spec`` on its frame's parent joint; raises FrameNotFound (point, frame, links)."""
        parents, offsets = [], []
        for i, p in enumerate(spec.points):
            if not model.existFrame(p.frame, pin.FrameType.BODY):
                links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
                raise FrameNotFound(p.frame, links, p.name, f"{_where(spec)}.points[{i}].frame")
            frame = model.frames[model.getFrameId(p.frame, pin.FrameType.BODY)]
            parent = frame.parentJoint
            # Offset of the point in its parent joint frame.
            offsets.append(frame.placement.act(np.asarray(p.offset, dtype=float)))
            parents.append(parent)
        m = len(parents)
        offsets_h = np.ones((m, 4, 1))  # (M, 4, 1) homogeneous offsets in joint frames
        if m:
            offsets_h[:, :3, 0] = np.array(offsets)
        # support[m, k] = 1 if dof k (command order) moves point m.
        support = np.zeros((m, model.nv))
        inv = np.argsort(perm)  # model dof -> command index
        for i, parent in enumerate(parents):
            for jid in model.supports[parent]:
                if jid == 0:
                    continue
                support[i, inv[model.joints[jid].idx_v]] = 1.0
        return cls(
            tuple(p.name for p in spec.points),
            np.array([p.radius for p in spec.points], dtype=float),
            np.array(parents, dtype=int),
            offsets_h,
            support,
        )
