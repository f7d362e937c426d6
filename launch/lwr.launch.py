"""The reldist_ros cell for the KUKA LWR 4+ (the welding task): reldist.launch.py with robot:=lwr.

    ros2 launch reldist_ros lwr.launch.py
    ros2 launch reldist_ros lwr.launch.py scenario:=lwr_s4_unexpected record:=runs/lwr_s4_unexpected

Takes the other arguments of reldist.launch.py (ns, sim_time, scenario, record, params_file).
"""

from launch import LaunchDescription
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import PathJoinSubstitution
from launch_ros.substitutions import FindPackageShare


def generate_launch_description() -> LaunchDescription:
    """reldist.launch.py with robot:=lwr."""
    cell = PathJoinSubstitution([FindPackageShare("reldist_ros"), "launch", "reldist.launch.py"])
    return LaunchDescription(
        [
            IncludeLaunchDescription(
                PythonLaunchDescriptionSource(cell), launch_arguments={"robot": "lwr"}.items()
            )
        ]
    )
