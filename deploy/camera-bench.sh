#!/usr/bin/env bash
# The camera's pipeline in real time against the report's state pipeline, in
# one sitting (issue #26): the report's run, the camera run (VGA mono at
# 100 Hz), the same with the tracker served from another domain over the
# zenoh link on 127.0.0.1 (the frames cross it, `measured` comes back) and
# a 1080p rgb camera at 30 Hz, one after the other, each measured by
# `anticipate latency` while it runs. Prints a Markdown table
# for BENCHMARKS.md: the control loop's p50 and p99 (x(k) published until
# u(k) is in the world) and its ratio to the state pipeline's, the CPU of
# every process (the launcher's included) and their sum, the frames'
# rendering and tracking time (from `tap frame` / `tap measured`), and the
# deadline misses by cause (summary.json). For the remote leg the CPU of
# the serving side (serve and its tracker, from bash's `times`) is a row of
# its own. Usage:
#
#   deploy/camera-bench.sh            # 100 s a run, measured for 90 s
#
#   LEGS="state vga" ROUNDS=3 deploy/camera-bench.sh   # alternated, medians
#
# Knobs (environment): RUN_S (100), MEASURE_S (90), LEGS (the legs to run,
# of "state vga asleep remote hd"; state is the ratios' base and always
# runs; asleep is vga with the tracker's look_ahead_us = 0, not run unless
# asked for),
# ROUNDS (1: with more, the legs run in turn that many times and each
# figure of the tables is the median over the rounds; the VM's speed moves
# by a fifth between minutes). Needs python3 for the table only.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
run_s="${RUN_S:-100}"
measure_s="${MEASURE_S:-90}"
domain="camb$$"
camera="$(cat deploy/scenarios/camera.toml)"
printf '[time]\nduration_s = %s\n' "$run_s" > "$work/state.toml"
printf '%s\n[time]\nduration_s = %s\n' "$camera" "$run_s" > "$work/vga.toml"
# 1080p rgb at 30 Hz: the same run, the frame 1920 x 1080 x 3 at 0.015 m a
# pixel (28.8 m x 16.2 m; the camera's keys are the first lines of
# camera.toml's [camera]), and the perception delay kept at 0.65 s: 20
# ticks at 30 Hz (65 ticks, 2.2 s there, make the loop diverge: the ball
# leaves the frame for good).
printf '%s\n[time]\nduration_s = %s\nrate_hz = 30.0\n[perception]\ndelay_ticks = 20\n' \
  "$(printf '%s\n' "$camera" | sed -e 's/^width = .*/width = 1920/' -e 's/^height = .*/height = 1080/' -e 's/^encoding = .*/encoding = "rgb8"/' -e 's/^metres_per_pixel = .*/metres_per_pixel = 0.015/')" \
  "$run_s" > "$work/hd.toml"
cp "$work/vga.toml" "$work/remote.toml"
# The VGA camera with the tracker asleep until the frame's notification
# wakes it (no look ahead: docs/camera.md, "Waiting for a frame").
sed -e 's/^look_ahead_us = .*/look_ahead_us = 0/' "$work/vga.toml" > "$work/asleep.toml"
grep -qx 'look_ahead_us = 0' "$work/asleep.toml"
port="$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
legs="state $(printf '%s\n' ${LEGS:-vga remote hd} | { grep -vx state || true; } | tr '\n' ' ')"
rounds="${ROUNDS:-1}"
for r in $(seq 1 "$rounds"); do
for leg in $legs; do
  s="$leg.$r"
  cp "$work/$leg.toml" "$work/$s.toml"
  echo "== $s: $run_s s in real time, measured for $measure_s s" >&2
  ns="cb$leg$r"
  remote=()
  if [ "$leg" = remote ]; then
    remote=(--listen "tcp/127.0.0.1:$port" --remote ball-tracker)
  fi
  "$bin/anticipate" launch --domain "$domain" --namespace "$ns" --scenario "$work/$s.toml" \
    --out "$work/$s" --no-plots "${remote[@]}" > "$work/$s.log" 2>&1 &
  launcher=$!
  served=""
  if [ "$leg" = remote ]; then
    sleep 1
    ( "$bin/anticipate" serve ball-tracker --domain "${domain}b" --namespace "$ns" \
        --connect "tcp/127.0.0.1:$port" --out "$work/served" > "$work/served.log" 2>&1
      times > "$work/$s.served.times" ) &
    served=$!
  fi
  sleep 3
  "$bin/anticipate" latency --domain "$domain" --namespace "$ns" --duration "$measure_s" \
    --out "$work/$s.latency.json" > "$work/$s.latency.log" 2>&1 &
  latency=$!
  if [ "$leg" != state ]; then
    sleep 5
    "$bin/anticipate" tap frame --domain "$domain" --namespace "$ns" --count 300 > "$work/$s.frames.jsonl" || true
    "$bin/anticipate" tap measured --domain "$domain" --namespace "$ns" --count 300 > "$work/$s.measured.jsonl" || true
  fi
  wait "$latency"
  wait "$launcher"
  if [ -n "$served" ]; then wait "$served"; fi
done
done
LEGS="$legs" ROUNDS="$rounds" python3 - "$work" <<'PY'
import json, os, re, statistics, sys
w = sys.argv[1]
legs, rounds = os.environ["LEGS"].split(), int(os.environ["ROUNDS"])
run_s = float(os.environ.get("RUN_S", "100"))
def q(v, p):
    v = sorted(v); return v[min(len(v) - 1, int(p * len(v)))] if v else float("nan")
med = statistics.median
HOPS = ("world-simulator -> delayed-perception", "world-simulator -> ball-tracker", "ball-tracker -> delayed-perception",
        "delayed-perception -> adaptive-response", "adaptive-response -> anticipating-response", "anticipating-response -> world-simulator")
def one(s):
    """The figures of one run, by name."""
    lat = json.load(open(f"{w}/{s}.latency.json"))
    m = json.load(open(f"{w}/{s}/summary.json"))
    f = {"p50": lat["loop_latency"]["p50_us"], "p99": lat["loop_latency"]["p99_us"],
         "cpu": sum(p["cpu_percent"] for p in lat["processes"].values()),
         "misses": m["deadline_misses"]}
    c = m.get("deadline_miss_causes", {})
    f["world_late"], f["control_late"] = c.get("world_late", 0), c.get("control_late", 0)
    for p, v in lat["processes"].items():
        f["cpu " + p] = v["cpu_percent"]
    for h in HOPS:
        if h in lat["hops"]:
            f["hop " + h] = lat["hops"][h]["p50_us"]
    cam = m.get("camera") or {}
    if cam:
        f["frames"], f["not_found"] = cam["frames"], cam["ball_not_found"]
    if os.path.exists(f"{w}/{s}.frames.jsonl"):
        fr = [json.loads(l) for l in open(f"{w}/{s}.frames.jsonl") if l.strip()]
        me = [json.loads(l) for l in open(f"{w}/{s}.measured.jsonl") if l.strip()]
        render = [(x["published_ns"] - x["origin_ns"]) / 1e3 for x in fr]
        track = [(x["header"]["published_ns"] - x["header"]["received_ns"]) / 1e3 for x in me]
        f["render50"], f["render99"] = q(render, .5), q(render, .99)
        f["track50"], f["track99"] = q(track, .5), q(track, .99)
    if os.path.exists(f"{w}/{s}.served.times"):
        # bash's `times`: the subshell's own line, then its children's (serve
        # and, reaped by it, the tracker): user and system, as 1m2.345s.
        t = open(f"{w}/{s}.served.times").read().split("\n")[1].split()
        f["served"] = 100 * sum(float(a) * 60 + float(b) for a, b in (re.match(r"(\d+)m([\d.]+)s", x).groups() for x in t)) / run_s
    return f
runs = {leg: [one(f"{leg}.{r}") for r in range(1, rounds + 1)] for leg in legs}
# Each figure: the median over the rounds; the ratio: the median of each
# round's ratio to that round's state run.
rows = {leg: {k: med([f[k] for f in fs if k in f]) for k in set().union(*fs)} for leg, fs in runs.items()}
for leg in legs:
    rows[leg]["ratio"] = med([f["p50"] / s["p50"] for f, s in zip(runs[leg], runs["state"])])
names = {"state": "state (report's run, 100 Hz)", "vga": "camera 640 x 480 mono8, 100 Hz", "remote": "the same, the tracker on another host (zenoh, TCP loopback)", "hd": "camera 1920 x 1080 rgb8, 30 Hz",
         "asleep": "the VGA camera, the tracker asleep until notified (look_ahead_us = 0)"}
if rounds > 1:
    print(f"Medians of {rounds} rounds (the legs in turn in each); each round's loop p50 and ratio to its state run:")
    print()
    for leg in legs:
        print(f"- {leg}: " + ", ".join(f"{f['p50']:.0f} µs ({f['p50'] / s['p50']:.2f}x)" for f, s in zip(runs[leg], runs["state"])))
    print()
print("| pipeline | loop p50 µs | loop p99 µs | p50 / state's | CPU, all processes, % of one core | render p50 / p99 µs | track p50 / p99 µs | misses (world late, control late) | frames, ball not found |")
print("|---|---|---|---|---|---|---|---|---|")
for leg, r in rows.items():
    g = lambda k, d=0: f"{r[k]:.{d}f}" if k in r else "-"
    print(f"| {names[leg]} | {g('p50')} | {g('p99')} | {r['ratio']:.2f}x | {g('cpu', 1)} | {g('render50')} / {g('render99')} | {g('track50')} / {g('track99')} | "
          f"{g('misses')} ({g('world_late')}, {g('control_late')}) | {g('frames')}, {g('not_found')} |".replace("- / -", "-").replace("-, -", "-"))
print()
print("CPU by process, % of one core:")
print()
procs = sorted({k[4:] for r in rows.values() for k in r if k.startswith("cpu ")})
print("| pipeline | " + " | ".join(procs) + " |")
print("|---|" + "---|" * len(procs))
for leg, r in rows.items():
    print(f"| {leg} | " + " | ".join(f"{r['cpu ' + p]:.1f}" if "cpu " + p in r else "-" for p in procs) + " |")
print()
print("Each hop's p50 µs (published by the first to received by the second; with the camera the world's x(k) to the tracker holding the frame):")
print()
hops = [h for h in HOPS if any("hop " + h in r for r in rows.values())]
print("| pipeline | " + " | ".join(hops) + " |")
print("|---|" + "---|" * len(hops))
for leg, r in rows.items():
    print(f"| {leg} | " + " | ".join(f"{r['hop ' + h]:.0f}" if "hop " + h in r else "-" for h in hops) + " |")
if "remote" in rows:
    print()
    print(f"The serving side of `remote` (serve and its ball-tracker, the whole run): {rows['remote']['served']:.1f} % of one core.")
PY
