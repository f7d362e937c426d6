"""The reldist_ros cell: sim + controller, optionally a scenario and a recorder.

    ros2 launch reldist_ros reldist.launch.py robot:=lwr scenario:=lwr_s4_unexpected
    ros2 launch reldist_ros reldist.launch.py robot:=baxter sim_time:=false ns:=cell1
    ros2 launch reldist_ros reldist.launch.py scenario:=lwr_s2_moving record:=runs/s2
    ros2 launch reldist_ros reldist.launch.py camera:=true scenario:=lwr_s2_moving

    ros2 launch reldist_ros reldist.launch.py robot:=/home/me/arm.yaml scene:=lwr_table

Arguments:
    robot: a shipped robot's name (lwr, baxter, iiwa, ...), or a robot file by path or
        package:// URI; the nodes take the robot's own parameter values as their defaults
        (share/reldist_ros/config/<robot>.yaml, or <stem>.params.yaml beside a robot file).
    params_file: a ROS parameter file for sim and controller over those defaults (default:
        none).
    scene: a static scene (config/scenes/<name>.yaml, or a path) for sim and controller
        (default: none).
    ns: namespace of the whole cell (default: none).
    sim_time: true (default): the sim runs lock-step and publishes /clock, every node uses
        sim time; false: real time.
    scenario: a scenario of reldist_ros.scenarios to play on the robot (default: none): one of
        the robot's paper scenarios (lwr_s4_unexpected, ...) or <robot>_reach, <robot>_push,
        <robot>_unexpected; one that does not fit the robot is refused.
    record: bag folder to record the run into (default: none; it must not exist).
    camera: true: a simulated depth camera and the perception node (its spheres go to
        obstacle_cloud; default false).
    camera_pose: x y z qx qy qz qw of the camera's optical frame in the world, given to both
        (default: 1.6 m in front of the robot, looking at its workspace).
    camera_only: with camera:=true, true: the controller sees obstacles only through the camera
        (its ``obstacles`` markers are remapped away; the sim and the camera still get them).
        With camera:=true the sim never takes obstacle_cloud (the camera's spheres): its
        clearance stays the one to the real obstacles.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.launch_context import LaunchContext
from launch.substitutions import LaunchConfiguration, NotEqualsSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description() -> LaunchDescription:
    """The cell's arguments and nodes (see the module docstring)."""
    robot = LaunchConfiguration("robot")
    ns = LaunchConfiguration("ns")
    scenario = LaunchConfiguration("scenario")
    record = LaunchConfiguration("record")
    sim_time = ParameterValue(LaunchConfiguration("sim_time"), value_type=bool)
    camera = IfCondition(LaunchConfiguration("camera"))
    camera_pose = LaunchConfiguration("camera_pose")  # a YAML list, as -p camera_pose:="[...]"
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "robot",
                default_value="lwr",
                description="robot: a shipped robot's name, or a robot file by path or package:// URI",
            ),
            DeclareLaunchArgument(
                "params_file",
                default_value="",
                description="ROS parameter file of sim and controller over the robot's own (empty: none)",
            ),
            DeclareLaunchArgument(
                "scene", default_value="", description="static scene of sim and controller (empty: none)"
            ),
            DeclareLaunchArgument("ns", default_value="", description="namespace of the whole cell"),
            DeclareLaunchArgument(
                "sim_time",
                default_value="true",
                choices=["true", "false"],
                description="true: lock-step sim publishing /clock, every node on sim time; false: real time",
            ),
            DeclareLaunchArgument(
                "scenario",
                default_value="",
                description="scenario to play on the robot (empty: none): its paper ones or <robot>_reach, "
                "<robot>_push, <robot>_unexpected",
            ),
            DeclareLaunchArgument(
                "record", default_value="", description="bag folder to record into (empty: none)"
            ),
            DeclareLaunchArgument(
                "camera",
                default_value="false",
                choices=["true", "false"],
                description="true: a simulated depth camera and the perception node",
            ),
            DeclareLaunchArgument(
                "camera_only",
                default_value="false",
                choices=["true", "false"],
                description="with camera:=true: the controller sees obstacles only through the camera",
            ),
            DeclareLaunchArgument(
                "camera_pose",
                default_value="[1.6, 0.9, 1.0, -0.382, -0.729, 0.5031, 0.2636]",
                description="x y z qx qy qz qw of the camera's optical frame in the world (both nodes)",
            ),
            OpaqueFunction(function=_robot_nodes),
            Node(
                package="reldist_ros",
                executable="scenario",
                name="reldist_scenario",
                namespace=ns,
                output="screen",
                parameters=[{"scenario": scenario, "robot": robot, "use_sim_time": sim_time}],
                condition=IfCondition(NotEqualsSubstitution(scenario, "")),
            ),
            Node(
                package="reldist_ros",
                executable="camera",
                name="reldist_camera",
                namespace=ns,
                output="screen",
                parameters=[{"robot": robot, "camera_pose": camera_pose, "use_sim_time": sim_time}],
                condition=camera,
            ),
            Node(
                package="reldist_ros",
                executable="perception",
                name="reldist_perception",
                namespace=ns,
                output="screen",
                parameters=[{"robot": robot, "camera_pose": camera_pose, "use_sim_time": sim_time}],
                condition=camera,
            ),
            Node(
                package="reldist_ros",
                executable="record",
                name="record",
                namespace=ns,
                output="screen",
                parameters=[{"output": record, "use_sim_time": sim_time}],
                condition=IfCondition(NotEqualsSubstitution(record, "")),
            ),
        ]
    )


def _robot_nodes(context: LaunchContext) -> list[Node]:
    """The sim and the controller: the robot, its scene and the parameter file if one is given.

    (An OpaqueFunction: the parameter file is left out when empty, so that a robot given by a
    path needs no file of the package's.)
    """
    ns = LaunchConfiguration("ns")
    sim_time = ParameterValue(LaunchConfiguration("sim_time"), value_type=bool)
    params_file = LaunchConfiguration("params_file").perform(context)
    files = [params_file] if params_file else []
    robot = LaunchConfiguration("robot")
    scene = LaunchConfiguration("scene")
    # The sim's obstacle_cloud, and with camera_only the controller's obstacles, go nowhere.
    sim_cloud = _unless_camera("obstacle_cloud", "sim/obstacle_cloud_unused", ["camera"])
    controller_markers = _unless_camera(
        "obstacles", "camera_only/obstacles_unused", ["camera", "camera_only"]
    )
    return [
        Node(
            package="reldist_ros",
            executable="sim",
            name="reldist_sim",
            namespace=ns,
            output="screen",
            parameters=[
                *files,
                {"robot": robot, "scene": scene, "lockstep": sim_time, "use_sim_time": sim_time},
            ],
            remappings=[("obstacle_cloud", sim_cloud)],
        ),
        Node(
            package="reldist_ros",
            executable="controller",
            name="reldist_controller",
            namespace=ns,
            output="screen",
            parameters=[*files, {"robot": robot, "scene": scene, "use_sim_time": sim_time}],
            remappings=[("obstacles", controller_markers)],
        ),
    ]


def _unless_camera(topic: str, elsewhere: str, flags: list[str]) -> PythonExpression:
    """``elsewhere`` if every launch argument of ``flags`` is true, else ``topic`` itself."""
    test: list = []
    for flag in flags:
        test += ["'", LaunchConfiguration(flag), "' == 'true' and "]
    return PythonExpression(["'" + elsewhere + "' if ", *test, "True else '" + topic + "'"])
