"""ROS-free core: skeleton, data, model, completion and evaluation."""
