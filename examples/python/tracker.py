"""A ball-tracker in Python: finds the ball in each camera frame, reading the
pixels in place from iceoryx2's shared memory through PyPI's binding, and
publishes what it measured, in place of ours.

    pip install iceoryx2==0.10.0
    anticipate headers --lang python > anticipate_samples.py
    anticipate launch --external ball-tracker --scenario ../../deploy/scenarios/camera.toml --out out &
    anticipate domain --iceoryx2-config > domain.toml
    python3 tracker.py --scenario ../../deploy/scenarios/camera.toml --iceoryx2-config domain.toml

It opens the ports the graph gives ball-tracker (reads `frame`, a slice of
bytes with a FrameHeader as its user header; writes `measured`). Its own
tracker, not ours (docs/camera.md): the bright pixels (above `threshold`,
for rgb8 their red) within a window around the predicted position (the
whole frame, searched with a regular expression, when there is none or the
ball is not there) give the centre, their centroid weighted by how far each
is above the threshold; an alpha-beta filter with the scenario's gains
gives the velocity. A frame without the ball extrapolates and is flagged
BALL_NOT_FOUND.
"""

import argparse
import ctypes
import re
import sys
import time
import tomllib

import iceoryx2 as iox2

import anticipate_samples as s


def now_ns() -> int:
    """CLOCK_MONOTONIC, the clock of every header stamp."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


class Tracker:
    """Centroid of the bright pixels, then an alpha-beta filter (m, m/s)."""

    def __init__(self, scenario: dict):
        cam = scenario.get("camera", {})
        tr = cam.get("tracker", {})
        self.w, self.h = cam.get("width", 640), cam.get("height", 480)
        self.mpp = cam.get("metres_per_pixel", 0.03)
        self.ch = 3 if cam.get("encoding", "mono8") == "rgb8" else 1
        self.threshold = tr.get("threshold", 160)
        self.alpha, self.beta = tr.get("alpha", 0.5), tr.get("beta", 0.1)
        radius_px = cam.get("ball_radius_m", 0.15) / self.mpp
        self.window = int(tr.get("search_radius_m", 1.0) / self.mpp + radius_px) + 2
        self.box = int(radius_px) + 2
        self.dt = 1.0 / scenario["time"]["rate_hz"]
        self.bright = re.compile(b"[" + re.escape(bytes([self.threshold + 1])) + b"-\xff]")
        self.estimate = None  # ([p1, p2], [v1, v2])
        self.lost = 0

    def centroid(self, px, stride, i0, i1, j0, j1):
        """Weighted centroid (pixel coordinates) of the bright pixels in the box."""
        i0, i1 = max(0, i0), min(self.w, i1)
        j0, j1 = max(0, j0), min(self.h, j1)
        sw = sx = sy = 0.0
        for j in range(j0, j1):
            row = px[j * stride + i0 * self.ch : j * stride + i1 * self.ch : self.ch]
            if max(row, default=0) <= self.threshold:
                continue
            for n, v in enumerate(row):
                if v > self.threshold:
                    wgt = v - self.threshold
                    sw += wgt
                    sx += wgt * (i0 + n + 0.5)
                    sy += wgt * (j + 0.5)
        return (sx / sw, sy / sw) if sw > 0 else None

    def find(self, px, stride):
        """The ball's centre in pixels, or None."""
        if self.estimate is not None:
            (p1, p2), (v1, v2) = self.estimate
            ci = self.w / 2 + (p1 + self.dt * v1) / self.mpp
            cj = self.h / 2 - (p2 + self.dt * v2) / self.mpp
            near = self.centroid(px, stride, int(ci) - self.window, int(ci) + self.window + 1,
                                 int(cj) - self.window, int(cj) + self.window + 1)
            if near is not None:
                return self.refine(px, stride, near)
        m = self.bright.search(px)
        if m is None:
            return None
        j, i = divmod(m.start(), stride)
        return self.refine(px, stride, (i // self.ch + 0.5, j + 0.5 + self.box - 1))

    def refine(self, px, stride, c):
        """The centroid within a ball's box around a first guess `c`."""
        i, j = int(c[0]), int(c[1])
        return self.centroid(px, stride, i - self.box, i + self.box + 1, j - self.box, j + self.box + 1)

    def step(self, px, stride):
        """One frame: the state [v1, v2, p1, p2] (m/s, m) and whether the ball was seen."""
        c = self.find(px, stride)
        if c is None:
            self.lost += 1
            if self.estimate is None:
                return [0.0] * 4, False
            (p1, p2), (v1, v2) = self.estimate
            self.estimate = ([p1 + self.dt * v1, p2 + self.dt * v2], [v1, v2])
        else:
            z = [(c[0] - self.w / 2) * self.mpp, (self.h / 2 - c[1]) * self.mpp]
            if self.estimate is None:
                self.estimate = (z, [0.0, 0.0])
            else:
                (p1, p2), (v1, v2) = self.estimate
                pred = [p1 + self.dt * v1, p2 + self.dt * v2]
                r = [z[0] - pred[0], z[1] - pred[1]]
                p = [pred[0] + self.alpha * r[0], pred[1] + self.alpha * r[1]]
                v = [v1 + self.beta / self.dt * r[0], v2 + self.beta / self.dt * r[1]]
                self.estimate = (p, v)
        (p1, p2), (v1, v2) = self.estimate
        return [v1, v2, p1, p2], c is not None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", required=True, help="the scenario TOML, with its [camera]")
    ap.add_argument("--namespace", default="anticipate")
    ap.add_argument("--iceoryx2-config", required=True, help="the domain's iceoryx2 config: anticipate domain --iceoryx2-config > domain.toml")
    ap.add_argument("--start-timeout-s", type=float, default=60.0)
    args = ap.parse_args()
    with open(args.scenario, "rb") as f:
        scenario = tomllib.load(f)
    tracker = Tracker(scenario)
    ticks = round(scenario["time"]["duration_s"] * scenario["time"]["rate_hz"])
    config = iox2.config.from_file(iox2.FilePath.new(args.iceoryx2_config))
    node = (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new(f"{args.namespace}/ball-tracker"))
        .config(config)
        .create(iox2.ServiceType.Ipc)
    )
    name = lambda t: iox2.ServiceName.new(f"{args.namespace}/{t}")
    frames = (
        node.service_builder(name(s.FRAME_TOPIC))
        .publish_subscribe(iox2.Slice[ctypes.c_uint8])
        .user_header(s.FrameHeader)
        .max_subscribers(s.FRAME_SUBSCRIBERS)
        .max_publishers(s.MAX_PUBLISHERS)
        .max_nodes(s.MAX_NODES)
        .subscriber_max_buffer_size(s.FRAME_BUFFER)
        .subscriber_max_borrowed_samples(s.FRAME_BORROWED)
        .history_size(0)
        .enable_safe_overflow(True)
        .open_or_create()
    )
    frame_in = frames.subscriber_builder().create()
    event = lambda t: (
        node.service_builder(name(t))
        .event()
        .max_listeners(s.EVENT_MAX_LISTENERS)
        .max_notifiers(s.EVENT_MAX_NOTIFIERS)
        .max_nodes(s.MAX_NODES)
        .open_or_create()
    )
    woken = event(s.FRAME_TOPIC).listener_builder().create()
    measured = (
        node.service_builder(name("measured"))
        .publish_subscribe(s.MeasuredSample)
        .max_subscribers(s.MAX_SUBSCRIBERS)
        .max_publishers(s.MAX_PUBLISHERS)
        .max_nodes(s.MAX_NODES)
        .subscriber_max_buffer_size(s.buffer_for_delay(scenario["perception"]["delay_ticks"]))
        .subscriber_max_borrowed_samples(2)
        .history_size(0)
        .enable_safe_overflow(True)
        .open_or_create()
    )
    out = measured.publisher_builder().create()
    notify = event("measured").notifier_builder().create()
    print(f"tracker.py: ready in {args.namespace}; waiting for frames", file=sys.stderr, flush=True)
    seq, last, deadline = 0, -1, time.monotonic() + args.start_timeout_s
    while last < ticks - 1:
        woken.timed_wait(iox2.Duration.from_millis(100))
        got = False
        while (f := frame_in.receive()) is not None:
            got = True
            h = f.user_header().contents
            # Believe no header that is not the scenario's camera's, nor a
            # payload shorter than it says (the tick only grows).
            if (h.header.tick <= last or (h.width, h.height) != (tracker.w, tracker.h)
                    or h.stride != tracker.w * tracker.ch
                    or f.payload().len() != h.stride * h.height):
                continue
            received = now_ns()
            px = f.payload().as_memory_view().cast("B")
            x, found = tracker.step(px, h.stride)
            del px, f
            m = s.MeasuredSample()
            m.header.tick, m.header.seq = h.header.tick, seq
            m.header.origin_ns, m.header.received_ns = h.header.origin_ns, received
            m.header.flags = (0 if found else s.FLAG_BALL_NOT_FOUND) | (h.header.flags & s.FLAG_LAST_TICK)
            m.x[:] = x
            m.u_applied[:] = (h.u_applied[0], h.u_applied[1])
            m.header.published_ns = now_ns()
            out.send_copy(m)
            notify.notify()
            seq, last = seq + 1, h.header.tick
        if not got and last < 0 and time.monotonic() > deadline:
            print("tracker.py: no frames; is `anticipate launch --external ball-tracker` running with a [camera]?", file=sys.stderr)
            return 1
    # Let the readers take the last samples before the ports go.
    time.sleep(1.0)
    print(f"tracker.py: done, {seq} frames, ball not found in {tracker.lost}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
