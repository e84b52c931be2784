#!/usr/bin/env bash
# Deadline misses under load, with and without the real-time options: a
# real-time run of S seconds (default 120) at 100 Hz while two busy loops
# (`while :; do :; done`) keep both cores of a small machine busy, once as
# is and once with --rt-priority 80 --lock-memory (needs root or the limits).
#   deploy/rt-load.sh [SECONDS] [RATE_HZ]     (RT_LOAD_MODES="plain rt" by default)
set -euo pipefail
secs="${1:-120}"
rate="${2:-100}"
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
a="$bin/anticipate"
printf '[time]\nduration_s = %s\nrate_hz = %s\n' "$secs" "$rate" > "$work/s.toml"
for mode in ${RT_LOAD_MODES:-plain rt}; do
    extra=()
    [ "$mode" = rt ] && extra=(--rt-priority 80 --lock-memory)
    timeout $((secs + 20)) sh -c 'while :; do :; done' & b1=$!
    timeout $((secs + 20)) sh -c 'while :; do :; done' & b2=$!
    "$a" launch --namespace "rtload-$$-$mode" --scenario "$work/s.toml" --out "$work/$mode" --no-plots "${extra[@]}" > "$work/$mode.log" 2>&1 || true
    kill "$b1" "$b2" 2> /dev/null || true
    wait "$b1" "$b2" 2> /dev/null || true
    python3 - "$work/$mode/summary.json" "$mode" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
c = d["deadline_miss_causes"]
print(f"{sys.argv[2]:5}: {d['ticks']} ticks, {d['deadline_misses']} deadline misses "
      f"(world_late {c['world_late']}, control_late {c['control_late']}), "
      f"longest world stall {d['longest_world_stall_ms']:.0f} ms, samples lost {d['samples_lost']}")
PY
done
