"""``replay``: publish a clip as live markers and cmd_vel.

``python -m graph_motion_glow_ros.replay --help`` lists the options.
"""

import sys

from graph_motion_glow_ros.ros import replay_node


def main(argv: list[str] | None = None) -> int:
    """Run the replay node until the clip ends or shutdown; the exit status."""
    return replay_node.main(argv)


if __name__ == "__main__":
    sys.exit(main())
