"""Thin ROS 2 layer: message conversion, nodes and their command-line wiring."""
