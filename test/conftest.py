"""Session-wide test setup: DDS isolation, an rclpy Context fixture and a per-test timeout.

DDS isolation is set here, at import time, before any test creates a node or starts a
process: every node of this session (in-process or launched) shares one ROS_DOMAIN_ID and
discovers peers on localhost only, so parallel runs on one machine never see each other.
"""

from __future__ import annotations

import faulthandler
import importlib.util
import os
import signal
import sys
import zlib
from collections.abc import Generator, Iterator
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from rclpy.context import Context

REPO_ROOT = Path(__file__).resolve().parents[1]

# --- DDS isolation (before rclpy is imported anywhere) -----------------------------------
# Domains 1..101 (valid on Linux; 0 is everyone's default, so avoid it). Under pytest-xdist
# (scripts/test.sh runs WORKERS pytest processes) worker k of n takes the domains d with
# (d - 1) % n == k only: two workers never share one, and nor do their tests' `domain`s.
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0)
_WORKERS = max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
_SLOTS = 101 // _WORKERS  # domains per worker


def worker_domain(key: int) -> int:
    """A ROS_DOMAIN_ID (1..101) for ``key``, in this worker's own share of the domains."""
    return 1 + _WORKERS * (key % _SLOTS) + _WORKER


if not os.environ.get("ROS_DOMAIN_ID"):
    os.environ["ROS_DOMAIN_ID"] = str(worker_domain(os.getpid()))
elif _WORKERS > 1:  # the run's domain (scripts/test.sh), this worker's share of it
    os.environ["ROS_DOMAIN_ID"] = str(worker_domain(int(os.environ["ROS_DOMAIN_ID"])))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
# Launched executables print as they go, so .output() of test/procs.py sees it at once.
os.environ.setdefault("PYTHONUNBUFFERED", "1")

# --- import path --------------------------------------------------------------------------
# Normally reldist_ros comes from install/ (scripts/env.sh); fall back to the source tree.
if importlib.util.find_spec("reldist_ros") is None:
    sys.path.insert(0, str(REPO_ROOT))

# test/procs.py is imported by tests as `procs`.
_TEST_DIR = str(Path(__file__).resolve().parent)
if _TEST_DIR not in sys.path:
    sys.path.insert(0, _TEST_DIR)

# --- hypothesis ---------------------------------------------------------------------------
# Keep its example database out of the source tree (build/ is ignored by git), and do not
# fail a property test for being slow on a busy 2-core CI machine: the timeout below covers hangs.
try:
    from hypothesis import settings as _hypothesis_settings
    from hypothesis.database import DirectoryBasedExampleDatabase
except ImportError:  # hypothesis is a test dependency; tests that need it import it themselves
    pass
else:
    _hypothesis_settings.register_profile(
        "reldist_ros",
        database=DirectoryBasedExampleDatabase(str(REPO_ROOT / "build" / "hypothesis")),
        deadline=None,
        print_blob=True,
    )
    _hypothesis_settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "reldist_ros"))

DEFAULT_TIMEOUT_S = float(os.environ.get("RELDIST_TEST_TIMEOUT", "300"))  # [s] per test


def pytest_report_header(config: pytest.Config) -> list[str]:
    return [
        f"reldist_ros: ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} "
        f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']} "
        f"RMW_IMPLEMENTATION={os.environ['RMW_IMPLEMENTATION']} "
        f"timeout={DEFAULT_TIMEOUT_S:g}s"
    ]


# --- pytest-xdist: what runs together, and in which order ----------------------------------
# scripts/test.sh runs the tests not marked `realtime` in WORKERS processes with
# `--dist loadgroup --no-loadscope-reorder`: a test without an xdist_group of its own goes
# with the rest of its file (its module fixtures and caches are made once), and the groups are
# handed out in this order: the longest files first (pytest --durations: 30-430 s each), so
# that the workers end together.
LONGEST_FIRST = (
    "test/system/test_system.py",  # each scenario's recording is a group (about 20-40 s)
    "test/bench/test_report.py",
    "test/bench/test_person.py",
    "test/bench/test_generic_scenarios.py",
    "test/nodes/test_controller_node.py",
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))

    def rank(item: pytest.Item) -> int:
        path = item.nodeid.split("::")[0]
        return LONGEST_FIRST.index(path) if path in LONGEST_FIRST else len(LONGEST_FIRST)

    items.sort(key=rank)  # (stable: each file's own order kept)


@pytest.fixture
def ros_context() -> Iterator[Context]:
    """A fresh, initialised rclpy Context for one test; shut down afterwards.

    Create nodes with ``rclpy.create_node(name, context=ros_context)`` and executors with
    ``SingleThreadedExecutor(context=ros_context)``; destroy them before the test returns.
    """
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def domain(monkeypatch: pytest.MonkeyPatch, request: pytest.FixtureRequest) -> int:
    """A ROS_DOMAIN_ID of this test alone (1..101), localhost-only discovery."""
    domain_id = worker_domain(os.getpid() + zlib.crc32(request.node.nodeid.encode()))
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return domain_id


@pytest.fixture
def ctx(domain: int, ros_context: Context) -> Context:
    """A fresh rclpy Context initialised after this test's own ROS_DOMAIN_ID is set.

    ``domain`` comes first in the arguments, so pytest sets the environment before
    ``ros_context`` initialises rclpy.
    """
    return ros_context


class TestTimeoutError(Exception):
    """A test ran longer than its timeout."""


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Generator[None, object, object]:
    """Fail a test that runs past ``@pytest.mark.timeout(s)`` (default RELDIST_TEST_TIMEOUT).

    SIGALRM raises in the main thread; if the test is stuck in C code and never returns to
    Python, faulthandler dumps every thread's stack and ends the run 30 s later, so CI
    never hangs silently.
    """
    marker = item.get_closest_marker("timeout")
    timeout_s = float(marker.args[0]) if marker and marker.args else DEFAULT_TIMEOUT_S
    if timeout_s <= 0 or not hasattr(signal, "SIGALRM"):
        return (yield)

    def on_alarm(signum: int, frame: FrameType | None) -> None:
        raise TestTimeoutError(f"{item.nodeid} ran past its timeout of {timeout_s:g} s")

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, timeout_s)
    faulthandler.dump_traceback_later(timeout_s + 30.0, exit=True)
    try:
        return (yield)
    finally:
        faulthandler.cancel_dump_traceback_later()
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
