"""The demo as a launch file: completer (bundled model) + replay of a bundled clip + record.

    ros2 launch graph_motion_glow_ros demo.launch.py [out:=out/demo_launch] [occlusion:=RA]
        [clip:=SAMPLES.npz] [clip_name:=NAME] [rate:=200] [model_path:=MODEL.pt]
    evaluate bag --bag out/demo_launch/bag --ground-truth out/demo_launch/ground_truth.npz

The same processes and arguments as ``./run.sh demo`` (``graph_motion_glow_ros.demo``): the replay
waits for the completer and the recorder, and everything stops when the replay has finished; the
``evaluate bag`` line then prints the demo's figures.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler, TimerAction
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from graph_motion_glow_ros.demo import TOPICS, build_parser

PACKAGE = "graph_motion_glow_ros"
DEMO = build_parser().parse_args([])  # the defaults of ./run.sh demo
LAST_TICKS_S = 1.0  # the last ticks reach the recorder before everything stops


def generate_launch_description() -> LaunchDescription:
    """The launch description ``ros2 launch`` runs."""
    out = LaunchConfiguration("out")
    arguments = [
        DeclareLaunchArgument(
            "out", default_value="out/demo_launch", description="folder of the bag and truth"
        ),
        DeclareLaunchArgument(
            "clip", default_value=str(DEMO.clip), description="prepared .npz or .bvh"
        ),
        DeclareLaunchArgument(
            "clip_name", default_value=DEMO.clip_name, description="clip of the .npz"
        ),
        DeclareLaunchArgument(
            "occlusion", default_value=DEMO.occlusion, description="occlusion scenario"
        ),
        DeclareLaunchArgument("rate", default_value=str(DEMO.rate), description="marker rate, Hz"),
        DeclareLaunchArgument(
            "model_path", default_value=DEMO.model, description="checkpoint; empty = bundled"
        ),
    ]
    completer = Node(
        package=PACKAGE,
        executable="completer",
        name="completer",
        output="screen",
        parameters=[
            {"model_path": ParameterValue(LaunchConfiguration("model_path"), value_type=str)}
        ],
    )
    record = Node(
        package=PACKAGE,
        executable="record",
        name="record",
        output="screen",
        arguments=["--output", PathJoinSubstitution([out, "bag"]), "--topics", *TOPICS],
    )
    replay = Node(
        package=PACKAGE,
        executable="replay",
        name="replay",
        output="screen",
        arguments=[
            "--clip",
            LaunchConfiguration("clip"),
            "--clip-name",
            LaunchConfiguration("clip_name"),
            "--occlusion",
            LaunchConfiguration("occlusion"),
            "--rate",
            LaunchConfiguration("rate"),
            "--ground-truth",
            PathJoinSubstitution([out, "ground_truth.npz"]),
            "--wait-for-subscribers",
            "2",
        ],
    )
    stop_after_replay = RegisterEventHandler(
        OnProcessExit(
            target_action=replay,
            on_exit=[
                TimerAction(
                    period=LAST_TICKS_S,
                    actions=[EmitEvent(event=Shutdown(reason="replay finished"))],
                )
            ],
        )
    )
    return LaunchDescription([*arguments, completer, record, replay, stop_after_replay])
