#!/usr/bin/env bash
# The bridge's link authenticated and encrypted (QUIC, TLS 1.3 with mutual
# authentication and the launcher's access control) beside plain TCP, on
# this machine: two iceoryx2 domains stand for two hosts, linked over
# 127.0.0.1. Lock-step, the report's 10,000 ticks with adaptive-response
# served from the other domain, N alternated runs per link (every trace
# checked against simulate's); prints each run's run_ms and the medians,
# and the CPU (user + system) of the launcher and of `serve` per run. Then
# real time: a 30 s run with anticipating-response served from the other
# domain (the control loop crosses the link twice a tick), `anticipate
# latency` for 20 s of it beside the launcher; prints the loop's p50/p99,
# the deadline misses and the CPU of both sides, N alternated runs per link.
#   deploy/link-bench.sh [N]      (default 5; needs openssl for the lab's certificates)
set -euo pipefail
n="${1:-5}"
[ -x /usr/bin/time ] || { echo "link-bench.sh: needs /usr/bin/time (apt-get install time)" >&2; exit 2; }
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
a="$bin/anticipate"
port=$((20000 + $$ % 20000))
"$a" simulate --out "$work/sim" --no-plots > /dev/null
want="$(sha256sum < "$work/sim/trace.csv")"
bash "$(dirname "${BASH_SOURCE[0]}")/certs.sh" "$work/lab" launcher=127.0.0.1 serving > /dev/null
tls() { echo "--tls-ca $work/lab/ca.pem --tls-cert $work/lab/$1.pem --tls-key $work/lab/$1.key"; }

run() { # LINK I -> prints "run_ms launcher_cpu_ms serve_cpu_ms"
    local link="$1" i="$2" ns="lb$$-$1-$2" out="$work/$1-$2" lt="" st="" remote="adaptive-response"
    local off=0
    if [ "$link" = quic ]; then lt="$(tls launcher)"; st="$(tls serving)"; remote="adaptive-response@serving"; off=1; fi
    local ep="$link/127.0.0.1:$((port + i * 2 + off))"
    # shellcheck disable=SC2086
    /usr/bin/time -f "%U %S" -o "$out.lt" "$a" --domain "lba$$" launch --lockstep --namespace "$ns" --out "$out" \
        --no-plots --listen "$ep" --remote "$remote" $lt > /dev/null 2>&1 &
    local l=$!
    # shellcheck disable=SC2086
    /usr/bin/time -f "%U %S" -o "$out.st" "$a" --domain "lbb$$" serve adaptive-response --namespace "$ns" \
        --connect "$ep" --out "$out-serve" $st > /dev/null 2>&1
    wait "$l"
    [ "$(sha256sum < "$out/trace.csv")" = "$want" ] || { echo "trace of the $link run $i differs from simulate's" >&2; exit 1; }
    local ms cpu_l cpu_s
    ms="$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['run_ms'])" "$out/timing.json")"
    cpu_l="$(awk '{printf "%.0f", ($1 + $2) * 1000}' "$out.lt")"
    cpu_s="$(awk '{printf "%.0f", ($1 + $2) * 1000}' "$out.st")"
    echo "$ms $cpu_l $cpu_s"
}

rt_run() { # LINK I -> prints "loop_p50_us loop_p99_us misses launcher_cpu_ms serve_cpu_ms"
    local link="$1" i="$2" ns="lr$$-$1-$2" out="$work/rt-$1-$2" lt="" st="" remote="anticipating-response"
    local off=0
    if [ "$link" = quic ]; then lt="$(tls launcher)"; st="$(tls serving)"; remote="anticipating-response@serving"; off=1; fi
    local ep="$link/127.0.0.1:$((port + 1000 + i * 2 + off))"
    # shellcheck disable=SC2086
    /usr/bin/time -f "%U %S" -o "$out.lt" "$a" --domain "lra$$" launch --namespace "$ns" --out "$out" \
        --no-plots --scenario "$work/rt.toml" --listen "$ep" --remote "$remote" $lt > /dev/null 2>&1 &
    local l=$!
    # shellcheck disable=SC2086
    /usr/bin/time -f "%U %S" -o "$out.st" "$a" --domain "lrb$$" serve anticipating-response --namespace "$ns" \
        --connect "$ep" --out "$out-serve" $st > /dev/null 2>&1 &
    local s=$!
    sleep 5
    "$a" --domain "lra$$" latency --namespace "$ns" --duration 20 --out "$out-latency.json" > /dev/null
    wait "$l" "$s"
    local cpu_l cpu_s
    cpu_l="$(awk '{printf "%.0f", ($1 + $2) * 1000}' "$out.lt")"
    cpu_s="$(awk '{printf "%.0f", ($1 + $2) * 1000}' "$out.st")"
    python3 -c "
import json, sys
r = json.load(open(sys.argv[1]))
s = json.load(open(sys.argv[2]))
print(r['loop_latency']['p50_us'], r['loop_latency']['p99_us'], s['deadline_misses'], sys.argv[3], sys.argv[4])
" "$out-latency.json" "$out/summary.json" "$cpu_l" "$cpu_s"
}

printf '[time]\nduration_s = 30.0\n' > "$work/rt.toml"
declare -A rows rt
for i in $(seq 1 "$n"); do
    for link in tcp quic; do
        rows[$link]+="$(run "$link" "$i")"$'\n'
    done
done
for i in $(seq 1 "$n"); do
    for link in tcp quic; do
        rt[$link]+="$(rt_run "$link" "$i")"$'\n'
    done
done
# summarise LINK SPEC... < rows: one table row; each SPEC is mK.D (the median
# of column K with D decimals) or aK.D (every run's value of column K).
summarise() {
    python3 -c '
import sys, statistics as st
rows = [list(map(float, l.split())) for l in sys.stdin if l.strip()]
cells = [sys.argv[1]]
for spec in sys.argv[2:]:
    k, d = map(int, spec[1:].split("."))
    vals = [r[k] for r in rows]
    cells.append(f"{st.median(vals):.{d}f}" if spec[0] == "m" else " ".join(f"{v:.{d}f}" for v in vals))
print(" | ".join(cells))
' "$@"
}
echo "== lock-step, 10,000 ticks, adaptive-response served from the other domain, $n alternated runs"
echo "link | median run_ms | median launcher CPU ms | median serve CPU ms | runs (run_ms)"
for link in tcp quic; do printf '%s' "${rows[$link]}" | summarise "$link" m0.1 m1.0 m2.0 a0.1; done
echo "== real time, 30 s at 100 Hz, anticipating-response served from the other domain, latency over 20 s of it, $n alternated runs"
echo "link | median loop p50 us | median loop p99 us | deadline misses per run | median launcher CPU ms | median serve CPU ms"
for link in tcp quic; do printf '%s' "${rt[$link]}" | summarise "$link" m0.0 m1.0 a2.0 m3.0 m4.0; done
