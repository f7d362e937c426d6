"""The joint and link tables of a robot's PyBullet body, read once when a world is built.

:meth:`JointTable.read` maps the controlled joints (in command order) to PyBullet joint
indices with their limits and servo forces, lists the other movable joints (held at their
locked value, else 0), names the links (PyBullet link i is the child link of joint i; the
base is -1) and finds the links that a controlled joint moves. No rclpy here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import pybullet as pb

from reldist_ros.core.exceptions import ConfigError, JointNotFound

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int_]

DEFAULT_FORCE = 500.0  # [N m] servo force limit of a joint whose URDF effort is 0


@dataclass(frozen=True)
class JointTable:
    """Joints and links of one PyBullet body (see :meth:`read`)."""

    base_link: str  # the URDF's root link (PyBullet link -1)
    link_names: tuple[str, ...]  # link i: the child link of joint i
    joint_names: tuple[str, ...]  # the controlled joints, command order
    joint_indices: IntArray  # (nv,) PyBullet joint index of each controlled joint
    q_lower: FloatArray  # (nv,) [rad]
    q_upper: FloatArray  # (nv,) [rad]
    v_max: FloatArray  # (nv,) [rad/s]
    forces: FloatArray  # (nv,) [N m] servo force limits
    locked_names: tuple[str, ...]  # every other movable joint, held still
    locked_indices: list[int]
    locked_values: list[float]  # [rad or m]
    locked_forces: list[float]  # [N m]
    joint_index: dict[str, int]  # every joint (controlled, locked, fixed) by name
    link_index: dict[str, int]  # every link by name, the base -1
    moving_links: tuple[str, ...]  # links that a controlled joint moves (the rest is fixed)
    movable_indices: list[int]  # every movable joint, URDF order
    parents: dict[int, int]  # link -> its parent link

    @classmethod
    def read(
        cls,
        client: Any,
        body: int,
        joints: Sequence[str],
        locked_joints: dict[str, float] | None,
    ) -> JointTable:
        """The table of ``body`` in ``client``; raises JointNotFound for a joint it does not move."""
        info = [client.getJointInfo(body, i) for i in range(client.getNumJoints(body))]
        base_link: str = client.getBodyInfo(body)[0].decode()
        link_names = tuple(row[12].decode() for row in info)
        by_name = {row[1].decode(): row for row in info}
        movable = [row[1].decode() for row in info if row[2] != pb.JOINT_FIXED]
        for name in joints:
            if name not in movable:
                raise JointNotFound(name, movable)
        locked = dict(locked_joints or {})
        for name in locked:
            if name not in movable:
                raise JointNotFound(name, movable)
        joint_names = tuple(joints)
        joint_indices = np.array([by_name[n][0] for n in joints], dtype=int)
        efforts = np.array([by_name[n][10] for n in joints], dtype=float)
        locked_names = tuple(n for n in movable if n not in joint_names)
        locked_efforts = [by_name[n][10] for n in locked_names]
        link_index = {name: i for i, name in enumerate(link_names)}
        link_index[base_link] = -1
        parents = {row[0]: row[16] for row in info}
        return cls(
            base_link=base_link,
            link_names=link_names,
            joint_names=joint_names,
            joint_indices=joint_indices,
            q_lower=np.array([by_name[n][8] for n in joints], dtype=float),
            q_upper=np.array([by_name[n][9] for n in joints], dtype=float),
            v_max=np.array([by_name[n][11] for n in joints], dtype=float),
            forces=np.where(efforts > 0, efforts, DEFAULT_FORCE),
            locked_names=locked_names,
            locked_indices=[by_name[n][0] for n in locked_names],
            locked_values=[float(locked.get(n, 0.0)) for n in locked_names],
            locked_forces=[f if f > 0 else DEFAULT_FORCE for f in locked_efforts],
            joint_index={row[1].decode(): row[0] for row in info},
            link_index=link_index,
            moving_links=_moving_links(link_names, parents, {int(i) for i in joint_indices}),
            movable_indices=[by_name[n][0] for n in movable],
            parents=parents,
        )

    def link(self, name: str) -> int:
        """PyBullet link index of URDF link ``name`` (-1 = the base); raises ConfigError."""
        try:
            return self.link_index[name]
        except KeyError:
            raise ConfigError(
                f"link {name!r} is not in the PyBullet body; links are {sorted(self.link_index)}"
            ) from None


def _moving_links(
    link_names: tuple[str, ...], parent: dict[int, int], controlled: set[int]
) -> tuple[str, ...]:
    """The links that a controlled joint moves: a controlled joint's child or below one."""

    def moves(i: int) -> bool:
        return i >= 0 and (i in controlled or moves(parent[i]))

    return tuple(n for i, n in enumerate(link_names) if moves(i))
