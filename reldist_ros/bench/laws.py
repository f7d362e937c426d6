"""The control laws the benches compare: the parameter overrides of core.controller.LAWS.

``paper`` (paper-literal), ``cost`` (the robot file's controller), ``stop`` (baseline), ``qp``
(the safety layer); ``off`` (avoidance ``none``) is the counterfactual.
"""

from __future__ import annotations

from typing import Any

from reldist_ros.bench.errors import GeneratorError
from reldist_ros.bench.robot import Robot
from reldist_ros.core.controller import LAWS
from reldist_ros.core.session import Session

LAW_ORDER = ("paper", "cost", "stop", "qp")


def available_laws() -> list[str]:
    """The comparable laws (in LAW_ORDER)."""
    return [law for law in LAW_ORDER if law in LAWS]


def law_overrides(law: str) -> dict[str, Any]:
    """Controller parameter overrides of ``law`` (raises GeneratorError if unknown)."""
    if law not in LAWS:
        raise GeneratorError(f"unknown law {law!r}; laws are {sorted(LAWS)}")
    return dict(LAWS[law])


def make_law_session(robot: Robot, law: str) -> Session:
    """The session the controller node runs, with ``law``.

    The robot's parameter file and the law's overrides; no local-minimum recovery (the bench
    measures the reactive controller: trap_bench measures recoveries). The posture return is
    on, as in the node.
    """
    return Session(robot.spec, {**law_overrides(law), "recovery": "off"}, model=robot.model)
