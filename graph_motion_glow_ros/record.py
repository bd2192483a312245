"""``record``: write ROS topics to a rosbag2 (``python -m graph_motion_glow_ros.record --help``)."""

import sys

from graph_motion_glow_ros.ros import recorder


def main(argv: list[str] | None = None) -> int:
    return recorder.main(argv)


if __name__ == "__main__":
    sys.exit(main())
