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
# Knobs (environment): RUN_S (100), MEASURE_S (90). Needs python3 for the
# table only.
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
port="$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
for s in state vga remote hd; do
  echo "== $s: $run_s s in real time, measured for $measure_s s" >&2
  ns="cb$s"
  remote=()
  if [ "$s" = remote ]; then
    remote=(--listen "tcp/127.0.0.1:$port" --remote ball-tracker)
  fi
  "$bin/anticipate" launch --domain "$domain" --namespace "$ns" --scenario "$work/$s.toml" \
    --out "$work/$s" --no-plots "${remote[@]}" > "$work/$s.log" 2>&1 &
  launcher=$!
  served=""
  if [ "$s" = remote ]; then
    sleep 1
    ( "$bin/anticipate" serve ball-tracker --domain "${domain}b" --namespace "$ns" \
        --connect "tcp/127.0.0.1:$port" --out "$work/served" > "$work/served.log" 2>&1
      times > "$work/served.times" ) &
    served=$!
  fi
  sleep 3
  "$bin/anticipate" latency --domain "$domain" --namespace "$ns" --duration "$measure_s" \
    --out "$work/$s.latency.json" > "$work/$s.latency.log" 2>&1 &
  latency=$!
  if [ "$s" != state ]; then
    sleep 5
    "$bin/anticipate" tap frame --domain "$domain" --namespace "$ns" --count 300 > "$work/$s.frames.jsonl" || true
    "$bin/anticipate" tap measured --domain "$domain" --namespace "$ns" --count 300 > "$work/$s.measured.jsonl" || true
  fi
  wait "$latency"
  wait "$launcher"
  if [ -n "$served" ]; then wait "$served"; fi
done
python3 - "$work" <<'PY'
import json, os, statistics, sys
w = sys.argv[1]
def q(v, p):
    v = sorted(v); return v[min(len(v) - 1, int(p * len(v)))] if v else float("nan")
rows = {}
for s in ("state", "vga", "remote", "hd"):
    lat = json.load(open(f"{w}/{s}.latency.json"))
    summ = json.load(open(f"{w}/{s}/summary.json"))
    r = {"lat": lat, "summ": summ}
    if os.path.exists(f"{w}/{s}.frames.jsonl"):
        fr = [json.loads(l) for l in open(f"{w}/{s}.frames.jsonl") if l.strip()]
        me = [json.loads(l) for l in open(f"{w}/{s}.measured.jsonl") if l.strip()]
        r["render"] = [(f["published_ns"] - f["origin_ns"]) / 1e3 for f in fr]
        r["track"] = [(m["header"]["published_ns"] - m["header"]["received_ns"]) / 1e3 for m in me]
    rows[s] = r
base = rows["state"]["lat"]["loop_latency"]["p50_us"]
names = {"state": "state (report's run, 100 Hz)", "vga": "camera 640 x 480 mono8, 100 Hz", "remote": "the same, the tracker on another host (zenoh, TCP loopback)", "hd": "camera 1920 x 1080 rgb8, 30 Hz"}
print("| pipeline | loop p50 µs | loop p99 µs | p50 / state's | CPU, all processes, % of one core | render p50 / p99 µs | track p50 / p99 µs | misses (world late, control late) | frames, ball not found |")
print("|---|---|---|---|---|---|---|---|---|")
for s, r in rows.items():
    l, m = r["lat"]["loop_latency"], r["summ"]
    cpu = sum(p["cpu_percent"] for p in r["lat"]["processes"].values())
    rend = f"{q(r['render'], .5):.0f} / {q(r['render'], .99):.0f}" if "render" in r else "-"
    trk = f"{q(r['track'], .5):.0f} / {q(r['track'], .99):.0f}" if "track" in r else "-"
    c = m.get("deadline_miss_causes", {})
    cam = m.get("camera") or {}
    frames = f"{cam.get('frames', '-')}, {cam.get('ball_not_found', '-')}" if cam else "-"
    print(f"| {names[s]} | {l['p50_us']:.0f} | {l['p99_us']:.0f} | {l['p50_us'] / base:.2f}x | {cpu:.1f} | {rend} | {trk} | {m['deadline_misses']} ({c.get('world_late', 0)}, {c.get('control_late', 0)}) | {frames} |")
print()
print("CPU by process, % of one core:")
print()
procs = sorted({p for r in rows.values() for p in r["lat"]["processes"]})
print("| pipeline | " + " | ".join(procs) + " |")
print("|---|" + "---|" * len(procs))
for s, r in rows.items():
    ps = r["lat"]["processes"]
    print(f"| {s} | " + " | ".join(f"{ps[p]['cpu_percent']:.1f}" if p in ps else "-" for p in procs) + " |")
print()
print("Each hop's p50 µs (published by the first to received by the second; with the camera the world's x(k) to the tracker holding the frame):")
print()
hops = [h for h in ("world-simulator -> delayed-perception", "world-simulator -> ball-tracker", "ball-tracker -> delayed-perception",
                    "delayed-perception -> adaptive-response", "adaptive-response -> anticipating-response", "anticipating-response -> world-simulator")
        if any(h in r["lat"]["hops"] for r in rows.values())]
print("| pipeline | " + " | ".join(hops) + " |")
print("|---|" + "---|" * len(hops))
for s, r in rows.items():
    hs = r["lat"]["hops"]
    print(f"| {s} | " + " | ".join(f"{hs[h]['p50_us']:.0f}" if h in hs else "-" for h in hops) + " |")
# bash's `times`: the subshell's own line, then its children's (serve and,
# reaped by it, the tracker): user and system, as 1m2.345s.
import re
t = open(f"{w}/served.times").read().split("\n")[1].split()
secs = sum(float(m[0]) * 60 + float(m[1]) for m in (re.match(r"(\d+)m([\d.]+)s", x).groups() for x in t))
run_s = float(os.environ.get("RUN_S", "100"))
print()
print(f"The serving side of `remote` (serve and its ball-tracker, the whole run): {100 * secs / run_s:.1f} % of one core.")
PY
