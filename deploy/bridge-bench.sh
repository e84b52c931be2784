#!/usr/bin/env bash
# The zenoh bridge side by side with the pipeline at home, on this machine:
# two iceoryx2 domains stand for two hosts, linked by zenoh over 127.0.0.1.
#   1. lock-step 10,000 ticks (the report's run): all local, adaptive-response
#      served from the other domain, event-detector served from it (N runs
#      each, alternated; every trace checked against simulate's);
#   2. real time at 100 Hz for S seconds: the control loop (p50/p99) all
#      local with the bare ring beside it, and with adaptive-response served
#      from the other domain; CPU of the launcher with and without --listen
#      (the bridge runs in it as two threads) and of `serve` (its bridge).
#   deploy/bridge-bench.sh [N] [SECONDS]      (defaults 5 and 30)
set -euo pipefail
n="${1:-5}"
secs="${2:-30}"
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
a="$bin/anticipate"
port=$((20000 + $$ % 20000))
"$a" simulate --out "$work/sim" --no-plots > /dev/null
want="$(sha256sum < "$work/sim/trace.csv")"

# cpu_ticks PID: utime + stime of a process (not its children), clock ticks.
cpu_ticks() { awk '{print $14 + $15}' "/proc/$1/stat" 2> /dev/null || echo 0; }

lockstep() { # MODE RUN -> prints run_ms
    local mode="$1" i="$2" ns="bb$$-$1-$2" out="$work/ls-$1-$2" ep="tcp/127.0.0.1:$((port + $2))"
    case "$mode" in
        local) "$a" --domain "bba$$" launch --lockstep --namespace "$ns" --out "$out" --no-plots > /dev/null 2>&1 ;;
        *)
            "$a" --domain "bba$$" launch --lockstep --namespace "$ns" --out "$out" --no-plots \
                --listen "$ep" --remote "$mode" > /dev/null 2>&1 &
            local l=$!
            "$a" --domain "bbb$$" serve "$mode" --namespace "$ns" --connect "$ep" --out "$out-serve" > /dev/null 2>&1
            wait "$l" ;;
    esac
    [ "$(sha256sum < "$out/trace.csv")" = "$want" ] || { echo "trace of $mode run $i differs from simulate's" >&2; exit 1; }
    python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['run_ms'])" "$out/timing.json"
}

echo "== lock-step, 10,000 ticks, run time (ms), $n alternated runs each"
declare -A runs
for i in $(seq 1 "$n"); do
    for mode in local adaptive-response event-detector; do
        runs[$mode]+="$(lockstep "$mode" "$i") "
    done
done
for mode in local adaptive-response event-detector; do
    python3 -c "import statistics,sys; v=[float(x) for x in sys.argv[2].split()]; print(f'{sys.argv[1]:18} median {statistics.median(v):8.1f} ms  (runs: {\" \".join(f\"{x:.1f}\" for x in v)})')" "$mode" "${runs[$mode]}"
done

printf '[time]\nduration_s = %s\n' "$((2 * secs + 10))" > "$work/rt.toml"
realtime() { # MODE -> latency JSON in $work/lat-MODE.json, CPU lines
    local mode="$1" ns="bbrt$$-$1" out="$work/rt-$1" ep="tcp/127.0.0.1:$((port + 100))" extra=() s=""
    case "$mode" in
        local) ;;
        listen) extra=(--listen "$ep") ;;
        remote) extra=(--listen "$ep" --remote adaptive-response) ;;
    esac
    "$a" --domain "bba$$" launch --namespace "$ns" --scenario "$work/rt.toml" --out "$out" --no-plots "${extra[@]}" > "$work/rt-$mode.log" 2>&1 &
    local l=$!
    if [ "$mode" = remote ]; then
        "$a" --domain "bbb$$" serve adaptive-response --namespace "$ns" --connect "$ep" --out "$out-serve" > "$work/serve.log" 2>&1 &
        s=$!
    fi
    sleep 4
    local base=()
    [ "$mode" = local ] && base=(--baseline)
    # CPU over the latency tool's pipeline window (its ring baseline runs after it).
    "$a" --domain "bba$$" latency --namespace "$ns" --duration "$secs" --out "$work/lat-$mode.json" "${base[@]}" > /dev/null 2>&1 &
    local m=$! c0 s0 t0 c1 s1 t1
    sleep 1
    c0="$(cpu_ticks "$l")"; s0="$( [ -n "$s" ] && cpu_ticks "$s" || echo 0)"; t0="$(date +%s.%N)"
    sleep "$((secs - 2))"
    c1="$(cpu_ticks "$l")"; s1="$( [ -n "$s" ] && cpu_ticks "$s" || echo 0)"; t1="$(date +%s.%N)"
    wait "$m"
    kill -TERM "$l" 2> /dev/null || true
    wait "$l" 2> /dev/null || true
    [ -n "$s" ] && { wait "$s" 2> /dev/null || true; }
    python3 - "$work/lat-$mode.json" "$mode" "$c0" "$c1" "$s0" "$s1" "$t0" "$t1" "$(getconf CLK_TCK)" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
mode = sys.argv[2]
c0, c1, s0, s1 = (float(x) for x in sys.argv[3:7])
wall = float(sys.argv[8]) - float(sys.argv[7])
hz = float(sys.argv[9])
lp = d["loop_latency"]
line = f"{mode:7} control loop p50 {lp['p50_us']:7.1f} us  p99 {lp['p99_us']:8.1f} us  ({lp['count']} ticks)"
if d.get("baseline"):
    b = d["baseline"]
    line += f"; bare ring p50 {b['p50_us']:.1f} us p99 {b['p99_us']:.1f} us"
line += f"; deadline misses {d['deadline_misses']} (control_late {d['deadline_miss_causes']['control_late']})"
print(line)
print(f"{'':7} launcher CPU {100 * (c1 - c0) / hz / wall:.2f} % of one core"
      + (f", serve {100 * (s1 - s0) / hz / wall:.2f} %" if mode == "remote" else ""))
for k, v in sorted(d["hops"].items()):
    print(f"{'':7}   {k:45} p50 {v['p50_us']:7.1f} us  p99 {v['p99_us']:8.1f} us")
PY
}
echo "== real time, 100 Hz, ${secs} s measured"
for mode in local listen remote; do
    realtime "$mode"
done
