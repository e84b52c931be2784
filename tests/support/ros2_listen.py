"""A plain rclpy subscriber of the test's own (tests/ros2.rs): it subscribes
to `anticipate ros2`'s topics with the stock message classes and the QoS a
ROS 2 user would pick (sensor data for the states and frames, reliable for
the events), prints "ready" once every subscription has matched a
publisher, and at the end (no message for --quiet-s after the first, or
--max-s in all) writes to OUT one JSON object: for each topic the messages it
received, each as its stamp (ns) and its numbers.

Usage: ros2_listen.py PREFIX OUT [--quiet-s S] [--max-s S]
"""

import argparse
import json
import sys
import time

import rclpy
from geometry_msgs.msg import Vector3Stamped
from rclpy.node import Node
from rclpy.qos import (
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from sensor_msgs.msg import Image, JointState


def stamp_ns(m):
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def joint(m):
    return [list(m.name), list(m.position), list(m.velocity), list(m.effort)]


def vector(m):
    return [m.vector.x, m.vector.y, m.vector.z]


def image(m):
    # The pixels' sum stands for them (the test compares it with the frame's).
    return [m.width, m.height, m.encoding, m.step, len(m.data), sum(m.data)]


TOPICS = [
    ("measured", JointState, joint, "sensor"),
    ("anticipated", JointState, joint, "sensor"),
    ("control", Vector3Stamped, vector, "sensor"),
    ("adaptive/alpha", Vector3Stamped, vector, "sensor"),
    ("events", Vector3Stamped, vector, "reliable"),
    ("frame", Image, image, "sensor"),
]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("prefix")
    p.add_argument("out")
    p.add_argument("--quiet-s", type=float, default=3.0)
    p.add_argument("--max-s", type=float, default=120.0)
    a = p.parse_args()
    rclpy.init()
    node = Node("anticipate_test_listener")
    got = {name: [] for name, *_ in TOPICS}
    last = [None]
    reliable = QoSProfile(
        reliability=ReliabilityPolicy.RELIABLE,
        history=HistoryPolicy.KEEP_LAST,
        depth=100,
    )
    subs = []
    for name, cls, conv, qos in TOPICS:
        def cb(m, name=name, conv=conv):
            got[name].append([stamp_ns(m), conv(m)])
            last[0] = time.monotonic()

        q = reliable if qos == "reliable" else qos_profile_sensor_data
        subs.append(node.create_subscription(cls, f"{a.prefix}/{name}", cb, q))
    start = time.monotonic()
    ready = False
    while time.monotonic() - start < a.max_s:
        rclpy.spin_once(node, timeout_sec=0.05)
        if not ready and all(s.get_publisher_count() > 0 for s in subs):
            ready = True
            print("ready", flush=True)
        if last[0] is not None and time.monotonic() - last[0] > a.quiet_s:
            break
    with open(a.out, "w") as f:
        json.dump(got, f)
    print("heard " + ", ".join(f"{k} {len(v)}" for k, v in got.items()), flush=True)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
