#!/usr/bin/env bash
# Where the late controls of a loaded real-time run come from. A run of S
# seconds (default 120) at RATE Hz (default 100) with --rt-priority 80
# --lock-memory while two busy loops keep both cores busy (as rt-load.sh);
# beside it `anticipate tap` on drive, percept, adaptive and control (the
# headers' stamps of every hop), and an independent sleeper on each core at
# the same SCHED_FIFO 80 (a Python loop sleeping to absolute 1 ms deadlines,
# pinned with taskset) that notes when it woke more than 0.5 ms late. For
# every miss classified `control_late` it prints the hop that took longest
# and whether a sleeper, which runs no code of ours, was held back at the
# same moment; and the time the hypervisor took from this VM meanwhile
# (steal, /proc/stat). Then the floor under the same load: the bare ring of
# four processes (the loop's four hops, `anticipate ring`) at SCHED_FIFO 80
# for RING_S seconds (default SECONDS), and how many of its rounds took
# longer than the period (what a late control is to the pipeline).
# CPUS=LIST runs the pipeline with `--cpus LIST` and the ring under
# `taskset -c LIST` (CPUS=1: every process on one core, so that no wake-up
# crosses cores).
# Needs root (or the rtprio limit) for SCHED_FIFO.
#   [CPUS=LIST] [RING_S=S] deploy/rt-explain.sh [SECONDS] [RATE_HZ]
set -euo pipefail
secs="${1:-120}"
rate="${2:-100}"
ring_s="${RING_S:-$secs}"
cpus=()
pin=()
if [ -n "${CPUS:-}" ]; then
    cpus=(--cpus "$CPUS")
    pin=(taskset -c "$CPUS")
fi
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
a="$bin/anticipate"
ns="rtx$$"
printf '[time]\nduration_s = %s\nrate_hz = %s\n' "$secs" "$rate" > "$work/s.toml"
cat > "$work/sleeper.py" <<'PY'
import json, sys, time
secs, late_ns = float(sys.argv[1]), 500_000
t0 = time.monotonic_ns(); period = 1_000_000; k = 0; stalls = []
while True:
    k += 1
    due = t0 + k * period
    if due > t0 + secs * 1e9:
        break
    now = time.monotonic_ns()
    if due > now:
        time.sleep((due - now) / 1e9)
    late = time.monotonic_ns() - due
    if late > late_ns:
        stalls.append([due, late])
        k += late // period  # back on the schedule, as after a stall
print(json.dumps(stalls))
PY
steal() { awk '/^cpu / {print $9}' /proc/stat; }
steal0="$(steal)"
timeout $((secs + 30)) sh -c 'while :; do :; done' & b1=$!
timeout $((secs + 30)) sh -c 'while :; do :; done' & b2=$!
sleepers=()
for cpu in $(seq 0 $(($(nproc) - 1))); do
    taskset -c "$cpu" chrt -f 80 python3 "$work/sleeper.py" "$((secs + 10))" > "$work/stalls$cpu.json" & sleepers+=($!)
done
"$a" launch --namespace "$ns" --scenario "$work/s.toml" --out "$work/o" --no-plots \
    --rt-priority 80 --lock-memory "${cpus[@]}" --wait-for-tools 1 > "$work/launch.log" 2>&1 & l=$!
sleep 1 # the topics exist; the launcher starts when the tap on drive reads
taps=()
for t in percept adaptive control drive; do # drive last: the launcher waits for it
    "$a" tap "$t" --namespace "$ns" > "$work/$t.jsonl" 2> /dev/null & taps+=($!)
done
wait "$l" || true
kill "$b1" "$b2" 2> /dev/null || true
wait "${taps[@]}" 2> /dev/null || true
wait "${sleepers[@]}" || true
steal1="$(steal)"
grep -h "deadline misses" "$work/launch.log" || true
python3 - "$work" "$rate" "$((steal1 - steal0))" "$(getconf CLK_TCK)" <<'PY'
import json, sys
work, rate = sys.argv[1], float(sys.argv[2])
steal_ms = float(sys.argv[3]) / float(sys.argv[4]) * 1e3
period = round(1e9 / rate)
def load(t):
    out = {}
    for line in open(f"{work}/{t}.jsonl"):
        try:
            h = json.loads(line)["header"]
        except (ValueError, KeyError):
            continue
        out[h["tick"]] = h
    return out
drive, percept, adaptive, control = (load(t) for t in ("drive", "percept", "adaptive", "control"))
import glob
stalls = [s for f in sorted(glob.glob(f"{work}/stalls*.json")) for s in json.load(open(f))]
summary = json.load(open(f"{work}/o/summary.json"))
# The world's schedule, as the launcher's MissClassifier takes it.
t0 = min(h["origin_ns"] - k * period for k, h in drive.items())
late = lambda k: drive[k]["origin_ns"] - t0 - k * period
def sleeper_held(a, b):
    """The longest stall of the sleeper that overlaps [a, b], ms (0: none)."""
    return max((l / 1e6 for due, l in stalls if due <= b and due + l >= a), default=0.0)
hops = [("world->perception", drive, percept), ("perception->adaptive", percept, adaptive),
        ("adaptive->anticipating", adaptive, control)]
rows, missing = [], 0
for k, h in sorted(drive.items()):
    if not h["flags"] & 2 or k - 1 not in drive:
        continue
    if late(k - 1) > period / 2:
        continue  # world_late
    j = k - 1
    if not all(j in s for s in (percept, adaptive, control)):
        missing += 1
        continue
    c = control[j]
    parts = {}
    for name, up, down in hops:
        parts[name + " wake"] = down[j]["received_ns"] - up[j]["published_ns"]
    parts["perception work"] = percept[j]["published_ns"] - percept[j]["received_ns"]
    parts["adaptive work"] = adaptive[j]["published_ns"] - adaptive[j]["received_ns"]
    parts["anticipating work"] = c["published_ns"] - c["received_ns"]
    worst = max(parts, key=parts.get)
    loop = c["published_ns"] - drive[j]["origin_ns"]
    held = sleeper_held(drive[j]["origin_ns"], drive[j]["origin_ns"] + loop)
    rows.append((j, loop / 1e6, worst, parts[worst] / 1e6, held))
print(f"{summary['ticks']} ticks, {summary['deadline_misses']} misses "
      f"({summary['deadline_miss_causes']}), sleeper stalls over 0.5 ms: {len(stalls)} "
      f"(longest {max((l for _, l in stalls), default=0) / 1e6:.1f} ms); "
      f"steal (CPU time the hypervisor took from this VM) {steal_ms:.0f} ms")
print(f"control_late misses seen by the taps: {len(rows)} (+{missing} with a hop the taps lost)")
for j, loop, worst, ms, held in rows:
    verdict = f"sleeper held {held:.1f} ms at the same time" if held else "sleeper on time"
    print(f"  u({j}): loop {loop:.1f} ms, longest part {worst} {ms:.1f} ms; {verdict}")
both = sum(1 for r in rows if r[4])
print(f"{both} of {len(rows)} late controls coincide with a stall of the independent sleeper")
PY

# The floor under the same load: the ring inherits SCHED_FIFO 80 from chrt.
timeout $((ring_s + 30)) sh -c 'while :; do :; done' & b1=$!
timeout $((ring_s + 30)) sh -c 'while :; do :; done' & b2=$!
rounds="$(python3 -c "print(round($ring_s * $rate))")"
"${pin[@]}" chrt -f 80 "$a" ring --processes 4 --rate-hz "$rate" --ticks "$rounds" > "$work/ring.json" || true
kill "$b1" "$b2" 2> /dev/null || true
python3 - "$work/ring.json" "$rate" <<'PY'
import json, sys
try:
    r = json.load(open(sys.argv[1]))
except ValueError:
    sys.exit("the bare ring did not run")
print(f"bare ring of 4 at SCHED_FIFO 80 under the same two busy loops: {r['rounds_over_period']} "
      f"of {r['rounds']} rounds longer than the period ({1e3 / float(sys.argv[2]):.1f} ms); "
      f"p50 {r['round_trip_p50_us']:.0f} us, p99 {r['round_trip_p99_us']:.0f} us, "
      f"max {r['round_trip_max_us'] / 1e3:.1f} ms")
PY
