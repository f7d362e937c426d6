"""phi*_link of a session: the home pose's link distances, or a demonstration's in time (Eq. 4, 7).

``demonstration`` (a parameter) names a .csv or .npy file of configurations
(:func:`load_demonstration`); :class:`~reldist_ros.core.retarget.Demonstration` turns them into
link distances, and :class:`LinkTargets` sets them in the space as time goes on, from the
input clock of the session's first state.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt

from reldist_ros.core.exceptions import InvalidInput, InvalidParameter
from reldist_ros.core.retarget import Demonstration
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.space import RelativeDistanceSpace

FloatArray = npt.NDArray[np.float64]


def load_demonstration(path: str, nv: int) -> tuple[FloatArray, FloatArray]:
    """(times (T,) [s], configurations (T, nv) [rad]) from a .csv or .npy file.

    Rows of nv values are configurations sampled 1 s apart... unless a row has nv + 1 values:
    then the first column is the time [s]. Raises InvalidParameter naming the problem.
    """
    p = Path(path)
    try:
        data = np.load(p) if p.suffix == ".npy" else np.loadtxt(p, delimiter=",", ndmin=2, comments="#")
    except (OSError, ValueError) as exc:
        raise InvalidParameter(f"demonstration={path!r}: cannot read it ({exc})") from None
    data = np.atleast_2d(np.asarray(data, dtype=float))
    if data.shape[1] == nv:
        times = np.arange(data.shape[0], dtype=float)
        qs = data
    elif data.shape[1] == nv + 1:
        times, qs = data[:, 0], data[:, 1:]
    else:
        raise InvalidParameter(
            f"demonstration={path!r}: rows must have {nv} joint positions (or a time and {nv}), "
            f"got {data.shape[1]}"
        )
    if data.shape[0] == 0 or not np.all(np.isfinite(data)):
        raise InvalidParameter(f"demonstration={path!r}: needs at least one row of finite numbers")
    return times, qs


class LinkTargets:
    """The link edges' targets of ``space``: the home pose's, or ``demonstration``'s file's in time.

    Raises InvalidParameter for a demonstration file it cannot use.
    """

    def __init__(self, space: RelativeDistanceSpace, model: RobotModel, demonstration: str) -> None:
        """Set phi*_link: the home pose's link distances, or the demonstration's at 0 s (Eq. 4, 7)."""
        self.space = space
        self.demonstration: Demonstration | None = None
        self._start_ns: int | None = None  # input clock at the first state (demonstration time)
        if not space.link_pairs:
            return
        if demonstration:
            times, qs = load_demonstration(demonstration, model.nv)
            try:
                self.demonstration = Demonstration.from_configurations(space, times, qs)
            except InvalidInput as exc:
                raise InvalidParameter(f"demonstration={demonstration!r}: {exc}") from None
            space.set_link_targets(self.demonstration.link_targets(0.0))
        else:
            space.set_link_targets(space.link_values(model.compute(model.home)))

    def start(self, now: int) -> None:
        """A state came at input clock ``now`` [ns]: the demonstration's time starts at the first."""
        if self._start_ns is None:
            self._start_ns = now

    def update(self, now: int) -> None:
        """The demonstration's link targets at input clock ``now`` [ns] (nothing without one)."""
        if self.demonstration is not None and self._start_ns is not None:
            self.space.set_link_targets(self.demonstration.link_targets((now - self._start_ns) * 1e-9))
