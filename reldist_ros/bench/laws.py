"""The control laws the benches compare.

``stop`` (baseline), ``qp`` (the safety layer); ``off`` is the counterfactual only. They are
the parameter overrides of :data:`reldist_ros.core.controller.LAWS`. Without that table (the
safety layer not merged) only ``cost`` (the robot file's controller) exists and ``off`` is
emulated by not giving the controller the obstacles.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.bench.errors import GeneratorError
from reldist_ros.bench.robot import Robot
from reldist_ros.core import controller
from reldist_ros.core.session import Session

FloatArray = npt.NDArray[np.float64]

LAW_ORDER = ("paper", "cost", "stop", "qp")


def laws_table() -> dict[str, dict[str, Any]] | None:
    """reldist_ros.core.controller.LAWS, or None if the safety layer is not there."""
    laws = getattr(controller, "LAWS", None)
    return dict(laws) if laws is not None else None


def available_laws() -> list[str]:
    """The comparable laws this build has (in LAW_ORDER)."""
    laws = laws_table()
    return [law for law in LAW_ORDER if (law in laws if laws is not None else law == "cost")]


def law_overrides(law: str) -> dict[str, Any]:
    """Controller parameter overrides of ``law`` (raises GeneratorError if unknown here)."""
    laws = laws_table()
    if laws is None:
        if law in ("cost", "off"):
            return {}
        raise GeneratorError(f"law {law!r} needs reldist_ros.core.controller.LAWS (the safety layer)")
    if law not in laws:
        raise GeneratorError(f"unknown law {law!r}; laws are {sorted(laws)}")
    return dict(laws[law])


def make_law_session(robot: Robot, law: str) -> tuple[Session, bool]:
    """(the session the controller node runs, whether it is told about the obstacles) for ``law``.

    The robot's parameter file and the law's overrides; no local-minimum recovery (the bench
    measures the reactive controller: trap_bench measures recoveries). The posture return is
    on, as in the node.
    """
    values = {**law_overrides(law), "recovery": "off"}
    emulated_off = law == "off" and laws_table() is None
    return Session(robot.spec, values, model=robot.model), not emulated_off
