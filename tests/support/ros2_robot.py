"""A robot of the test's own on real ROS 2 (tests/ros2.rs): a ball rolling
down planes of changing slope (the report's drive, eq. 17, forward Euler)
and a camera on a pan-tilt driven in acceleration by the control it hears
(cddot = -u, the freshest u at each period, taken 1 ms before the
frame is due), written here and not taken
from the pipeline. It renders what the camera sees (mono8: a disc of grey
224 on grey 48, its rim antialiased, Gaussian sensor noise) and publishes
it as sensor_msgs/msg/Image at --rate-hz, stamped with its exposure time
on the wall clock (sensor-data QoS, as camera drivers do). It listens to the control on
--control (geometry_msgs/msg/Vector3Stamped, reliable) and to the events on
--events.

It starts once the camera topic has a subscriber, then runs --duration-s;
at the end it writes to OUT one JSON object: the changes of plane (tick,
the stamp of the first frame on the new plane), the events heard (stamp,
when heard, vector), each frame published (its stamp, when it went out on
the wall clock), the frames published, the controls heard, the steps
made without the control of the frame before (it came too late), the
frames the robot itself published more than 2 ms late and the worst, the largest
offset of the ball from the image centre (m) and the stamp of the last
frame.

Usage: ros2_robot.py OUT --camera T --control T --events T --rate-hz HZ
       --width W --height H --mpp M --radius-m R --segments DEG:S,DEG:S,DEG
       --duration-s S [--noise N] [--wait-s S] [--drop K,...] [--yuv K,...]

--drop: the frames of these ticks are not published; --yuv: they are
published as yuv422 (which the pipeline refuses).
"""

import argparse
import json
import math
import sys
import time

import numpy as np
import rclpy
from geometry_msgs.msg import Vector3Stamped
from rclpy.node import Node
from rclpy.qos import (
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from sensor_msgs.msg import Image


# How long before a frame is due it is rendered: a control that comes
# later is applied a period later.
RENDER_S = 0.001


def spin_until(node, t):
    """Handles what comes (the controls, the events) until monotonic t."""
    while True:
        left = t - time.monotonic()
        if left <= 0:
            return
        rclpy.spin_once(node, timeout_sec=min(left, 0.002))


def parse_segments(text, g, rate):
    """[(theta1, theta2, ticks or None)] for DEG:S,...,DEG."""
    out = []
    for part in text.split(","):
        deg, _, dur = part.partition(":")
        b = math.radians(float(deg))
        theta = (-g * math.sin(b) * math.cos(b), -g * math.sin(b) ** 2)
        out.append((theta, round(float(dur) * rate) if dur else None))
    return out


class Robot:
    def __init__(self, a):
        self.a = a
        self.dt = 1.0 / a.rate_hz
        self.ball = np.zeros(4)  # vel1, vel2, pos1, pos2
        self.cam = np.zeros(4)
        self.u = np.zeros(2)
        self.segments = parse_segments(a.segments, 9.81, a.rate_hz)
        self.segment = 0
        self.entered = 0
        self.tick = 0
        # Sensor noise: a pool of backgrounds with fresh noise each, one a
        # frame in turn (a frame then costs the ball's box, not a draw a
        # pixel).
        rng = np.random.default_rng(7)
        shape = (a.height, a.width)
        self.backgrounds = [
            np.clip(np.rint(48.0 + rng.normal(0.0, a.noise, shape)), 0, 255).astype(np.int16)
            for _ in range(32)
        ]
        self.max_offset = 0.0

    def step(self):
        """Applies the freshest u over one period."""
        theta = self.segments[self.segment][0]
        b, c = self.ball, self.cam
        self.ball = b + np.array([theta[0], theta[1], b[0], b[1]]) * self.dt
        self.cam = c + np.array([-self.u[0], -self.u[1], c[0], c[1]]) * self.dt
        self.tick += 1
        ticks = self.segments[self.segment][1]
        if ticks is not None and self.tick - self.entered >= ticks:
            self.segment += 1
            self.entered = self.tick
            return True
        return False

    def render(self):
        a = self.a
        x = self.ball - self.cam
        self.max_offset = max(self.max_offset, math.hypot(x[2], x[3]))
        cx = a.width / 2 + x[2] / a.mpp
        cy = a.height / 2 - x[3] / a.mpp
        img = self.backgrounds[self.tick % len(self.backgrounds)].copy()
        r = a.radius_m / a.mpp
        x0, x1 = max(int(cx - r) - 1, 0), min(int(cx + r) + 2, a.width)
        y0, y1 = max(int(cy - r) - 1, 0), min(int(cy + r) + 2, a.height)
        if x0 < x1 and y0 < y1:
            ys, xs = np.mgrid[y0:y1, x0:x1]
            d = np.hypot(xs + 0.5 - cx, ys + 0.5 - cy)
            # A rim pixel takes the share of the disc that covers it.
            cover = np.clip(r - d + 0.5, 0.0, 1.0)
            img[y0:y1, x0:x1] += np.rint((224 - 48) * cover).astype(np.int16)
        return np.clip(img, 0, 255).astype(np.uint8)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("out")
    p.add_argument("--camera", required=True)
    p.add_argument("--control", required=True)
    p.add_argument("--events", required=True)
    p.add_argument("--rate-hz", type=float, required=True)
    p.add_argument("--width", type=int, required=True)
    p.add_argument("--height", type=int, required=True)
    p.add_argument("--mpp", type=float, required=True)
    p.add_argument("--radius-m", type=float, required=True)
    p.add_argument("--segments", required=True)
    p.add_argument("--duration-s", type=float, required=True)
    p.add_argument("--noise", type=float, default=2.0)
    p.add_argument("--wait-s", type=float, default=60.0)
    # Faults: frames not published, and frames published as yuv422.
    p.add_argument("--drop", default="")
    p.add_argument("--yuv", default="")
    a = p.parse_args()
    rclpy.init()
    node = Node("anticipate_test_robot")
    robot = Robot(a)
    reliable = QoSProfile(
        reliability=ReliabilityPolicy.RELIABLE,
        history=HistoryPolicy.KEEP_LAST,
        depth=100,
    )
    pub = node.create_publisher(Image, a.camera, qos_profile_sensor_data)
    controls = [0]
    events = []
    # The stamp the freshest control answers (the image it was computed
    # from): a step whose control is not the last frame's is late.
    answered = [None]

    def on_control(m):
        if math.isfinite(m.vector.x) and math.isfinite(m.vector.y):
            robot.u = np.array([m.vector.x, m.vector.y])
            answered[0] = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        controls[0] += 1

    def on_event(m):
        s = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        events.append([s, time.time_ns(), [m.vector.x, m.vector.y, m.vector.z]])

    node.create_subscription(Vector3Stamped, a.control, on_control, reliable)
    node.create_subscription(Vector3Stamped, a.events, on_event, reliable)
    start = time.monotonic()
    while pub.get_subscription_count() == 0:
        rclpy.spin_once(node, timeout_sec=0.05)
        if time.monotonic() - start > a.wait_s:
            print("no subscriber to the camera", flush=True)
            return 1
    print("ready", flush=True)
    changes = []
    ticks = round(a.duration_s * a.rate_hz)
    drop = {int(k) for k in a.drop.split(",") if k}
    yuv = {int(k) for k in a.yuv.split(",") if k}
    t0 = time.monotonic()
    wall0 = time.time_ns()
    stamp = 0
    late = 0
    # Frames the robot itself published more than 2 ms after they were due
    # (its host was busy), and the worst lateness.
    late_frames = 0
    worst = 0.0
    sent = []
    for k in range(ticks):
        due = t0 + k * robot.dt
        # The controls until shortly before the frame is due, then the
        # freshest applied (u(k - 1) when it came in time) and the frame
        # rendered, as a camera exposes it.
        spin_until(node, due - RENDER_S)
        if k > 0:
            late += answered[0] != stamp
            if robot.step():
                changes.append([robot.tick, None])
        frame = robot.render()
        spin_until(node, due)
        lateness = time.monotonic() - due
        if lateness > 0.002:
            late_frames += 1
        worst = max(worst, lateness)
        # Stamped with its exposure (when it was due, on the wall clock), as
        # a camera's driver stamps it, however late it goes out.
        stamp = wall0 + round(k * robot.dt * 1e9)
        if changes and changes[-1][1] is None:
            changes[-1][1] = stamp
        m = Image()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        m.header.frame_id = "robot_camera"
        m.height, m.width = a.height, a.width
        m.encoding = "yuv422" if k in yuv else "mono8"
        m.is_bigendian = 0
        m.step = a.width
        m.data = frame.tobytes()
        if k not in drop:
            pub.publish(m)
            sent.append([stamp, time.time_ns()])
    # The events of the last ticks still on their way.
    end = time.monotonic()
    while time.monotonic() - end < 2.0:
        rclpy.spin_once(node, timeout_sec=0.05)
    result = {
        "changes": changes,
        "events": events,
        "sent": sent,
        "frames": ticks,
        "controls": controls[0],
        "steps_without_the_last_frames_control": late,
        "frames_published_late": late_frames,
        "worst_lateness_ms": worst * 1e3,
        "max_offset_m": robot.max_offset,
        "last_stamp_ns": stamp,
    }
    with open(a.out, "w") as f:
        json.dump(result, f)
    print(
        f"published {ticks} frames, heard {controls[0]} controls and {len(events)} events",
        flush=True,
    )
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
