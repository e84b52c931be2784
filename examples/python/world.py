"""A world-simulator in Python: the drive of the report (a ball rolling down
planes, seen by a camera driven in acceleration) in place of ours, in real
time, through iceoryx2's Python binding and the generated sample module.

    pip install iceoryx2==0.10.0
    anticipate headers --lang python > anticipate_samples.py
    anticipate launch --external world-simulator --out out &
    anticipate domain --iceoryx2-config > domain.toml
    python3 world.py --scenario ../../deploy/scenarios/paper.toml --iceoryx2-config domain.toml

It opens the ports the graph gives world-simulator (reads `control`, writes
`drive` and `truth`), waits for the launcher's `start` event, and from then
on publishes x(k) at t0 + k / rate_hz, applying the freshest u it has at each
deadline (and flagging a miss when u(k - 1) had not come), as ours does.
Your own tracker would publish measured states the same way.
"""

import argparse
import math
import sys
import time
import tomllib

import iceoryx2 as iox2

import anticipate_samples as s


def now_ns() -> int:
    """CLOCK_MONOTONIC, the clock of every header stamp."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


class Drive:
    """Forward Euler of the ball on its planes and of the camera (eq. 17, 18)."""

    def __init__(self, scenario: dict):
        self.rate = scenario["time"]["rate_hz"]
        self.dt = 1.0 / self.rate
        self.ticks = round(scenario["time"]["duration_s"] * self.rate)
        g = scenario["world"]["g"]
        self.planes = []
        for p in scenario["world"]["segments"]:
            a = math.radians(p["slope_deg"])
            sin, cos = math.sin(a), math.cos(a)
            theta = (-g * sin * cos, -g * sin * sin)  # as the Rust model computes it
            ticks = round(p["duration_s"] * self.rate) if "duration_s" in p else None
            self.planes.append((theta, ticks, p.get("length_m")))
        self.plane, self.entered_tick, self.entered_pos = 0, 0, 0.0
        self.tick = 0
        self.ball = [0.0] * 4  # [vel1, vel2, pos1, pos2]
        self.camera = [0.0] * 4

    def theta(self):
        return self.planes[self.plane][0]

    def x(self):
        return [b - c for b, c in zip(self.ball, self.camera)]

    def step(self, u):
        th, dt = self.theta(), self.dt
        b, c = self.ball, self.camera
        self.ball = [b[0] + th[0] * dt, b[1] + th[1] * dt, b[2] + b[0] * dt, b[3] + b[1] * dt]
        self.camera = [c[0] - u[0] * dt, c[1] - u[1] * dt, c[2] + c[0] * dt, c[3] + c[1] * dt]
        self.tick += 1
        _, ticks, length = self.planes[self.plane]
        if self.plane + 1 < len(self.planes) and (
            (ticks is not None and self.tick - self.entered_tick >= ticks)
            or (length is not None and abs(self.ball[2] - self.entered_pos) >= length)
        ):
            self.plane += 1
            self.entered_tick, self.entered_pos = self.tick, self.ball[2]


class Ports:
    """The ports of world-simulator's graph row, with our service settings."""

    def __init__(self, node, ns: str, delay_ticks: int):
        self.node, self.ns = node, ns
        self.buffer = s.buffer_for_delay(delay_ticks)
        self.drive = self.publisher("drive")
        self.truth = self.publisher("truth")
        self.control = self.topic("control").subscriber_builder().create()
        self.start = self.event("start").listener_builder().create()
        self.seq = {"drive": 0, "truth": 0}

    def topic(self, name):
        return (
            self.node.service_builder(iox2.ServiceName.new(f"{self.ns}/{name}"))
            .publish_subscribe(s.TOPICS[name])
            .max_subscribers(s.MAX_SUBSCRIBERS)
            .max_publishers(s.MAX_PUBLISHERS)
            .max_nodes(s.MAX_NODES)
            .subscriber_max_buffer_size(self.buffer)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .enable_safe_overflow(True)
            .open_or_create()
        )

    def event(self, name):
        return (
            self.node.service_builder(iox2.ServiceName.new(f"{self.ns}/{name}"))
            .event()
            .max_listeners(s.EVENT_MAX_LISTENERS)
            .max_notifiers(s.EVENT_MAX_NOTIFIERS)
            .max_nodes(s.MAX_NODES)
            .open_or_create()
        )

    def publisher(self, name):
        return (self.topic(name).publisher_builder().create(), self.event(name).notifier_builder().create())

    def send(self, name, sample, last: bool):
        """Stamps seq and published_ns, sends, and wakes the readers."""
        publisher, notifier = getattr(self, name)
        sample.header.seq = self.seq[name]
        sample.header.published_ns = now_ns()
        if last:
            sample.header.flags |= s.FLAG_LAST_TICK
        publisher.send_copy(sample)
        notifier.notify()
        self.seq[name] += 1

    def controls(self):
        """Every control sample that has arrived: (tick, u, received_ns)."""
        out = []
        while (c := self.control.receive()) is not None:
            p = c.payload().contents
            out.append((p.header.tick, (p.u[0], p.u[1]), now_ns()))
        return out


def publish(ports: Ports, w: Drive, received_ns: int, flags: int, u):
    h = s.Header(tick=w.tick, seq=0, origin_ns=now_ns(), received_ns=received_ns, flags=flags)
    last = w.tick == w.ticks - 1
    x = w.x()
    ports.send("drive", s.DriveSample(header=h, x=(s.ctypes.c_double * 4)(*x), u_applied=(s.ctypes.c_double * 2)(*u)), last)
    truth = s.TruthSample(header=h, segment=w.plane)
    truth.theta[:] = w.theta()
    truth.ball[:] = w.ball
    truth.camera[:] = w.camera
    ports.send("truth", truth, last)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", required=True, help="scenario TOML with every key (e.g. deploy/scenarios/paper.toml)")
    ap.add_argument("--namespace", default="anticipate")
    ap.add_argument("--iceoryx2-config", required=True, help="the domain's iceoryx2 config: anticipate domain --iceoryx2-config > domain.toml")
    ap.add_argument("--start-timeout-s", type=float, default=60.0)
    args = ap.parse_args()
    with open(args.scenario, "rb") as f:
        scenario = tomllib.load(f)
    w = Drive(scenario)
    config = iox2.config.from_file(iox2.FilePath.new(args.iceoryx2_config))
    node = (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new(f"{args.namespace}/world-simulator"))
        .config(config)
        .create(iox2.ServiceType.Ipc)
    )
    ports = Ports(node, args.namespace, scenario["perception"]["delay_ticks"])
    print(f"world.py: ready in {args.namespace}; waiting for the start event", file=sys.stderr, flush=True)
    if not list(ports.start.timed_wait(iox2.Duration.from_secs_f64(args.start_timeout_s))):
        print("world.py: no start event; is `anticipate launch --external world-simulator` running?", file=sys.stderr)
        return 1
    period_ns = round(1e9 / w.rate)
    t0 = now_ns()
    held, received, misses = (0.0, 0.0), t0, 0
    freshest = None  # (tick, u, received_ns)
    publish(ports, w, received, 0, held)
    while w.tick < w.ticks - 1:
        k, deadline = w.tick, t0 + (w.tick + 1) * period_ns
        while True:
            for c in ports.controls():
                if freshest is None or c[0] >= freshest[0]:
                    freshest = c
            left = deadline - now_ns()
            if left <= 0:
                break
            time.sleep(min(left, 1_000_000) / 1e9)
        missed = freshest is None or freshest[0] != k
        if freshest is not None:
            held, received = freshest[1], freshest[2]
        misses += missed
        w.step(held)
        publish(ports, w, received, s.FLAG_DEADLINE_MISSED if missed else 0, held)
    # Let the readers take the last samples before the ports go.
    time.sleep(1.0)
    print(f"world.py: done, {w.ticks} ticks, {misses} deadline misses", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
