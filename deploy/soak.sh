#!/usr/bin/env bash
# Soak run: the pipeline in real time at 1 kHz for SOAK_S seconds (600) with a
# lossy `record` and two `tap`s attached. Reports samples lost in the
# pipeline, deadline misses, and the RSS of every process over time (growth
# after warm-up), and appends the figures to SOAK.md.
#
#   deploy/soak.sh            # SOAK_S=600 SOAK_RATE=1000 by default
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
secs="${SOAK_S:-600}"
rate="${SOAK_RATE:-1000}"
ns="soak$$"
cat > "$work/soak.toml" <<TOML
[time]
rate_hz = $rate.0
duration_s = $secs.0
[perception]
delay_ticks = $((rate * 65 / 100))
[detector]
window_s = 10.0
TOML
"$bin/anticipate" launch --namespace "$ns" --scenario "$work/soak.toml" --out "$work/out" --no-plots > "$work/launch.txt" 2>&1 &
lp=$!
sleep 1
"$bin/anticipate" record --namespace "$ns" --out "$work/soak.mcap" > /dev/null 2> "$work/record.txt" &
rp=$!
"$bin/anticipate" tap drive --namespace "$ns" --every 100 > /dev/null &
t1=$!
"$bin/anticipate" tap adaptive --namespace "$ns" --every 100 > /dev/null &
t2=$!
rss() { awk '/VmRSS/ {print $2}' "/proc/$1/status" 2> /dev/null || echo 0; }
pids() { for s in world-simulator delayed-perception adaptive-response anticipating-response event-detector; do
  echo "$s $(pgrep -f "$s --namespace $ns " | head -1)"; done; echo "launcher $lp"; echo "record $rp"; }
pids > "$work/pids"
echo "t_s $(cut -d' ' -f1 "$work/pids" | tr '\n' ' ')" > "$work/rss.txt"
start=$(date +%s)
while kill -0 "$lp" 2> /dev/null; do
  now=$(( $(date +%s) - start ))
  line="$now"
  while read -r name pid; do line="$line $(rss "$pid")"; done < "$work/pids"
  echo "$line" >> "$work/rss.txt"
  sleep 10
done
wait "$lp" || true
wait "$rp" || true
kill "$t1" "$t2" 2> /dev/null || true
python3 - "$work" "$secs" "$rate" > "$work/run.md" <<'PY'
import json, sys, datetime, os
work, secs, rate = sys.argv[1], sys.argv[2], sys.argv[3]
s = json.load(open(os.path.join(work, "out", "summary.json")))
rows = [l.split() for l in open(os.path.join(work, "rss.txt"))]
head = rows[0][1:]
data = [list(map(int, r)) for r in rows[1:] if len(r) == len(rows[0])]
data = [r for r in data if all(v > 0 for v in r[1:])]  # every process still alive
commit = os.popen("git rev-parse --short HEAD 2>/dev/null").read().strip() or "unknown"
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "unknown CPU")
print(f"\n## Soak run of {datetime.date.today()}, commit {commit} ({os.cpu_count()} cores, {cpu}): {rate} Hz for {secs} s, with record and two taps\n")
print(f"ticks {s['ticks']}, deadline misses {s['deadline_misses']} ({100*s['deadline_misses']/max(s['ticks'],1):.3f} %), "
      f"samples lost in the pipeline {s['samples_lost']}, rows incomplete {s['rows_incomplete']}\n")
print("| process | RSS after warm-up (KiB) | RSS at the end (KiB) | growth (KiB) |\n|---|---|---|---|")
warm = next((r for r in data if r[0] >= 30), data[0] if data else None)
last = data[-1] if data else None
for i, name in enumerate(head):
    if warm and last:
        print(f"| {name} | {warm[i+1]} | {last[i+1]} | {last[i+1]-warm[i+1]} |")
print("\nrecord: " + open(os.path.join(work, "record.txt")).read().replace("\n", "; "))
PY
# The newest run first, under the file's header.
python3 - "$work/run.md" <<'PY'
import sys
new = open(sys.argv[1]).read().strip("\n")
old = open("SOAK.md").read() if __import__("os").path.exists("SOAK.md") else "# Soak runs\n"
i = old.find("\n## ")
head, runs = (old, "") if i < 0 else (old[: i + 1], old[i + 1 :])
open("SOAK.md.partial", "w").write(head.rstrip("\n") + "\n\n" + new + "\n\n" + runs.strip("\n") + "\n")
__import__("os").replace("SOAK.md.partial", "SOAK.md")
PY
echo "SOAK.md: the new run is its first" >&2
