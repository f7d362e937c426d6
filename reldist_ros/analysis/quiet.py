"""Silencing what C code prints on standard output (file descriptor 1).

PyBullet's C code prints there (``argv[0]=`` on connect, URDF warnings on load), past
``sys.stdout``: :func:`quiet_stdout` points the descriptor itself at the null device for the
duration. The report's snapshot, the benchmarks and the tests wrap their PyBullet worlds in it.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence file descriptor 1 for the duration (C-level prints included).

    PyBullet's C code prints there (``argv[0]=`` on connect, URDF warnings on load); safety_bench
    uses this too, whose ``--json`` output they would spoil.
    """
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)
