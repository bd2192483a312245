"""``record``: write ROS topics to a rosbag2.

``python -m graph_motion_glow_ros.record --help`` lists the options.
"""

import sys

from graph_motion_glow_ros.ros import recorder


def main(argv: list[str] | None = None) -> int:
    """Run the recorder until shutdown; the exit status."""
    return recorder.main(argv)


if __name__ == "__main__":
    sys.exit(main())
