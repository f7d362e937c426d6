"""Shipped input bags replayed into the running system, each made once per pytest session.

A replay of bags/<name> into sim + controller + record (bench.system.run_system, lock-step:
the recording is a function of the inputs, not of the machine's load) takes tens of seconds;
test/system/test_system.py and test/bench/test_report.py both need bags/lwr_s4_unexpected's,
so the first to ask makes it and the other reads the same recording. Nothing may write into
a recording it is given (write plots and copies elsewhere).
"""

from __future__ import annotations

from pathlib import Path

from reldist_ros.bench.system import Run, run_system
from reldist_ros.core.config import share_dir

_MADE: dict[str, Path] = {}


def outputs(run: Run) -> str:
    """Every process's exit code and the end of its output, for a failure message."""
    return "\n".join(f"--- {n} (exit {p.returncode}) ---\n{p.output()[-2000:]}" for n, p in run.procs.items())


def shipped_replay(name: str, robot: str, root: Path) -> Path:
    """The recording of bags/``name`` replayed with the default controller of ``robot``.

    Made under ``root`` by the first caller of the session; later callers get that one.
    """
    if name not in _MADE:
        bag = share_dir() / "bags" / name
        assert (bag / "metadata.yaml").is_file(), f"shipped bag {bag} is missing"
        out = root / name  # the report names its plots after the folder: lwr_s4_unexpected_*.png
        run = run_system(robot, out, replay=bag, timeout=300.0)
        assert run.ok, outputs(run)
        _MADE[name] = out
    return _MADE[name]
