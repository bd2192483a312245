"""A bare relay node: each PoseArray on ``in`` republished as received (serialized) on ``out``.

With ``tick`` as its argument, a thread of the same process ticks the bundled model's streaming
completer every 50 ms (the node's period; a bundled walk, the right arm missing, no futures), as
the completer node's tick lane does beside its executor. From the repository root:
PYTHONPATH=. python docs/results/relay_floor_dec25/relay.py [tick]
"""

import sys
import threading
import time

import numpy as np
import rclpy
import torch
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data

from graph_motion_glow_ros.core.clips import load_clip
from graph_motion_glow_ros.core.completion import StreamingCompleter
from graph_motion_glow_ros.core.masking import joint_set_indices

SAMPLES = "graph_motion_glow_ros/samples/bandai_samples.npz"


def tick_forever(stop: threading.Event, took_s: list[float]) -> None:
    """Tick the bundled completer on the frames of a bundled walk, one tick per 50 ms, until
    ``stop``; each tick's duration appended to ``took_s``."""
    torch.set_num_threads(1)
    completer = StreamingCompleter.from_checkpoint(None)
    clip = load_clip(SAMPLES, "dataset-2_walk-turn-left_active_022")
    mask = np.ones(clip.skeleton.num_joints, dtype=bool)
    mask[list(joint_set_indices("RA", clip.skeleton))] = False
    t = 0
    while not stop.is_set():
        started = time.perf_counter()
        frame = t % clip.num_frames
        positions = np.where(mask[:, None], clip.world[frame], np.nan)
        completer.tick(positions, mask, clip.controls[frame], num_futures=0)
        took_s.append(time.perf_counter() - started)
        t += 1
        time.sleep(max(0.0, 0.05 - (time.perf_counter() - started)))


def main() -> None:
    """Relay until interrupted; with ``tick``, print the ticks' median duration on exit."""
    sys.setswitchinterval(0.001)  # the node's switch_interval_ms default
    stop, took_s = threading.Event(), []
    ticker = threading.Thread(target=tick_forever, args=(stop, took_s))
    if sys.argv[1:] == ["tick"]:
        ticker.start()
    rclpy.init()
    node = Node("relay")
    out = node.create_publisher(PoseArray, "out", 10)
    node.create_subscription(
        PoseArray, "in", lambda raw: out.publish(raw), qos_profile_sensor_data, raw=True
    )
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        stop.set()
        if ticker.is_alive():
            ticker.join()
            print(f"ticks {len(took_s)}, median {1e3 * np.median(took_s[10:]):.2f} ms", flush=True)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
