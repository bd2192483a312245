"""``completer``: the live motion-completion node (``python -m graph_motion_glow_ros.completer``).

Parameters go after ``--ros-args``, e.g. ``--ros-args --params-file config/completer.yaml``.
"""

import sys

from graph_motion_glow_ros.ros import completer_node


def main(argv: list[str] | None = None) -> int:
    """Run the completer node until shutdown; the exit status."""
    return completer_node.main(argv)


if __name__ == "__main__":
    sys.exit(main())
