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
# Knobs (environment): IMAGES (600).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
images="${IMAGES:-600}"
py="$(deploy/ros2-env.sh)"
net="antbench$$"
ip netns add "$net"
trap 'ip netns del "$net" 2>/dev/null; rm -rf "$work"' EXIT
ip -n "$net" link set lo up
inns() { ip netns exec "$net" env ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST "$@"; }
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
