#!/usr/bin/env bash
# Seeds fuzz/corpus/<target>/ with real inputs: a real lock-step run with a
# small camera, recorded by `anticipate record` (the file, its samples as
# the link carries them, its frames as shared memory holds them, its facts
# as a launcher answers them), the checkpoint files of a real `--restart`
# run, the scenarios we ship, the ranges the docs give `sweep --set`, and
# the messages our page and Foxglove send the view. Run it once after a
# change to a sample's layout; `fuzz/run.sh` fuzzes from these seeds.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
corpus=fuzz/corpus
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cargo build -q --workspace --bins
cargo build -q -p anticipate-fuzz --example seeds
bin=target/debug
seeds=target/debug/examples/seeds
ns=seeds$$

# A short lock-step run of the report's drive through a 48 x 32 camera (the
# fuzz target `frame` tracks frames of that camera), recorded losslessly.
cat > "$tmp/camera.toml" <<'TOML'
[time]
duration_s = 0.3
[perception]
delay_ticks = 5
[camera]
width = 48
height = 32
encoding = "mono8"
metres_per_pixel = 0.1
ball_radius_m = 0.3
TOML
cat > "$tmp/state.toml" <<'TOML'
[time]
duration_s = 0.3
[perception]
delay_ticks = 5
TOML
for run in camera state; do
    "$bin/anticipate" launch --lockstep --wait-for-tools 1 --no-plots --namespace "$ns-$run" \
        --scenario "$tmp/$run.toml" --out "$tmp/$run" > /dev/null &
    launcher=$!
    "$bin/anticipate" record --namespace "$ns-$run" --lossless --wait-s 20 --out "$tmp/$run.mcap" 2> /dev/null
    wait "$launcher"
    "$seeds" recording "$tmp/$run.mcap" "$corpus"
done
# The state run again in small zstd and lz4 chunks of another writer (PyPI's
# mcap), for the decoders every build has (anticipate-recording's chunks.rs).
py="$(deploy/python-env.sh)"
for c in zstd lz4; do
    "$py" tests/support/recompress.py "$corpus/recording/state.mcap" "$corpus/recording/state-$c.mcap" "$c" 4096 > /dev/null
done
# The camera run as rosbag2 files (CDR, PyPI's mcap-ros2-support; the fuzz
# target `bag`; its first byte 1 asks for the control topic): in zstd, lz4
# and plain chunks, and with a frame of an unknown encoding.
ros2py="$(deploy/ros2-env.sh)"
mkdir -p "$corpus/bag"
for c in zstd lz4 none; do
    "$ros2py" tests/support/ros2_bag.py "$tmp/camera.mcap" "$ns-camera" "$tmp/bag-$c.mcap" --compression "$c" --frames 6 > /dev/null
    { printf '\001'; cat "$tmp/bag-$c.mcap"; } > "$corpus/bag/camera-$c"
done
"$ros2py" tests/support/ros2_bag.py "$tmp/camera.mcap" "$ns-camera" "$tmp/bag-enc.mcap" --compression none --frames 6 --break encoding > /dev/null
{ printf '\000'; cat "$tmp/bag-enc.mcap"; } > "$corpus/bag/camera-yuv422"

# A real-time run with --restart: its checkpoint files, taken while it runs.
printf '[time]\nduration_s = 4.0\n' > "$tmp/restart.toml"
"$bin/anticipate" launch --restart --no-plots --namespace "$ns-r" --scenario "$tmp/restart.toml" \
    --out "$tmp/restart" > /dev/null 2>&1 &
launcher=$!
sleep 3
mkdir -p "$tmp/ckpt"
cp /dev/shm/anticipate-*-"$ns-r"/*.ckpt "$tmp/ckpt/"
wait "$launcher"
"$seeds" checkpoints "$tmp/ckpt" "$corpus"

mkdir -p "$corpus/scenario" "$corpus/sweep_set" "$corpus/view_client"
cp deploy/scenarios/*.toml "$corpus/scenario/"
cp "$tmp/camera.toml" "$corpus/scenario/small-camera.toml"
# The ranges of README.md and docs/guide.md.
printf 'perception.delay_ticks=5:200:5' > "$corpus/sweep_set/delay"
printf 'response.learning_rate=0.5:8:0.5' > "$corpus/sweep_set/learning-rate"
printf 'controller.kp=0.1:2:0.1' > "$corpus/sweep_set/kp"
# What our page (page.html) and Foxglove send: subscribe, unsubscribe, and
# the ops of Foxglove's other capabilities, which the view ignores.
cat > "$corpus/view_client/page" <<'JSONL'
{"op":"subscribe","subscriptions":[{"id":1,"channelId":1},{"id":2,"channelId":2},{"id":3,"channelId":7}]}
{"op":"unsubscribe","subscriptionIds":[2]}
JSONL
cat > "$corpus/view_client/foxglove" <<'JSONL'
{"op":"subscribe","subscriptions":[{"id":0,"channelId":1}]}
{"op":"advertise","channels":[{"id":1,"topic":"/cmd","encoding":"json","schemaName":"x"}]}
{"op":"getParameters","parameterNames":[],"id":"a"}
{"op":"subscribeConnectionGraph"}
{"op":"unsubscribe","subscriptionIds":[0]}
JSONL
for t in "$corpus"/*/; do
    printf '%-14s %4d inputs, %8d bytes\n' "$(basename "$t")" "$(ls "$t" | wc -l)" "$(cat "$t"/* | wc -c)"
done
