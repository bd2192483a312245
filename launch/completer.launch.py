"""The completer, plain or managed (lifecycle).

    ros2 launch graph_motion_glow_ros completer.launch.py [params_file:=FILE] [namespace:=NS]
        [model_path:=MODEL.pt] [marker_type:=posearray|markerarray] [use_sim_time:=true]
        [managed:=true [autostart:=false]]

``params_file`` defaults to the installed ``config/completer.yaml``; ``model_path``,
``marker_type`` and ``use_sim_time`` override it. With ``managed:=true`` the node is
``completer_managed`` (a lifecycle node); ``autostart:=true`` (the default) configures and
activates it, ``autostart:=false`` leaves that to a lifecycle manager. docs/ros.md describes both.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.conditions import IfCondition, UnlessCondition
from launch.events import matches_action
from launch.substitutions import AndSubstitution, LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare
from lifecycle_msgs.msg import Transition

PACKAGE = "graph_motion_glow_ros"


def generate_launch_description() -> LaunchDescription:
    """The launch description ``ros2 launch`` runs."""
    arguments = [
        DeclareLaunchArgument(
            "params_file",
            default_value=PathJoinSubstitution(
                [FindPackageShare(PACKAGE), "config", "completer.yaml"]
            ),
            description="completer parameter file (ros__parameters of 'completer')",
        ),
        DeclareLaunchArgument(
            "namespace", default_value="", description="namespace of the completer"
        ),
        DeclareLaunchArgument(
            "model_path", default_value="", description="checkpoint; empty = the bundled model"
        ),
        DeclareLaunchArgument(
            "marker_type",
            default_value="posearray",
            choices=["posearray", "markerarray"],
            description="message type on 'markers'",
        ),
        DeclareLaunchArgument(
            "use_sim_time",
            default_value="false",
            choices=["true", "false"],
            description="run on /clock (replay --bag --clock)",
        ),
        DeclareLaunchArgument(
            "managed",
            default_value="false",
            choices=["true", "false"],
            description="run the lifecycle node completer_managed",
        ),
        DeclareLaunchArgument(
            "autostart",
            default_value="true",
            choices=["true", "false"],
            description="managed only: configure and activate at start-up",
        ),
    ]
    parameters = [
        LaunchConfiguration("params_file"),
        {
            "model_path": ParameterValue(LaunchConfiguration("model_path"), value_type=str),
            "marker_type": ParameterValue(LaunchConfiguration("marker_type"), value_type=str),
            "use_sim_time": ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool),
        },
    ]
    plain = Node(
        package=PACKAGE,
        executable="completer",
        name="completer",
        namespace=LaunchConfiguration("namespace"),
        parameters=parameters,
        output="screen",
        condition=UnlessCondition(LaunchConfiguration("managed")),
    )
    managed = LifecycleNode(
        package=PACKAGE,
        executable="completer_managed",
        name="completer",
        namespace=LaunchConfiguration("namespace"),
        parameters=parameters,
        output="screen",
        condition=IfCondition(LaunchConfiguration("managed")),
    )
    autostart = IfCondition(
        AndSubstitution(LaunchConfiguration("managed"), LaunchConfiguration("autostart"))
    )
    configure = EmitEvent(
        event=ChangeState(
            lifecycle_node_matcher=matches_action(managed),
            transition_id=Transition.TRANSITION_CONFIGURE,
        ),
        condition=autostart,
    )
    activate_when_configured = RegisterEventHandler(
        OnStateTransition(
            target_lifecycle_node=managed,
            goal_state="inactive",
            entities=[
                EmitEvent(
                    event=ChangeState(
                        lifecycle_node_matcher=matches_action(managed),
                        transition_id=Transition.TRANSITION_ACTIVATE,
                    )
                )
            ],
        ),
        condition=autostart,
    )
    return LaunchDescription([*arguments, plain, managed, activate_when_configured, configure])
