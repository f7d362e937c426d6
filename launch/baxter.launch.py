"""The reldist_ros cell for the Baxter (the bottle and cup task): reldist.launch.py with robot:=baxter.

    ros2 launch reldist_ros baxter.launch.py
    ros2 launch reldist_ros baxter.launch.py scenario:=baxter_s3_moving_cup record:=runs/baxter_s3_moving_cup

Takes the other arguments of reldist.launch.py (ns, sim_time, scenario, record, params_file).
"""

from launch import LaunchDescription
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import PathJoinSubstitution
from launch_ros.substitutions import FindPackageShare


def generate_launch_description() -> LaunchDescription:
    """reldist.launch.py with robot:=baxter."""
    cell = PathJoinSubstitution([FindPackageShare("reldist_ros"), "launch", "reldist.launch.py"])
    return LaunchDescription(
        [
            IncludeLaunchDescription(
                PythonLaunchDescriptionSource(cell), launch_arguments={"robot": "baxter"}.items()
            )
        ]
    )
