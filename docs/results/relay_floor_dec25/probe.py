"""The relay's latency: PoseArrays sent on ``in`` stamped when sent, their copies timed on ``out``.

Usage: python probe.py RATE DURATION (21 poses per message; prints median, p99 and max in ms).
"""

import sys
import threading
import time

import numpy as np
import rclpy
import rclpy.executors
from geometry_msgs.msg import Pose, PoseArray
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data


def main(rate: float, duration: float) -> None:
    """Send at ``rate`` Hz for ``duration`` s after discovery, then print the latencies."""
    rclpy.init()
    node = Node("relay_probe")
    publisher = node.create_publisher(PoseArray, "in", qos_profile_sensor_data)
    latencies: list[float] = []

    def on_copy(msg: PoseArray) -> None:
        sent = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        latencies.append((time.time_ns() - sent) / 1e6)

    node.create_subscription(PoseArray, "out", on_copy, 10)
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin)
    spinner.start()
    time.sleep(3.0)  # discovery
    message = PoseArray(poses=[Pose() for _ in range(21)])
    message.header.frame_id = "world"
    start, sent = time.perf_counter(), 0
    while time.perf_counter() - start < duration:
        while time.perf_counter() < start + sent / rate:
            time.sleep(0.0002)
        message.header.stamp.sec, message.header.stamp.nanosec = divmod(time.time_ns(), 10**9)
        publisher.publish(message)
        sent += 1
    time.sleep(0.5)
    executor.shutdown()
    spinner.join()
    node.destroy_node()
    got = np.array(latencies)
    print(
        f"sent {sent} received {len(got)} median {np.median(got):.2f} "
        f"p99 {np.percentile(got, 99):.2f} max {got.max():.2f} ms"
    )
    rclpy.try_shutdown()


if __name__ == "__main__":
    main(float(sys.argv[1]), float(sys.argv[2]))
