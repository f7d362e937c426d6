"""Which implementation of the hot path runs: the numpy reference or its numba twin.

``RELDIST_KERNELS=numpy`` (or ``numba``) in the environment picks one for the process;
unset, numba is used when it imports and numpy otherwise (with one warning). Every compiled
kernel has its numpy reference next to its caller, and the tests compare the two to
round-off (test/test_kernels.py).
"""

from __future__ import annotations

import os
import warnings

KERNEL_CHOICES = ("numpy", "numba")


def _pick() -> str:
    wanted = os.environ.get("RELDIST_KERNELS", "").strip().lower()
    if wanted and wanted not in KERNEL_CHOICES:
        raise ValueError(f"RELDIST_KERNELS={wanted!r} is not one of {list(KERNEL_CHOICES)}")
    if wanted == "numpy":
        return "numpy"
    try:
        import numba  # noqa: F401
    except ImportError as exc:  # pragma: no cover - numba is a pinned dependency
        warnings.warn(f"numba is not importable ({exc}): the numpy kernels run", RuntimeWarning, stacklevel=2)
        return "numpy"
    return "numba"


KERNELS = _pick()


def kernel_name() -> str:
    """The implementation in use: ``"numpy"`` or ``"numba"``."""
    return KERNELS
