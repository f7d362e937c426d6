"""The tests' process helpers: the package's own launcher (reldist_ros.bench.processes), plus
a fallback to ``python -m`` for a package that is not built yet."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from reldist_ros.bench.processes import Launched, NotBuiltError, exe_path, launched, param_value, ros_command

__all__ = [
    "Launched",
    "NotBuiltError",
    "exe_path",
    "launched",
    "node_command",
    "param_value",
    "ros_command",
    "running",
]


def node_command(name: str, *ros_args: str, params: dict[str, Any]) -> tuple[list[str], dict[str, str]]:
    """argv and extra env of executable ``name``: installed if built, else ``python -m``."""
    try:
        return ros_command(name, *ros_args, params=params), {}
    except (NotBuiltError, OSError):  # OSError: AMENT_PREFIX_PATH not set at all
        import reldist_ros

        command = [sys.executable, "-m", f"reldist_ros.nodes.{name}_node", "--ros-args", *ros_args]
        for key, value in params.items():
            command += ["-p", f"{key}:={param_value(value)}"]
        return command, {"PYTHONPATH": str(Path(reldist_ros.__file__).resolve().parents[1])}


@contextlib.contextmanager
def running(name: str, *ros_args: str, params: dict[str, Any]) -> Iterator[Launched]:
    """Executable ``name`` for the ``with`` block (SIGINT, then SIGKILL, at its end)."""
    command, env = node_command(name, *ros_args, params=params)
    process = Launched(command, env=env)
    try:
        yield process
    finally:
        process.stop(timeout=10.0)
        process.close()
