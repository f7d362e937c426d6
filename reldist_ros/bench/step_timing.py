"""Timing controller steps for ``bench``: a timed case and interleaved rounds over cases.

A :class:`Case` steps a controller (or its :class:`~reldist_ros.bench.floor.Floor`) and keeps
the time of every step; :func:`run_interleaved` takes turns over the cases, so that a burst of
load on the machine spreads over all of them. Rates are 1 / median step time on one thread.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from reldist_ros.bench.floor import Floor
from reldist_ros.core.controller import Controller, StepResult

FloatArray = npt.NDArray[np.float64]

DT = 0.002  # [s]


@dataclass
class Case:
    """One timed set-up: a controller (or its floor) stepping from ``q``."""

    name: str
    ctrl: Controller
    floor: bool
    hold: bool  # step at the same q every time (else from the last command)
    q: FloatArray
    times: list[float] = field(default_factory=list)
    last: StepResult | None = None

    def run(self, seconds: float) -> None:
        """Step for ``seconds`` (at least 5 steps), appending the time of each."""
        deadline = time.perf_counter() + seconds
        times, q, n = self.times, self.q, 0
        if self.floor:
            floor = Floor(self.ctrl)
            while time.perf_counter() < deadline or n < 5:
                t0 = time.perf_counter()
                floor.step(q)
                times.append(time.perf_counter() - t0)
                n += 1
            return
        ctrl, r = self.ctrl, None
        while time.perf_counter() < deadline or n < 5:
            t0 = time.perf_counter()
            r = ctrl.step(q, DT)
            times.append(time.perf_counter() - t0)
            if not self.hold:
                q = r.q_cmd
            n += 1
        self.q, self.last = q, r

    @property
    def median(self) -> float:
        """Median step time [s]."""
        return float(np.median(self.times))


def run_interleaved(cases: list[Case], seconds: float, rounds: int = 10) -> None:
    """``rounds`` rounds over every case, so that a burst of load spreads over all of them."""
    for r in range(rounds):
        for case in cases[r % len(cases) :] + cases[: r % len(cases)]:
            case.run(seconds / rounds)
