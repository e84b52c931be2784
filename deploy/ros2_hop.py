"""The two rclpy ends of deploy/ros2-bench.sh (run inside its network
namespace, with deploy/ros2-env.sh's python).

  ros2_hop.py listen TOPIC N   subscribes (sensor-data QoS) to a
      sensor_msgs/Image topic and prints, as one JSON line, the latency
      from each image's header.stamp (Unix time) to its callback over the
      first N images after the first second: p50, p99, max (ms), received.
  ros2_hop.py talk TOPIC HZ W H ENCODING SECONDS   publishes images of
      W x H (mono8 or rgb8) at HZ, stamped with the time of publishing:
      rclpy to rclpy, the baseline.
"""

import json
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image


def now_ns():
    return time.time_ns()


def listen(topic, n):
    node = Node("anticipate_hop_listener")
    lat = []
    start = [None]

    def cb(m):
        t = now_ns()
        if start[0] is None:
            start[0] = t
        if t - start[0] < 1_000_000_000:
            return
        s = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        lat.append((t - s) / 1e6)

    node.create_subscription(Image, topic, cb, qos_profile_sensor_data)
    deadline = time.monotonic() + 120
    while len(lat) < n and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    lat.sort()
    pick = lambda q: lat[min(len(lat) - 1, int(q * len(lat)))] if lat else None
    print(json.dumps({"received": len(lat), "p50_ms": pick(0.5), "p99_ms": pick(0.99), "max_ms": lat[-1] if lat else None}), flush=True)


def talk(topic, hz, w, h, enc, seconds):
    node = Node("anticipate_hop_talker")
    pub = node.create_publisher(Image, topic, qos_profile_sensor_data)
    ch = 3 if enc == "rgb8" else 1
    data = bytes(w * h * ch)
    period = 1.0 / hz
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < seconds:
        m = Image()
        m.height, m.width, m.encoding, m.step = h, w, enc, w * ch
        m.data = data
        t = now_ns()
        m.header.stamp.sec, m.header.stamp.nanosec = t // 1_000_000_000, t % 1_000_000_000
        pub.publish(m)
        k += 1
        delay = t0 + k * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)


def main():
    rclpy.init()
    if sys.argv[1] == "listen":
        listen(sys.argv[2], int(sys.argv[3]))
    else:
        talk(sys.argv[2], float(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5]), sys.argv[6], float(sys.argv[7]))
    rclpy.shutdown()


if __name__ == "__main__":
    main()
