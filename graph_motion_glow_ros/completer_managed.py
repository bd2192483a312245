"""``completer_managed``: the completer as a lifecycle node.

``python -m graph_motion_glow_ros.completer_managed``; it starts unconfigured (docs/ros.md).
"""

import sys

from graph_motion_glow_ros.ros import managed_completer_node


def main(argv: list[str] | None = None) -> int:
    """Run the lifecycle completer node until shutdown; the exit status."""
    return managed_completer_node.main(argv)


if __name__ == "__main__":
    sys.exit(main())
