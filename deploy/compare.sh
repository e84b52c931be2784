#!/usr/bin/env bash
# A refactor's proof, in one sitting: the binaries of another build (BEFORE,
# e.g. a copy of target/release made on the old commit) against this
# checkout's. Traces must be byte-identical (simulate and lock-step, on the
# paper scenario and on a noisy peak-ratio one); the figures bench.sh
# reports for lock-step throughput, the real-time loop against the bare ring
# and the cost at rest are measured alternately (before, after, before, ...)
# and printed side by side with their ratio.
#
#   cp -r target/release /tmp/before   # on the old commit, after cargo build --release
#   deploy/compare.sh /tmp/before
#
# Knobs: COMPARE_REPS (5 lock-step runs each), COMPARE_RT_REPS (3 real-time
# runs each), COMPARE_LATENCY_S (20 s of real time per run, twice: the ring
# baseline runs as long again). Real-time figures are medians over the runs:
# this VM's own noise moves them by 20 to 30 % from one run to the next.
set -euo pipefail
before="${1:?usage: deploy/compare.sh BEFORE_BIN_DIR}"
[ -x "$before/anticipate" ] || { echo "no anticipate binary in $before" >&2; exit 2; }
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
after="$bin"
reps="${COMPARE_REPS:-5}"
lat_s="${COMPARE_LATENCY_S:-20}"
rt_reps="${COMPARE_RT_REPS:-3}"
ns="cmp$$"

json() { python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(eval(sys.argv[2], {}, {'d': d}))" "$@"; }
median() { python3 -c "import sys,statistics; print(f'{statistics.median(float(x) for x in sys.argv[1:]):.2f}')" "$@"; }

printf '[perception]\nnoise_std = 0.02\nseed = 7\n[detector]\nmethod = "peak-ratio"\n' > "$work/noisy.toml"
echo "== traces" >&2
for scen in "" "--scenario $work/noisy.toml"; do
  for side in before after; do
    b="$before"; [ $side = after ] && b="$after"
    # shellcheck disable=SC2086
    "$b/anticipate" simulate $scen --no-plots --out "$work/$side-sim" > /dev/null
    # shellcheck disable=SC2086
    "$b/anticipate" launch --lockstep $scen --namespace "$ns" --no-plots --out "$work/$side-ls" > /dev/null 2>&1
    cmp -s "$work/$side-sim/trace.csv" "$work/$side-ls/trace.csv" \
      || { echo "$side: lock-step trace differs from simulate's ($scen)" >&2; exit 1; }
  done
  cmp -s "$work/before-sim/trace.csv" "$work/after-sim/trace.csv" \
    || { echo "traces differ between the builds (${scen:-paper scenario})" >&2; exit 1; }
  echo "${scen:-paper scenario}: byte-identical, sha256 $(sha256sum < "$work/after-sim/trace.csv" | cut -c1-16)" >&2
done

echo "== lock-step, 10,000 ticks ($reps x each, alternating)" >&2
lb=(); la=(); rb=(); ra=()
for i in $(seq "$reps"); do
  "$before/anticipate" launch --lockstep --namespace "$ns" --no-plots --out "$work/ls" > /dev/null 2>&1
  lb+=("$(json "$work/ls/timing.json" "d['run_ms']")")
  "$after/anticipate" launch --lockstep --namespace "$ns" --no-plots --out "$work/ls" > /dev/null 2>&1
  la+=("$(json "$work/ls/timing.json" "d['run_ms']")")
  # With --restart: checkpoints and the publishers' history on.
  "$before/anticipate" launch --lockstep --restart --namespace "$ns" --no-plots --out "$work/ls" > /dev/null 2>&1
  rb+=("$(json "$work/ls/timing.json" "d['run_ms']")")
  "$after/anticipate" launch --lockstep --restart --namespace "$ns" --no-plots --out "$work/ls" > /dev/null 2>&1
  ra+=("$(json "$work/ls/timing.json" "d['run_ms']")")
done

echo "== real time, $rt_reps x ${lat_s} s each with the ring baseline, alternating" >&2
printf '[time]\nduration_s = %s.0\n' "$((lat_s + 3))" > "$work/lat.toml"
for i in $(seq "$rt_reps"); do
  for side in before after; do
    b="$before"; [ $side = after ] && b="$after"
    "$b/anticipate" launch --namespace "$ns" --scenario "$work/lat.toml" --no-plots --out "$work/rt" > /dev/null 2>&1 &
    pid=$!
    sleep 1
    "$b/anticipate" latency --namespace "$ns" --duration "$lat_s" --baseline --out "$work/$side-lat-$i.json" > /dev/null
    wait "$pid" || true
  done
done

python3 - "$work" "$rt_reps" "$(median "${lb[@]}")" "$(median "${la[@]}")" "$(median "${rb[@]}")" "$(median "${ra[@]}")" <<'PY'
import json, statistics, sys
work, n = sys.argv[1], int(sys.argv[2])
lb, la, rb, ra = map(float, sys.argv[3:7])
runs = {s: [json.load(open(f"{work}/{s}-lat-{i}.json")) for i in range(1, n + 1)] for s in ("before", "after")}
med = lambda side, f: statistics.median(f(d) for d in runs[side])
cpu = lambda d: sum(p["cpu_percent"] for p in d["processes"].values())
figures = [
    ("real-time control loop p50 (us)", lambda d: d["loop_latency"]["p50_us"]),
    ("real-time control loop p99 (us)", lambda d: d["loop_latency"]["p99_us"]),
    ("bare ring p50 in the same run (us)", lambda d: d["baseline"]["p50_us"]),
    ("loop p50 / ring p50", lambda d: d["ratio_to_baseline"][0]),
    ("five services, CPU (% of one core)", cpu),
    ("deadline misses", lambda d: d["deadline_misses"]),
]
rows = [("lock-step 10k ticks, median run (ms)", lb, la), ("the same with --restart (ms)", rb, ra)]
rows += [(f"{name}, median of {n}", med("before", f), med("after", f)) for name, f in figures]
print("| measured | before | after | after / before |\n|---|---|---|---|")
for name, x, y in rows:
    r = f"{y / x:.2f}" if x else "-"
    print(f"| {name} | {x:.2f} | {y:.2f} | {r} |")
PY
