"""Live motion completion for motion capture with graph-based normalizing flows (STMG).

``graph_motion_glow_ros.core`` is ROS-free (skeleton, data, model, completion,
evaluation); ``graph_motion_glow_ros.ros`` is the thin ROS 2 layer.
"""

__version__ = "0.1.0"
