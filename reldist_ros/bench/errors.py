"""The bench's errors."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from reldist_ros.core.exceptions import ReldistError

FloatArray = npt.NDArray[np.float64]


class GeneratorError(ReldistError):
    """A generated case is not what it must be (e.g. it does not penetrate with avoidance off)."""


class SystemRunError(GeneratorError):
    """A lock-step or real-time run could not be made as the case needs (not finished, begun late)."""
