"""A scenario (reldist_ros/scenarios.py) driven through a Session in the ideal loop (bench/loop.py).

q <- the command every 2 ms, as a perfect position-controlled robot would; the targets
every step, the obstacles every ``obstacle_every`` steps (a slower stream). Shared by the
tests that need the whole session (posture return, obstacle streams), not the ROS nodes.
"""

from __future__ import annotations

import numpy as np

from reldist_ros.analysis.motion import MotionMetrics, motion_metrics
from reldist_ros.bench.loop import IdealLoop
from reldist_ros.core.config import quaternion_matrix
from reldist_ros.core.obstacles import ObstacleUpdate
from reldist_ros.core.session import Session
from reldist_ros.scenarios import Scenario

DT_NS = 2_000_000


def drive(
    s: Session, sc: Scenario, seconds: float, obstacle_every: int = 1, stop_on_contact: bool = False
) -> dict[str, np.ndarray]:
    """Run ``sc`` for ``seconds``: configurations (K, nv), tip errors (K,) [m], obstacles present
    (K,), and the sphere model's clearance to the obstacles the session holds (K,) [m].

    ``stop_on_contact``: end the run at the first step whose clearance is below zero (a
    counterfactual is decided there; the steps after it cannot undo the contact).
    """
    known: set = set()
    scene = sc.scene(0.0)

    def inputs(k: int, _: float, t: int) -> None:
        nonlocal known, scene
        scene = sc.scene(t * 1e-9)
        for name, (p, quat) in scene.targets.items():
            s.set_target(name, np.array(p), quaternion_matrix(quat), t, t)
        if k % obstacle_every == 0:
            for key in known - set(scene.obstacles):
                s.space.remove_obstacle(key)
            known = set(scene.obstacles)
            items = scene.obstacles.items()
            ups = [ObstacleUpdate("upsert", o, np.array(c), float(r), 0.0) for o, (c, r) in items]
            if ups:
                s.apply_obstacles(ups, t, t)

    loop = IdealLoop(s, s.model, s.model.home.copy(), DT_NS * 1e-9)
    qs, tips, present, clearance = [], [], [], []
    for step in loop.run(range(round(seconds / (DT_NS * 1e-9))), inputs):
        cmd = step.command
        assert cmd is not None and np.all(np.isfinite(cmd.position))
        qs.append(loop.q.copy())
        values = s.status().values
        tips.append(values["goal_error_m"])
        clearance.append(values["clearance_m"])
        present.append(bool(scene.obstacles))
        if stop_on_contact and clearance[-1] < 0.0:
            break
    assert loop.refused == 0, f"{loop.refused} commands outside the limits"
    return {
        "q": np.array(qs),
        "tip": np.array(tips),
        "present": np.array(present),
        "clearance": np.array(clearance),
    }


def commanded_motion(run: dict[str, np.ndarray], a_max: np.ndarray, skip: int = 0) -> MotionMetrics:
    """analysis.motion's metrics of ``drive``'s commands from step ``skip`` on.

    q <- the command each step, so the commanded velocities are the differences of q.
    """
    dt = DT_NS * 1e-9
    v = np.diff(run["q"][skip:], axis=0) / dt
    return motion_metrics(np.arange(v.shape[0]) * dt, v, a_max)
