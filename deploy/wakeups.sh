#!/usr/bin/env bash
# Wake-ups and CPU per process of a real-time pipeline at 100 Hz: context
# switches (voluntary + involuntary, from /proc/PID/status) per tick and
# CPU time (% of one core) of the launcher and each service over S seconds
# (default 30) of the run, after a few seconds of start-up. A wake-up of a
# process blocked in the kernel is one voluntary context switch.
#   deploy/wakeups.sh [SECONDS] [RATE_HZ]
set -euo pipefail
secs="${1:-30}"
rate="${2:-100}"
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
a="$bin/anticipate"
printf '[time]\nduration_s = %s\nrate_hz = %s\n' "$((secs + 10))" "$rate" > "$work/s.toml"
ns="wake$$"
"$a" launch --namespace "$ns" --scenario "$work/s.toml" --out "$work/o" --no-plots > "$work/launch.log" 2>&1 &
l=$!
sleep 4
pids="$l $(pgrep -f -- "--namespace $ns " | grep -v "^$l$" | tr '\n' ' ')"
snap() { # -> "pid cpu_ticks ctxt name" lines (name: the service, or launcher)
    for p in $pids; do
        local c s n
        c="$(awk '{print $14 + $15}' "/proc/$p/stat" 2> /dev/null || echo 0)"
        s="$(awk '/ctxt_switches/ {n += $2} END {print n + 0}' "/proc/$p/status" 2> /dev/null || echo 0)"
        n="$(tr '\0' ' ' < "/proc/$p/cmdline" 2> /dev/null | awk '{print $1}' | xargs -r basename)"
        [ "$p" = "$l" ] && n=launcher
        echo "$p $c $s $n"
    done
}
snap > "$work/a"; t0="$(date +%s.%N)"
sleep "$secs"
snap > "$work/b"; t1="$(date +%s.%N)"
kill -TERM "$l" 2> /dev/null || true
wait "$l" 2> /dev/null || true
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
    print(f"{name:22} CPU {cpu:5.2f} %   wake-ups per tick {w:5.2f}")
print(f"{'all':22} CPU {tot_cpu:5.2f} %   wake-ups per tick {tot_w:5.2f}")
PY
