#!/usr/bin/env bash
# A frame's hop onto ROS 2, side by side in one sitting (issue #39): our
# `frame` (world-simulator's, real time) through `anticipate ros2` (DDS,
# RustDDS) to a plain rclpy subscriber (Fast DDS), from the frame's stamp
# (when the world published it) to the rclpy callback, against rclpy to
# rclpy (one talker, one listener, the same image size and rate). VGA
# mono8 and rgb8 at 30 and 100 Hz; best effort both ways. Every DDS process
# runs in a network namespace this script makes (loopback only); the
# pipeline outside it (iceoryx2's shared memory joins them). Needs root
# and deploy/ros2-env.sh's venv (made here). Prints a Markdown table.
#
#   deploy/ros2-bench.sh          # 600 images a row (after the first second)
#
# Knobs (environment): IMAGES (600), ONLY (out or in: one of the two
# tables, ROS 2 out and ROS 2 in).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
images="${IMAGES:-600}"
py="$(deploy/ros2-env.sh)"
net="antbench$$"
ip netns add "$net"
trap 'ip netns del "$net" 2>/dev/null; rm -rf "$work"' EXIT
ip -n "$net" link set lo up
inns() { ip netns exec "$net" env ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST "$@"; }
if [ "${ONLY:-out}" = out ]; then
echo "| path | image | rate | p50 ms | p99 ms | max ms | received of $images |"
echo "|---|---|---|---|---|---|---|"
for enc in mono8 rgb8; do
  for hz in 30 100; do
    secs=$(python3 -c "print(int($images / $hz) + 8)")
    # Ours: a real-time camera run at $hz, its frames through anticipate ros2.
    sed -e "s/^encoding = \"mono8\"/encoding = \"$enc\"/" deploy/scenarios/camera.toml > "$work/cam.toml"
    printf '[time]\nrate_hz = %s\nduration_s = %s\n' "$hz" "$((secs + 5))" >> "$work/cam.toml"
    ns="rb$$$enc$hz"
    "$bin/anticipate" launch --scenario "$work/cam.toml" --namespace "$ns" --no-plots --out "$work/run-$ns" > "$work/launch.log" 2>&1 &
    launcher=$!
    inns "$py" deploy/ros2_hop.py listen /anticipate/frame "$images" > "$work/ours.json" &
    listener=$!
    inns "$bin/anticipate" ros2 --namespace "$ns" > "$work/ros2.log" 2>&1 &
    tool=$!
    wait "$listener" || true
    kill "$tool" "$launcher" 2>/dev/null || true
    wait "$tool" "$launcher" 2>/dev/null || true
    # rclpy to rclpy, the same images.
    inns "$py" deploy/ros2_hop.py listen /hop/image "$images" > "$work/rclpy.json" &
    listener=$!
    inns "$py" deploy/ros2_hop.py talk /hop/image "$hz" 640 480 "$enc" "$secs" &
    talker=$!
    wait "$listener" || true
    kill "$talker" 2>/dev/null || true
    wait "$talker" 2>/dev/null || true
    for path in ours rclpy; do
      python3 - "$work/$path.json" "$path" "$enc" "$hz" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
name = {"ours": "our frame -> anticipate ros2 (RustDDS) -> rclpy", "rclpy": "rclpy -> rclpy (Fast DDS both ends)"}[sys.argv[2]]
f = lambda v: "-" if v is None else f"{v:.2f}"
print(f"| {name} | 640 x 480 {sys.argv[3]} | {sys.argv[4]} Hz | {f(r['p50_ms'])} | {f(r['p99_ms'])} | {f(r['max_ms'])} | {r['received']} |")
PY
    done
  done
done
fi

# ROS 2 in: a live camera's images (ros2_hop.py's talker, rclpy, stamped
# when published) into a live run (`launch --camera`, camera-source on
# RustDDS): camera-source's own count of each image's hop from its stamp to
# its frame sent into the loaned sample (DDS, its 0.5 ms look, the one copy),
# its CPU a frame, and the loop's p50 (a tick's origin to its control
# published, from `anticipate tap control`) against a simulated camera's
# run at the same rate (world-simulator renders the frame, no DDS).
[ "${ONLY:-in}" = in ] || exit 0
echo
echo "| ROS 2 in | image | rate | hop p50 ms | hop p99 ms | hop max ms | frames | source CPU a frame | loop p50 ms |"
echo "|---|---|---|---|---|---|---|---|---|"
# Every control of run $1 as JSON lines into $work/control.jsonl (tap
# refuses a run that is not there yet: it is asked again until it is).
tap_control() {
  : > "$work/control.jsonl"
  until "$bin/anticipate" tap control --namespace "$1" >> "$work/control.jsonl" 2>/dev/null; do
    sleep 0.1
  done
}
loop_p50() {
  python3 - "$1" <<'PY'
import json, sys
lat = sorted((j["header"]["published_ns"] - j["header"]["origin_ns"]) / 1e6
             for j in map(json.loads, open(sys.argv[1])) if j["header"]["origin_ns"])
print(f"{lat[len(lat) // 2]:.3f}" if lat else "-")
PY
}
for enc in mono8 rgb8; do
  for hz in 30 100; do
    secs=$(python3 -c "print(int($images / $hz) + 4)")
    sed -e "s/^encoding = \"mono8\"/encoding = \"$enc\"/" deploy/scenarios/camera.toml > "$work/live.toml"
    printf '[time]\nrate_hz = %s\nduration_s = %s\n' "$hz" "$secs" >> "$work/live.toml"
    ns="ri$$$enc$hz"
    inns "$bin/anticipate" launch --scenario "$work/live.toml" --namespace "$ns" --no-plots \
      --camera /hop/in --out "$work/live-$ns" > "$work/live.log" 2>&1 &
    launcher=$!
    tap_control "$ns" &
    tap=$!
    inns "$py" deploy/ros2_hop.py talk /hop/in "$hz" 640 480 "$enc" "$((secs + 3))" &
    talker=$!
    wait "$launcher" || { cat "$work/live.log" >&2; exit 1; }
    kill "$talker" "$tap" 2>/dev/null || true
    wait "$talker" "$tap" 2>/dev/null || true
    line="$(grep -h 'camera-source: .*hop from' "$work/live-$ns"/logs/* || true)"
    loop="$(loop_p50 "$work/control.jsonl")"
    python3 - "$line" "$enc" "$hz" "$loop" <<'PY'
import re, sys
line, enc, hz, loop = sys.argv[1:]
m = re.search(r"p50 ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms \((\d+) images\); CPU (\d+) us", line)
g = m.groups() if m else ("-",) * 5
print(f"| rclpy -> camera-source (RustDDS) -> frame | 640 x 480 {enc} | {hz} Hz | {g[0]} | {g[1]} | {g[2]} | {g[3]} | {g[4]} us | {loop} |")
PY
    # The simulated camera at the same rate: the loop's p50 only.
    ns="rs$$$enc$hz"
    "$bin/anticipate" launch --scenario "$work/live.toml" --namespace "$ns" --no-plots \
      --out "$work/sim-$ns" > "$work/sim.log" 2>&1 &
    launcher=$!
    tap_control "$ns" &
    tap=$!
    wait "$launcher" || { cat "$work/sim.log" >&2; exit 1; }
    kill "$tap" 2>/dev/null || true
    wait "$tap" 2>/dev/null || true
    echo "| world-simulator's rendered frame (no DDS) | 640 x 480 $enc | $hz Hz | - | - | - | - | - | $(loop_p50 "$work/control.jsonl") |"
  done
done
