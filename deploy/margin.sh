#!/usr/bin/env bash
# The cost of a lock-step tick at the margin, for one or more builds' binary
# folders side by side: (the run of 100,000 ticks - the run of 10,000) /
# 90,000, each run's `run_ms` from timing.json (the world's first tick to
# the last row; start-up and writing excluded), ROUNDS rounds (default 3)
# alternated between the folders, each round printed and the medians last.
# Each trace is checked against the first folder's of the same length.
#
#   deploy/margin.sh target/launch target/release
set -euo pipefail
[ $# -gt 0 ] || { echo "usage: deploy/margin.sh BIN_DIR [BIN_DIR ...]" >&2; exit 2; }
for b in "$@"; do
    [ -x "$b/anticipate" ] || { echo "deploy/margin.sh: no anticipate binary in $b" >&2; exit 2; }
done
rounds="${ROUNDS:-3}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
printf '[time]\nduration_s = 1000.0\n' > "$work/long.toml"
run_ms() { python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['run_ms'])" "$1/timing.json"; }
declare -A all
for r in $(seq "$rounds"); do
    for b in "$@"; do
        "$b/anticipate" launch --lockstep --no-plots --namespace "mg$$" --out "$work/s" > /dev/null 2>&1
        "$b/anticipate" launch --lockstep --no-plots --namespace "mg$$" --scenario "$work/long.toml" --out "$work/l" > /dev/null 2>&1
        for len in s l; do
            if [ -f "$work/first-$len.csv" ]; then
                cmp -s "$work/first-$len.csv" "$work/$len/trace.csv" || { echo "deploy/margin.sh: $b's trace differs" >&2; exit 1; }
            else
                cp "$work/$len/trace.csv" "$work/first-$len.csv"
            fi
        done
        us=$(python3 -c "print(f'{($(run_ms "$work/l") - $(run_ms "$work/s")) / 90:.2f}')")
        all[$b]="${all[$b]:-} $us"
        echo "round $r: $b: $us µs a tick (10,000 ticks $(run_ms "$work/s" | cut -d. -f1) ms, 100,000 ticks $(run_ms "$work/l" | cut -d. -f1) ms)"
    done
done
for b in "$@"; do
    echo "$b: median $(python3 -c "import statistics,sys; print(f'{statistics.median(float(x) for x in sys.argv[1:]):.2f}')" ${all[$b]}) µs a tick"
done
