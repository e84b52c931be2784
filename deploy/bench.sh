#!/usr/bin/env bash
# Whole-process benchmarks of the pipeline against its baselines, run side by
# side and alternated (A B C A B C ...), reported as medians and ratios.
# Writes a sitting's report (machine, commands, tables) to target/bench.md;
# its figures go into BENCHMARKS.md by hand, the sitting into
# docs/benchmarks-history.md. Run with:
#
#   deploy/bench.sh
#
# Knobs (environment): BENCH_REPS (5), BENCH_LATENCY_S (60; the issue's
# target is stated for 600), BENCH_RATE_S (10), BENCH_OUT (target/bench.md;
# the latency JSON is written beside it).
# Needs python3 for the statistics (medians, percent) only.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
reps="${BENCH_REPS:-5}"
lat_s="${BENCH_LATENCY_S:-60}"
rate_s="${BENCH_RATE_S:-10}"
out_md="${BENCH_OUT:-target/bench.md}"
# The latency JSON goes beside the report.
lat_json="${out_md%.md}.latency.json"
mkdir -p "$(dirname "$out_md")"
ns="bench$$"

json() { python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(eval(sys.argv[2], {}, {'d': d}))" "$@"; }
median() { python3 -c "import sys,statistics; v=[float(x) for x in sys.argv[1:]]; print(f'{statistics.median(v):.2f}')" "$@"; }
scen() { # name, toml text -> path
  printf '%s\n' "$2" > "$work/$1.toml"; echo "$work/$1.toml"; }

echo "== lock-step throughput ($reps x, alternating)" >&2
sim=(); pipe=(); conn=(); wr=(); simwr=(); ring=()
for i in $(seq "$reps"); do
  "$bin/anticipate" simulate --out "$work/sim" --no-plots > /dev/null
  sim+=("$(json "$work/sim/timing.json" "d['run_ms']")"); simwr+=("$(json "$work/sim/timing.json" "d['write_ms']")")
  "$bin/anticipate" launch --lockstep --namespace "$ns" --out "$work/ls" --no-plots > /dev/null 2>&1
  cmp -s "$work/sim/trace.csv" "$work/ls/trace.csv" || { echo "lock-step trace differs from simulate's" >&2; exit 1; }
  pipe+=("$(json "$work/ls/timing.json" "d['run_ms']")"); conn+=("$(json "$work/ls/timing.json" "d['connect_ms']")")
  wr+=("$(json "$work/ls/timing.json" "d['write_ms']")")
  "$bin/anticipate" ring --processes 5 --lockstep --ticks 10000 > "$work/ring.json"
  ring+=("$(json "$work/ring.json" "d['elapsed_ms']")")
done
m_sim=$(median "${sim[@]}"); m_pipe=$(median "${pipe[@]}"); m_ring=$(median "${ring[@]}")
m_conn=$(median "${conn[@]}"); m_wr=$(median "${wr[@]}"); m_simwr=$(median "${simwr[@]}")
ratio() { python3 -c "import sys; print(f'{float(sys.argv[1])/float(sys.argv[2]):.2f}')" "$1" "$2"; }

echo "== shutdown on SIGTERM ($reps x)" >&2
long=$(scen long "[time]
duration_s = 1000.0")
stops=()
for i in $(seq "$reps"); do
  "$bin/anticipate" launch --namespace "$ns" --scenario "$long" --out "$work/stop" --no-plots > /dev/null 2>&1 &
  pid=$!
  sleep 1
  t0=$(date +%s%N); kill -TERM "$pid"; wait "$pid" || true; t1=$(date +%s%N)
  stops+=("$(python3 -c "print(($t1-$t0)/1e6)")")
done
m_stop=$(median "${stops[@]}")

echo "== scaling: ticks" >&2
tick_rows=""
for d in 100 1000 10000; do
  s=$(scen "t$d" "[time]
duration_s = $d.0")
  v=()
  for i in 1 2 3; do
    "$bin/anticipate" launch --lockstep --namespace "$ns" --scenario "$s" --out "$work/t" --no-plots > /dev/null 2>&1
    v+=("$(json "$work/t/timing.json" "d['run_ms']")")
  done
  m=$(median "${v[@]}"); ticks=$((d * 100))
  tick_rows+="| $ticks | $m | $(python3 -c "print(f'{$ticks/($m/1e3):,.0f}')") |"$'\n'
done

echo "== scaling: delay" >&2
delay_rows=""
for dl in 1 10 65 200 500; do
  s=$(scen "d$dl" "[perception]
delay_ticks = $dl")
  v=()
  for i in 1 2 3; do
    "$bin/anticipate" launch --lockstep --namespace "$ns" --scenario "$s" --out "$work/d" --no-plots > /dev/null 2>&1
    v+=("$(json "$work/d/timing.json" "d['run_ms']")")
  done
  delay_rows+="| $dl | $(median "${v[@]}") |"$'\n'
done

echo "== real-time latency (${lat_s} s + baseline)" >&2
lat=$(scen lat "[time]
duration_s = $((lat_s + 3)).0")
"$bin/anticipate" launch --namespace "$ns" --scenario "$lat" --out "$work/lat" --no-plots > /dev/null 2>&1 &
lpid=$!
sleep 1
"$bin/anticipate" latency --namespace "$ns" --duration "$lat_s" --baseline --out "$work/latency.json" > "$work/latency.txt"
wait "$lpid" || true
cp "$work/latency.json" "$lat_json"

echo "== scaling: attached taps" >&2
tap_rows=""
for n in 0 1 4 8; do
  s=$(scen "tap$n" "[time]
duration_s = 13.0")
  "$bin/anticipate" launch --namespace "$ns" --scenario "$s" --out "$work/tap" --no-plots > /dev/null 2>&1 &
  lp=$!
  sleep 1
  taps=()
  for j in $(seq "$n"); do "$bin/anticipate" tap drive --namespace "$ns" > /dev/null & taps+=($!); done
  "$bin/anticipate" latency --namespace "$ns" --duration 10 --out "$work/tap.json" > /dev/null
  for t in "${taps[@]}"; do kill "$t" 2> /dev/null || true; done
  wait "$lp" || true
  tap_rows+="| $n | $(json "$work/tap.json" "round(d['hops']['world-simulator -> delayed-perception']['p50_us'],1)") | $(json "$work/tap.json" "round(d['loop_latency']['p50_us'],1)") | $(json "$work/tap.json" "round(d['loop_latency']['p99_us'],1)") |"$'\n'
done

echo "== scaling: rate (${rate_s} s each)" >&2
rate_rows=""
for r in 100 1000 2000 5000 10000; do
  s=$(scen "r$r" "[time]
rate_hz = $r.0
duration_s = $rate_s.0
[perception]
delay_ticks = $((r * 65 / 100))
[detector]
window_s = 1.0")
  "$bin/anticipate" launch --namespace "$ns" --scenario "$s" --out "$work/rate" --no-plots > /dev/null 2>&1 || true
  ticks=$(json "$work/rate/summary.json" "d['ticks']"); miss=$(json "$work/rate/summary.json" "d['deadline_misses']")
  lost=$(json "$work/rate/summary.json" "d['samples_lost']")
  rate_rows+="| $r | $ticks | $miss | $(python3 -c "print(f'{100*$miss/max($ticks,1):.3f}')") | $lost |"$'\n'
done

echo "== pure model (criterion)" >&2
cargo bench --quiet -p anticipate-model --bench model -- --noplot > "$work/criterion.txt" 2>&1 || true
crit_table=$(python3 - "$work/criterion.txt" <<'PY'
import re, sys
text = open(sys.argv[1]).read()
print("| benchmark | median |\n|---|---|")
for m in re.finditer(r"^(\S.*?)\s*\n?\s*time:\s+\[\S+ \S+ (\S+ \S+) \S+ \S+\]", text, re.M):
    print(f"| {m.group(1).strip()} | {m.group(2)} |")
PY
)

cpu_model=$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //')
lat_table=$(python3 - "$work/latency.json" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
rows = [("control loop, x(k) out to u(k) in the world", d["loop_latency"])]
rows += [(k, v) for k, v in d["hops"].items()]
rows += [("tick period jitter", d["tick_jitter"])]
if d.get("baseline"):
    rows += [("baseline: bare 4-process ring, round trip", d["baseline"])]
print("| measured (µs) | count | min | p50 | p90 | p99 | p99.9 | max |")
print("|---|---|---|---|---|---|---|---|")
for name, s in rows:
    print(f"| {name} | {s['count']} | {s['min_us']:.1f} | {s['p50_us']:.1f} | {s['p90_us']:.1f} | {s['p99_us']:.1f} | {s['p999_us']:.1f} | {s['max_us']:.1f} |")
r = d.get("ratio_to_baseline")
if r:
    print(f"\nControl loop over the bare ring: p50 **{r[0]:.2f}x**, p99 **{r[1]:.2f}x**. Deadline misses: {d['deadline_misses']}; ticks missing in the pipeline: {d['ticks_missing_in_pipeline']}.")
print("\n| service | CPU (% of one core) | peak RSS (KiB) |\n|---|---|---|")
tot = 0
for n, p in d["processes"].items():
    tot += p["cpu_percent"]
    print(f"| {n} | {p['cpu_percent']:.2f} | {p['peak_rss_kib']} |")
print(f"| **all five** | **{tot:.2f}** | |")
PY
)

cat > "$out_md" <<MD
# Benchmarks

Regenerate with \`deploy/bench.sh\` (whole-process figures below) and
\`cargo bench -p anticipate-model --bench model\` (the pure model). Medians of
$reps alternated runs unless stated; ratios are of medians measured in the
same run of the script.

Machine: $(nproc) cores, $cpu_model, kernel $(uname -r), $(date -u +%Y-%m-%d).

## 1. Lock-step throughput: the report's 10,000-tick run

From the world's first tick until the last row is collected (process start
and output writing excluded and reported separately). Traces were checked
byte-identical to \`anticipate simulate\` on every run.

| what | median (ms) | target |
|---|---|---|
| in-process loop (\`anticipate simulate\`) | $m_sim | |
| five-process lock-step pipeline | $m_pipe | <= 50 |
| bare 5-process iceoryx2 ring, one wake-up per process per tick | $m_ring | |
| pipeline start until all five connected | $m_conn | <= 500 |
| writing trace.csv + summary.json (pipeline) | $m_wr | |
| writing trace.csv + summary.json (simulate) | $m_simwr | |
| SIGTERM to the launcher until it has exited | $m_stop | <= 500 |

Pipeline / in-process: **$(ratio "$m_pipe" "$m_sim")x**. Pipeline / bare ring:
**$(ratio "$m_pipe" "$m_ring")x** (the pipeline batches about \`delay_ticks\`
ticks per wake-up, the ring wakes every process every tick).

## 2. Real-time latency at 100 Hz ($lat_s s, \`anticipate latency --baseline\`)

$lat_table

Targets: loop p50 within 1.5x of the ring, p99 <= 100 µs, zero deadline
misses, all five services together <= 2 % of one core, peak RSS <= 16 MiB each.
The full JSON is \`$lat_json\`.

## 3. The pure model (\`cargo bench -p anticipate-model --bench model\`)

$crit_table

## 4. How cost grows

Ticks (lock-step, median of 3):

| ticks | run (ms) | ticks/s |
|---|---|---|
$tick_rows
Perception delay (lock-step, 10,000 ticks, median of 3): the world may run
\`delay_ticks\` ticks ahead, so the batches grow with the delay.

| delay_ticks | run (ms) |
|---|---|
$delay_rows
Attached taps on \`drive\` (real time, 10 s each):

| taps | world -> perception p50 (µs) | loop p50 (µs) | loop p99 (µs) |
|---|---|---|---|
$tap_rows
Rate (real time, $rate_s s each; delay scaled to stay 0.65 s; target: >= 5 kHz with < 0.01 % misses):

| rate (Hz) | ticks | deadline misses | misses (%) | samples lost |
|---|---|---|---|---|
$rate_rows
$(cat "$root/deploy/bench-notes.md")
MD
echo "wrote $out_md" >&2
