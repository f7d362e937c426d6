"""The console scripts of the nodes: SIGINT / SIGTERM handling first, then the node module.

Importing a node module takes 1-2 s (numpy, pinocchio, PyBullet, rclpy); a launch stopped in
that time must still exit with 0 and no traceback. So each script installs the stop handlers
of :mod:`reldist_ros.nodes.shutdown` before the import, and returns 0 at once if a stop was
requested while it imported.
"""

from __future__ import annotations

import importlib

from reldist_ros.nodes.shutdown import install

NODE_MODULES = {
    "sim": "reldist_ros.nodes.sim_node",
    "controller": "reldist_ros.nodes.controller_node",
    "scenario": "reldist_ros.nodes.scenario_node",
    "record": "reldist_ros.nodes.record_node",
    "replay": "reldist_ros.nodes.replay_node",
    "perception": "reldist_ros.nodes.perception_node",
    "camera": "reldist_ros.nodes.camera_node",
}


def run(name: str) -> int:
    """Exit code of node executable ``name`` (a key of :data:`NODE_MODULES`)."""
    stop = install()
    main = importlib.import_module(NODE_MODULES[name]).main
    if stop.requested:
        return 0
    return int(main())


def sim() -> int:
    """The ``sim`` executable."""
    return run("sim")


def controller() -> int:
    """The ``controller`` executable."""
    return run("controller")


def scenario() -> int:
    """The ``scenario`` executable."""
    return run("scenario")


def record() -> int:
    """The ``record`` executable."""
    return run("record")


def replay() -> int:
    """The ``replay`` executable."""
    return run("replay")


def perception() -> int:
    """The ``perception`` executable."""
    return run("perception")


def camera() -> int:
    """The ``camera`` executable."""
    return run("camera")
