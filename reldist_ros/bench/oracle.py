"""The escape oracle: is a case escapable by any command stream within the drive's limits?

**Unescapable cases** are those no controller within the joint limits (velocity, position,
and the robot file's acceleration and jerk limits) could survive; they are reported apart
(neither success nor failure). The test is an *oracle* run: the task is ignored and at every
control step (500 Hz) it commands the joint velocity that best keeps the arm's collision
spheres from the obstacles, a command stream under the same limits as the controller's: every
velocity lies in the box :func:`reldist_ros.core.limits.velocity_box` gives from the oracle's
own last command (velocity and acceleration; the stream starts at rest), with the robot's
v_max, a_max, j_max, so |dv| <= a_max DT per step. A candidate is a target velocity u inside
the velocity limits, scored by the smallest predicted sphere-model distance over the next
2 ms .. 0.5 s (ORACLE_HORIZONS), where each joint goes from the last command's velocity to u
at its acceleration limit and then holds it (robot points linearised by their Jacobians,
position limits clipped, obstacle centres at their exact future positions: perfect knowledge
of their motion, including obstacles that have not appeared yet; the jerk limit is left out
of the prediction, one period of ramp on the shipped robots); the command is the best u
clipped into the box joint by joint.
~60 candidates: zero (braking), the previous target, the last command's velocity (coasting),
for the nearest pairs the velocity-limit corner along each pair's distance gradient and that
gradient scaled to the limits, the same for the sum of the gradients of the nearest pairs and
for each gradient with its component against another near pair removed, seeded random
corners, then two rounds of moving each joint of the best candidate to its bound or zero. If
even the oracle collides (PyBullet clearance < 0), the case is *unescapable*. Limits of the
method: the oracle is greedy (a one-step choice scored over a short horizon of
acceleration-limited motions, not a plan), linearised, samples the targets rather than solving
the max-min problem exactly, and knows the arm only as its collision spheres (which enclose the
link geometry, so it errs on the safe side); it can therefore call a case unescapable that a
cleverer plan would escape. It always runs in the ideal loop, whatever the mode. When any law
keeps clearance > 0 on a case, the case is escapable by demonstration whatever the oracle did;
by default the oracle only runs on cases where some law collided (``--oracle always`` runs it
on every case).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.bench.clearance import sphere_distances
from reldist_ros.bench.robot import Robot
from reldist_ros.bench.schedule import DT, Case
from reldist_ros.core import limits

FloatArray = npt.NDArray[np.float64]

# [s] Under the acceleration limits a joint needs v_max / a_max = 0.1-0.15 s to reach full speed:
# up to 0.2 s only, the oracle collided on baxter_pinch_v1_s0 (-8.0 mm) where qp kept 16.7 mm;
# with 0.3 and 0.5 s it keeps 43.5 mm (no case of the default run did worse).
ORACLE_HORIZONS = (0.002, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5)


class Oracle:
    """The escape oracle of the module docstring: the joint motion that best keeps the spheres apart.

    Its commands are a drive's stream as the controller's are: each velocity lies in the box
    reachable from the last command's velocity and acceleration within one period
    (:func:`reldist_ros.core.limits.velocity_box`, the robot file's v_max, a_max, j_max).
    A candidate is a *target* velocity u (inside the velocity limits); it is scored by the
    motion that reaches it at the acceleration limit (:meth:`displacement`), and the command
    is the step towards the best u that the box allows, joint by joint.
    """

    def __init__(self, robot: Robot, case: Case, seed: int = 0, corners: int = 24) -> None:
        """An oracle for ``case`` (perfect knowledge of its obstacle paths), its stream at rest."""
        self.robot = robot
        self.case = case
        self.rng = np.random.default_rng(seed)
        self.corners = corners
        m = robot.model
        self.v_max, self.a_max, self.j_max = m.v_max, m.a_max, m.j_max  # (nv,) the drive's limits
        self.previous = np.zeros(m.nv)  # (nv,) [rad/s] the last step's target velocity
        self.command_velocity = np.zeros(m.nv)  # (nv,) [rad/s] the last command's
        self.command_acceleration = np.zeros(m.nv)  # (nv,) [rad/s^2] the last command's
        self.radii = m.radii[robot.collision]  # (M,)

    def box(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(lo, hi) (nv,) [rad/s]: the velocities the next command may take (limits.velocity_box)."""
        m = self.robot.model
        return limits.velocity_box(
            q, self.command_velocity, self.command_acceleration, DT, DT,
            m.q_lower, m.q_upper, self.v_max, self.a_max, self.j_max,
        )  # fmt: skip

    def displacement(self, u: FloatArray, h: float) -> FloatArray:
        """Joint displacements (C, nv) [rad] after ``h`` [s] towards target velocities ``u`` (C, nv).

        Each joint goes from the last command's velocity v to u at its acceleration limit A,
        then holds u: v t + sign(u - v) A t^2 / 2 + u (h - t), t = min(|u - v| / A, h). The
        jerk limit is left out of the prediction (at A / J = 1 period on the shipped robots it
        shifts a ramp by one period); the commands keep it.
        """
        v, a_max = self.command_velocity, self.a_max
        dv = u - v
        ramp = np.minimum(np.abs(dv) / a_max, h)
        return v * ramp + 0.5 * np.sign(dv) * a_max * ramp * ramp + u * (h - ramp)

    def _predicted(self, q: FloatArray, P: FloatArray, J: FloatArray, u: FloatArray, t: float) -> FloatArray:
        """Smallest predicted surface distance (C,) [m] over the horizons, per candidate u (C, nv)."""
        m = self.robot.model
        score = np.full(u.shape[0], np.inf)
        for h in ORACLE_HORIZONS:
            _, centres, radii, _ = self.case.obstacles_at(t + h)
            if not len(radii):
                continue
            step = np.clip(self.displacement(u, h), m.q_lower - q, m.q_upper - q)  # (C, nv) [rad]
            Ph = P[None] + np.einsum("min,cn->cmi", J, step)  # (C, M, 3)
            d = sphere_distances(Ph, self.radii, centres, radii)  # (C, M, E)
            score = np.minimum(score, d.reshape(d.shape[0], -1).min(axis=1))
        return score

    def _command(self, q: FloatArray, target: FloatArray) -> FloatArray:
        """The command towards ``target`` (nv,) inside the box, and the stream's state after it."""
        lo, hi = self.box(q)
        v = np.minimum(np.maximum(target, lo), hi)
        self.command_acceleration = (v - self.command_velocity) / DT
        self.command_velocity = v
        self.previous = target
        return v.copy()

    def choose(self, q: FloatArray, state: Any, t: float) -> FloatArray:
        """The joint velocity (nv,) [rad/s] for this step (inside the box of :meth:`box`)."""
        m = self.robot.model
        idx = self.robot.collision
        P, J = state.positions[idx], state.jacobians[idx]  # (M, 3), (M, 3, nv)
        lo, hi = -self.v_max, self.v_max  # the targets' box (the position limits: in the prediction)
        _, centres, radii, _ = self.case.obstacles_at(t)
        if not len(radii):
            upcoming = [self.case.obstacles_at(t + h) for h in ORACLE_HORIZONS]
            live = [u for u in upcoming if len(u[2])]
            if not live:
                return self._command(q, np.zeros(m.nv))  # nothing near: to rest
            _, centres, radii, _ = live[0]
        diff = P[:, None, :] - centres[None]  # (M, E, 3)
        dist = np.linalg.norm(diff, axis=2)
        d = dist - self.radii[:, None] - radii[None]
        n = diff / np.maximum(dist, 1e-9)[:, :, None]
        grad = np.einsum("mei,min->men", n, J).reshape(-1, m.nv)  # (M E, nv): d(distance)/d(dq dt)
        order = np.argsort(d.reshape(-1))[:8]
        cands = [np.zeros(m.nv), self.previous, self.command_velocity]

        def add(g: FloatArray) -> None:
            if not np.any(g):
                return
            cands.append(np.where(g > 0, hi, lo))
            scale = np.min(np.where(g != 0, np.where(g > 0, hi, -lo) / np.maximum(np.abs(g), 1e-12), np.inf))
            cands.append(g * scale)

        for r in order:
            add(grad[r])
        flat = d.reshape(-1)
        near = order[flat[order] <= flat[order[0]] + 0.03]
        add(grad[near].sum(axis=0))
        for a in order[:3]:
            for b in order[:3]:
                if a != b:
                    gb = grad[b]
                    dot = float(grad[a] @ gb)
                    if dot < 0 and gb @ gb > 0:
                        add(grad[a] - dot / float(gb @ gb) * gb)
        signs = self.rng.random((self.corners, m.nv)) < 0.5
        cands.extend(np.where(signs, hi, lo))
        C = np.clip(np.array(cands), lo, hi)
        score = self._predicted(q, P, J, C, t)
        best, best_score = C[int(np.argmax(score))], float(np.max(score))
        for _ in range(2):
            tries = []
            for i in range(m.nv):
                for value in (lo[i], 0.0, hi[i]):
                    if value != best[i]:
                        x = best.copy()
                        x[i] = value
                        tries.append(x)
            T = np.array(tries)
            s = self._predicted(q, P, J, T, t)
            k = int(np.argmax(s))
            if s[k] <= best_score:
                break
            best, best_score = T[k], float(s[k])
        return self._command(q, best)


@dataclass(frozen=True)
class OracleCommand:
    """The oracle's answer to a state (an :class:`reldist_ros.bench.loop.Answer`)."""

    position: FloatArray  # (nv,) [rad] q + dq DT, inside the position limits
    velocity: FloatArray  # (nv,) [rad/s]
    positions: FloatArray  # (M, 3) [m] the robot points at the state answered


class OracleCommander:
    """The oracle in a session's place in the ideal loop: each state answered by its choice."""

    def __init__(self, oracle: Oracle) -> None:
        """Answer with ``oracle`` (its stream at rest)."""
        self.oracle = oracle

    def on_state(
        self,
        q: FloatArray,
        stamp_ns: int,
        now_ns: int,
        answer: bool = True,
        velocity: FloatArray | None = None,
    ) -> OracleCommand:
        """The oracle's command for the state ``q`` of ``stamp_ns`` (k DT of the loop)."""
        m = self.oracle.robot.model
        state = m.compute(q)
        t = round(stamp_ns / (DT * 1e9)) * DT  # the loop's k DT, bit for bit
        dq = self.oracle.choose(q, state, t)
        return OracleCommand(np.clip(q + dq * DT, m.q_lower, m.q_upper), dq, state.positions)
