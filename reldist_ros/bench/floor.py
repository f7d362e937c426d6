"""The floor of ``bench``: the minimal controller step a step's time is set beside (issue #11).

:class:`Floor` takes a controller's robot and space and does only what any step must: one
Pinocchio pass with the point Jacobians, the edge arrays and one damped solve. ``bench``
times it interleaved with the full step (:mod:`reldist_ros.bench.step_timing`) and prints the
ratio step / floor.
"""

from __future__ import annotations

from typing import cast

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from reldist_ros.core.controller import Controller
from reldist_ros.core.robot import _SKEW_MAP

FloatArray = npt.NDArray[np.float64]


class Floor:
    """The minimal step of issue #11 on a controller's robot and space, for the ratio.

    One Pinocchio pass with the point Jacobians (the same calls as RobotModel.compute), the
    edge arrays of the same space (link, goal and every obstacle pair: phi, phi* and their
    Jacobian rows) and one damped least-squares solve over the rows the controller's law puts
    in its cost (the obstacle rows only under ``avoidance: cost`` or ``obstacle_cost``).
    Honestly minimal: no input check, no limits, no trust region, no feedforward, no
    lookahead, no safety layer, no result objects.
    """

    def __init__(self, ctrl: Controller) -> None:
        """Take the arrays of ``ctrl``'s model and space (they stay fixed while timed)."""
        m, sp = ctrl.model, ctrl.space
        self.pin_model, self.data = m.model, m.model.createData()
        self.perm, self.identity = m._perm, m._identity
        self.parents, self.offsets_h, self.support = m._parents, m._offsets_h, m._support
        self.q_model = np.zeros(m.nv)
        self.link_a, self.link_b, self.link_w = sp.links.a, sp.links.b, sp.links.weight
        self.link_star = sp.link_targets
        g = sp.goals
        self.g_point, self.g_w, self.g_k, self.g_star = g.point, g.weight, g.k, g.desired
        self.g_att_rows, self.g_att_points = g.attached_rows, g.attached_points
        self.g_world = sp.world_goals.copy()
        oe = sp.obstacle_edges
        self.coll, self.coll_r, self.obs_k = oe.points, oe.radii[:, None], oe.k
        centres, radii, _, w_safe = sp.obstacles.arrays()
        self.centres, self.radii, self.w_safe = centres.copy(), radii.copy(), w_safe.copy()
        p = ctrl.params
        self.with_obstacles = p.avoidance == "cost" or (p.avoidance == "qp" and p.obstacle_cost)
        self.damping2 = p.damping**2
        self.diag = np.diag_indices(m.nv)

    def step(self, q: FloatArray) -> FloatArray:
        """The minimal step's dq at ``q`` (command order)."""
        if self.identity:
            pin.computeJointJacobians(self.pin_model, self.data, q)
            jac6 = self.data.J
        else:
            self.q_model[self.perm] = q
            pin.computeJointJacobians(self.pin_model, self.data, self.q_model)
            jac6 = self.data.J[:, self.perm]
        placements = np.array([x.homogeneous for x in self.data.oMi.tolist()])
        pos = (placements[self.parents] @ self.offsets_h)[:, :3, 0]  # (M, 3)
        jac = (jac6[:3] - (pos @ _SKEW_MAP).reshape(-1, 3, 3) @ jac6[3:]) * self.support  # (M, 3, nv)
        rows, errors = [], []
        if self.link_a.size:
            diff = pos[self.link_a] - pos[self.link_b]
            d = np.sqrt(np.einsum("ni,ni->n", diff, diff))
            coef = diff * (self.link_w / d)[:, None]
            rows.append(np.einsum("ni,nik->nk", coef, jac[self.link_a] - jac[self.link_b]))
            errors.append(self.link_star - self.link_w * d)
        if self.g_point.size:
            goal_pos = self.g_world
            jrel = jac[self.g_point]
            if self.g_att_rows.size:
                goal_pos = goal_pos.copy()
                goal_pos[self.g_att_rows] = pos[self.g_att_points]
                jrel[self.g_att_rows] -= jac[self.g_att_points]
            diff = pos[self.g_point] - goal_pos
            d = np.sqrt(np.einsum("ni,ni->n", diff, diff))
            e = np.exp(-self.g_k * d)
            rows.append(np.einsum("ni,nik->nk", diff * (self.g_w * self.g_k * e / d)[:, None], jrel))
            errors.append(self.g_star - self.g_w * (1.0 - e))
        if self.centres.shape[0] and self.coll.size:
            diff = pos[self.coll][:, None, :] - self.centres  # (Mc, E, 3)
            dc = np.sqrt(np.einsum("mei,mei->me", diff, diff))
            e = np.exp((dc - self.coll_r - self.radii) * -self.obs_k)
            obs_rows = ((diff * (e * self.w_safe * self.obs_k / dc)[:, :, None]) @ jac[self.coll]).reshape(
                -1, q.shape[0]
            )
            obs_err = (self.w_safe * e).reshape(-1)  # phi* - phi = w_safe e
            if self.with_obstacles:
                rows.append(obs_rows)
                errors.append(obs_err)
        jac_all = np.concatenate(rows)
        hess = jac_all.T @ jac_all
        hess[self.diag] += self.damping2
        return cast(FloatArray, np.linalg.solve(hess, jac_all.T @ np.concatenate(errors)))
