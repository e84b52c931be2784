#!/usr/bin/env bash
# Wake-ups and CPU per process of a real-time pipeline at 100 Hz: context
# switches (voluntary + involuntary, of every thread: /proc/PID/task/*/status) per tick and
# CPU time (% of one core) of the launcher and each service over S seconds
# (default 30) of the run, after a few seconds of start-up. A wake-up of a
# process blocked in the kernel is one voluntary context switch.
# Then the same for the floor: a bare ring of five processes (as many as
# the services) passing one token per tick at the same rate, through the
# same adapter (`anticipate ring-node`, what `latency --baseline` runs).
#   deploy/wakeups.sh [SECONDS] [RATE_HZ]
set -euo pipefail
secs="${1:-30}"
rate="${2:-100}"
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
a="$bin/anticipate"
printf '[time]\nduration_s = %s\nrate_hz = %s\n' "$((secs + 10))" "$rate" > "$work/s.toml"

snap() { # PIDS... -> "pid cpu_ticks ctxt name" lines
    for p in "$@"; do
        local c s n
        c="$(awk '{print $14 + $15}' "/proc/$p/stat" 2> /dev/null || echo 0)"
        s="$(cat /proc/"$p"/task/*/status 2> /dev/null | awk '/ctxt_switches/ {n += $2} END {print n + 0}')"
        n="$(tr '\0' ' ' < "/proc/$p/cmdline" 2> /dev/null | awk '{print ($2 == "ring-node" ? "ring-node-" $6 : $1)}' | xargs -r basename)"
        [ "$p" = "${launcher:-}" ] && n=launcher
        echo "$p $c $s $n"
    done
}
measure() { # TITLE PIDS...: snapshots S seconds apart, then the table
    local title="$1"
    shift
    snap "$@" > "$work/a"
    local t0 t1
    t0="$(date +%s.%N)"
    sleep "$secs"
    snap "$@" > "$work/b"
    t1="$(date +%s.%N)"
    echo "$title"
    python3 - "$work/a" "$work/b" "$t0" "$t1" "$rate" "$(getconf CLK_TCK)" <<'PY'
import sys
a = {l.split()[0]: l.split()[1:] for l in open(sys.argv[1])}
b = {l.split()[0]: l.split()[1:] for l in open(sys.argv[2])}
wall = float(sys.argv[4]) - float(sys.argv[3]); ticks = wall * float(sys.argv[5]); hz = float(sys.argv[6])
tot_cpu = tot_w = 0.0
for pid in a:
    name = a[pid][2] if len(a[pid]) > 2 else pid
    cpu = (float(b[pid][0]) - float(a[pid][0])) / hz / wall * 100
    w = (float(b[pid][1]) - float(a[pid][1])) / ticks
    tot_cpu += cpu; tot_w += w
    print(f"  {name:22} CPU {cpu:5.2f} %   wake-ups per tick {w:5.2f}")
print(f"  {'all':22} CPU {tot_cpu:5.2f} %   wake-ups per tick {tot_w:5.2f}")
PY
}

ns="wake$$"
"$a" launch --namespace "$ns" --scenario "$work/s.toml" --out "$work/o" --no-plots > "$work/launch.log" 2>&1 &
launcher=$!
sleep 4
measure "pipeline, $rate Hz:" "$launcher" $(pgrep -f -- "--namespace $ns " | grep -v "^$launcher$")
kill -TERM "$launcher" 2> /dev/null || true
wait "$launcher" 2> /dev/null || true
launcher=""

ring="ring$$"
ticks="$(python3 -c "print(int(($secs + 8) * $rate))")"
for i in 4 3 2 1 0; do
    "$a" ring-node --namespace "$ring" --index "$i" --processes 5 --ticks "$ticks" --rate-hz "$rate" > /dev/null 2>&1 &
done
sleep 4
measure "bare ring of 5 processes, $rate Hz:" $(pgrep -f -- "ring-node --namespace $ring ")
wait
