"""The tests' process helpers: the package's own launcher (reldist_ros.tools.launch)."""

from reldist_ros.tools.launch import Launched, NotBuiltError, exe_path, launched, param_value, ros_command

__all__ = ["Launched", "NotBuiltError", "exe_path", "launched", "param_value", "ros_command"]
