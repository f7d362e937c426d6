"""``-p name:=value`` as the launcher writes it reads back in rcl as the Python value given.

rcl reads a ``-p`` value as YAML: a bare ``off``, ``yes`` or ``1.5`` would be a bool or a number,
so a string parameter set to one of them must be quoted (``avoidance:=off`` was read as False).
"""

from __future__ import annotations

from typing import Any

import pytest

from reldist_ros.bench.processes import param_value

VALUES: list[Any] = [
    "off",
    "On",
    "yes",
    "n",
    "null",
    "~",
    "qp",
    "1.5",
    ".5",
    "-3",
    "1e3",
    ".inf",
    "",
    "it's",
    "package://reldist_ros/urdf/lwr.urdf",
    "/tmp/a bag",
    "a: b",
    "#x",
    ["joint_states", "off", "1"],
    True,
    False,
    3,
    0.25,
]


@pytest.mark.parametrize("value", VALUES, ids=[repr(v) for v in VALUES])
def test_a_parameter_reads_back_as_given(value: Any) -> None:
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(args=["--ros-args", "-p", f"x:={param_value(value)}"], context=context)
    try:
        node = rclpy.create_node("param_value_test", context=context)
        try:
            got = node.declare_parameter("x", value).value
            assert got == value and type(got) is type(value)
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
