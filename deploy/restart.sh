#!/usr/bin/env bash
# Measures `launch --restart` on this machine and prints the figures (a
# sitting for docs/benchmarks-history.md; its results go into
# BENCHMARKS.md by hand):
#  - real time: a 6 s scenario at 100 Hz; each service in turn is killed
#    (kill -9, from outside) 2 s into the run; reports when its output was
#    back (recovery_ms from summary.json), deadline misses and rows lost;
#  - lock-step: the default scenario; each service in turn crashes itself at
#    tick 5000 (ANTICIPATE_FAULT); checks trace.csv against `simulate` byte for
#    byte and reports the run time next to an uninterrupted lock-step run.
#
#   deploy/restart.sh
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
services="world-simulator delayed-perception adaptive-response anticipating-response event-detector"
cat > "$work/short.toml" <<TOML
[time]
duration_s = 6.0
[world]
segments = [ { slope_deg = 15.0, duration_s = 4.0 }, { slope_deg = 30.0 } ]
[perception]
delay_ticks = 20
[response]
learning_rate = 5.0
[detector]
window_s = 1.0
TOML
field() { python3 -c "import json,sys; s=json.load(open(sys.argv[1])); print(eval(sys.argv[2]))" "$@"; }

report="$work/report.md"
{
  echo
  echo "## Restarts (\`deploy/restart.sh\`, $(date -u +%Y-%m-%d), $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs))"
  echo
  echo "Real time, 6 s at 100 Hz, the service killed with \`kill -9\` 2 s in:"
  echo
  echo "| service | died at tick | resumed from | output back after (ms) | deadline misses | rows incomplete |"
  echo "|---|---|---|---|---|---|"
} > "$report"
for s in $services; do
  ns="rst$$${s:0:3}"
  "$bin/anticipate" launch --restart --namespace "$ns" --scenario "$work/short.toml" --out "$work/rt-$s" --no-plots > "$work/rt-$s.txt" 2>&1 &
  lp=$!
  sleep 2
  pkill -9 -f "$s --namespace $ns " || true
  wait "$lp"
  sum="$work/rt-$s/summary.json"
  echo "| $s | $(field "$sum" "s['restarts'][0]['died_at_tick']") | $(field "$sum" "s['restarts'][0]['resumed_from_tick']") | $(field "$sum" "round(s['restarts'][0]['recovery_ms'] or -1)") | $(field "$sum" "s['deadline_misses']") | $(field "$sum" "s['rows_incomplete']") |" >> "$report"
done

"$bin/anticipate" simulate --out "$work/sim" --no-plots > /dev/null
# Uninterrupted lock-step runs without and with --restart (checkpoints and
# history cost), alternated, 5 each; medians.
for i in 1 2 3 4 5; do
  "$bin/anticipate" launch --lockstep --namespace "rst$$" --out "$work/ls" --no-plots > /dev/null 2>&1
  field "$work/ls/timing.json" "s['run_ms']" >> "$work/plain.txt"
  "$bin/anticipate" launch --lockstep --restart --namespace "rst$$" --out "$work/lr" --no-plots > /dev/null 2>&1
  field "$work/lr/timing.json" "s['run_ms']" >> "$work/restartable.txt"
done
median() { sort -g "$1" | awk '{v[NR] = $1} END {printf "%.1f", v[int((NR + 1) / 2)]}'; }
plain="$(median "$work/plain.txt")"
restartable="$(median "$work/restartable.txt")"
{
  echo
  echo "Lock-step, the default scenario (10,000 ticks): uninterrupted, median of 5 alternated runs: $plain ms without \`--restart\`, $restartable ms with it (checkpoints once per batch when 32 ticks have passed, history kept). With the service crashing itself at tick 5000:"
  echo
  echo "| service | resumed from | trace.csv == simulate's | run (ms) |"
  echo "|---|---|---|---|"
} >> "$report"
for s in $services; do
  ANTICIPATE_FAULT="$s@5000" "$bin/anticipate" launch --lockstep --restart --namespace "rst$$" --out "$work/ls-$s" --no-plots > /dev/null 2>&1
  same=no
  cmp -s "$work/sim/trace.csv" "$work/ls-$s/trace.csv" && same=yes
  echo "| $s | $(field "$work/ls-$s/summary.json" "s['restarts'][0]['resumed_from_tick']") | $same | $(field "$work/ls-$s/timing.json" "round(s['run_ms'], 1)") |" >> "$report"
done
cat "$report"
