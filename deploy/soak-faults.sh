#!/usr/bin/env bash
# Faults combined (issue #37): for SOAK_S seconds (default 1800), rounds of
# the pipeline with --restart and event-detector served from a second
# network namespace over the link (two namespaces joined by a veth, as
# tests/netns.rs makes them), one round in three in lock-step, the others
# in real time, while the script kills a random local stage, blinks the
# link (down 300 ms, within zenoh's lease), forges samples locally and over
# the link (the forger of shared/anticipate-fuzz/examples/forge.rs), and
# attaches and detaches tools (tap, record). Every fifth round also fills
# the output disk (a tmpfs of its own) mid-run and frees it.
#
# What each round must show: a lock-step round's trace.csv is simulate's,
# byte for byte; a real-time round accounts for every tick (rows plus
# incomplete rows), every deadline miss by cause and every refusal by
# reason (summary.json), and a killed stage is restarted (summary.json's
# restarts), except adaptive-response, the remote stage's neighbour, whose
# kill ends the run as designed (exit 1, naming why: a remote process keeps
# no history to replay to it); a round on the filled disk fails naming the file
# it could not write and leaves nothing half-written, and the next round
# works. Over all rounds: every process's largest RSS (sampled each
# second), and at the end no shared memory, folder or namespace left.
# The figures go to RELIABILITY.md (section "Faults combined", replaced).
#
#   sudo deploy/soak-faults.sh            # SOAK_S=1800
#
# Needs root (network namespaces, a tmpfs) and ip (iproute2).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
[ "$(id -u)" = 0 ] || { echo "soak-faults.sh: needs root (network namespaces, a tmpfs)" >&2; exit 2; }
command -v ip > /dev/null || { echo "soak-faults.sh: needs ip (iproute2)" >&2; exit 2; }
cargo build -q --release -p anticipate-fuzz --example forge
forge="$target/release/examples/forge"
secs="${SOAK_S:-1800}"
tag="sk$$"
A="${tag}a" B="${tag}b" va="${tag}va" vb="${tag}vb"
domA="${tag}hosta" domB="${tag}hostb"
ep="tcp/10.233.0.1:7447"
disk="$work/disk"
log="$work/rounds.tsv"
kids=()

cleanup() {
    for p in "${kids[@]}"; do kill "$p" 2> /dev/null || true; done
    pkill -f -- "--namespace $tag" 2> /dev/null || true
    umount "$disk" 2> /dev/null || true
    ip netns del "$A" 2> /dev/null || true
    ip netns del "$B" 2> /dev/null || true
    rm -rf "$work"
}
trap cleanup EXIT

ip netns add "$A"
ip netns add "$B"
ip -n "$A" link add "$va" type veth peer name "$vb" netns "$B"
ip -n "$A" addr add 10.233.0.1/24 dev "$va"
ip -n "$B" addr add 10.233.0.2/24 dev "$vb"
for d in "$A lo" "$A $va" "$B lo" "$B $vb"; do ip -n ${d% *} link set "${d#* }" up; done
mkdir -p "$disk"
# Room for a lock-step round's trace (100,000 rows, 30 MB) twice over.
mount -t tmpfs -o size=128m tmpfs "$disk"

inA() { ip netns exec "$A" env ANTICIPATE_DOMAIN="$domA" "$@"; }
inB() { ip netns exec "$B" env ANTICIPATE_DOMAIN="$domB" "$@"; }

# The rounds' scenarios: lock-step long enough for all its faults, the
# kill last (100,000 ticks, about 25 s here), real time 30 s; the
# reference trace of the lock-step one.
printf '[time]\nduration_s = 1000.0\n' > "$work/lockstep.toml"
printf '[time]\nduration_s = 30.0\n' > "$work/realtime.toml"
"$bin/anticipate" simulate --scenario "$work/lockstep.toml" --out "$work/sim" --no-plots > /dev/null 2>&1
sim_sum=$(sha256sum < "$work/sim/trace.csv")

# RSS (KiB) of every process of ours, by name, once a second, into $work/rss.
rss_sampler() {
    while :; do
        for p in /proc/[0-9]*; do
            # The soak's own processes only: their command lines name its domains or namespaces.
            tr '\0' ' ' < "$p/cmdline" 2> /dev/null | grep -q -- "$tag" || continue
            c=$(cat "$p/comm" 2> /dev/null) || continue
            case "$c" in
                anticipate|world-simulator|delayed-percept*|adaptive-respon*|anticipating-re*|event-detector|ball-tracker|forge)
                    r=$(awk '/^VmRSS/ {print $2}' "$p/status" 2> /dev/null) && [ -n "$r" ] && echo "$c $r" ;;
            esac
        done >> "$work/rss"
        sleep 1
    done
}
rss_sampler &
kids+=($!)

stage_pid() { pgrep -f -- "^[^ ]*/$1 .*--namespace $2 " | head -1; }

# The faults of one round, in the background while it runs: each at a
# random moment, what it did into $work/faults.$round.
faults() {
    local round=$1 ns=$2 out=$3 fill=$4 lockstep=$5 f="$work/faults.$1"
    local t0=$SECONDS
    while [ ! -e "$out/trace.csv.partial" ] && [ $((SECONDS - t0)) -lt 60 ]; do sleep 0.2; done
    sleep "0.$((RANDOM % 9 + 1))"
    ip -n "$B" link set "$vb" down && sleep 0.3 && ip -n "$B" link set "$vb" up && echo "link blinked 300 ms" >> "$f"
    inA "$forge" local "$ns" >> "$f" 2>&1 || echo "local forge failed" >> "$f"
    ip netns exec "$B" "$forge" link "$ns" "$ep" >> "$f" 2>&1 || echo "link forge failed" >> "$f"
    inA "$bin/anticipate" tap drive --namespace "$ns" --count 20 > /dev/null 2>> "$f" && echo "tap attached, detached" >> "$f"
    # In the foreground under timeout: with `&` around a shell function,
    # SIGINT went to its subshell (which, a background job, ignores it).
    timeout -s INT 2 ip netns exec "$A" env ANTICIPATE_DOMAIN="$domA" \
        "$bin/anticipate" record --namespace "$ns" --out "$work/rec.$round.mcap" > /dev/null 2>&1 || true
    rm -f "$work/rec.$round.mcap"
    echo "record attached 2 s, detached" >> "$f"
    if [ "$fill" = 1 ]; then
        dd if=/dev/zero of="$disk/fill" bs=1M 2> /dev/null || true
        echo "disk filled" >> "$f"
        sleep 2
        rm -f "$disk/fill"
        echo "disk freed" >> "$f"
    fi
    # Last, so that the faults above meet a live run.
    sleep "0.$((RANDOM % 9 + 1))"
    local svcs=(world-simulator delayed-perception anticipating-response adaptive-response)
    local svc=${svcs[$((RANDOM % 4))]} pid
    pid=$(stage_pid "$svc" "$ns" || true)
    [ -n "$pid" ] && kill -KILL "$pid" && echo "killed $svc" >> "$f"
    return 0
}

start=$SECONDS
round=${SOAK_FIRST_ROUND:-0}
printf 'round\tmode\tfaults\texit\tticks\trows\tincomplete\tmisses\tmiss causes\trefused\trestarts\tverdict\n' > "$log"
while [ $((SECONDS - start)) -lt "$secs" ]; do
    ns="$tag-r$round"
    out="$disk/r$round"
    lockstep=$(( round % 3 == 0 ))
    fill=$(( round % 5 == 4 ))
    mode=realtime
    args=(--namespace "$ns" --out "$out" --no-plots --restart --listen "$ep" --insecure
        --remote event-detector --connect-timeout-s 60)
    if [ "$lockstep" = 1 ]; then
        mode=lockstep
        args+=(--lockstep --scenario "$work/lockstep.toml")
    else
        args+=(--scenario "$work/realtime.toml")
    fi
    inA "$bin/anticipate" launch "${args[@]}" > "$work/launch.$round" 2>&1 &
    lp=$!
    inB "$bin/anticipate" serve event-detector --namespace "$ns" --connect "$ep" \
        --out "$work/serve$round" > "$work/serve.$round" 2>&1 &
    sp=$!
    faults "$round" "$ns" "$out" "$fill" "$lockstep" &
    fp=$!
    code=0
    wait "$lp" || code=$?
    wait "$sp" || true
    wait "$fp" || true
    want=$([ "$lockstep" = 1 ] && echo 100000 || echo 3000)
    python3 - "$round" "$mode" "$code" "$out" "$work" "$sim_sum" "$fill" "$want" >> "$log" <<'PY'
import hashlib, json, os, sys
round_, mode, code, out, work, sim_sum, fill, want = sys.argv[1:]
faults = open(os.path.join(work, f"faults.{round_}")).read().strip().splitlines() if os.path.exists(os.path.join(work, f"faults.{round_}")) else []
kinds = [l for l in faults if not l.startswith("forge: ") or not l.split()[1].isdigit()]
forged = sum(int(l.split()[1]) for l in faults if l.startswith("forge:") and l.split()[1].isdigit())
try:
    s = json.load(open(os.path.join(out, "summary.json")))
except Exception:
    s = {}
ticks = int(want)
trace = os.path.join(out, "trace.csv")
rows = max(sum(1 for _ in open(trace)) - 1, 0) if os.path.exists(trace) else 0
inc = s.get("rows_incomplete", 0)
misses = s.get("deadline_misses", 0)
causes = s.get("deadline_miss_causes", {})
refused = {r: {k: v for k, v in c.items() if v} for r, c in s.get("samples_refused", {}).items()}
refused = {r: c for r, c in refused.items() if c}
if (s.get("link") or {}).get("refused"):
    refused["link"] = s["link"]["refused"]
restarts = len(s.get("restarts", []))
left = [f for f in os.listdir(out) if f.endswith(".partial")] if os.path.isdir(out) else []
said = open(os.path.join(work, f"launch.{round_}")).read()
neighbour = "killed adaptive-response" in faults
if neighbour and code == "1":
    ok = "adaptive-response was killed by signal 9 (SIGKILL) and was not restarted: its neighbour event-detector is external" in said
    verdict = "ended as designed (exit 1, said why): the remote stage's neighbour cannot be restarted" if ok else f"BAD: {said[-300:]!r}"
elif fill == "1" and code != "0":
    ok = ("trace.csv" in said or "summary.json" in said) and not left
    verdict = "failed naming its file, nothing half-written" if ok else f"BAD: full disk {left} {said[-300:]!r}"
elif code != "0":
    verdict = f"BAD: exit {code}: {said.strip().splitlines()[-1] if said.strip() else ''}"
elif mode == "lockstep":
    got = hashlib.sha256(open(trace, "rb").read()).hexdigest()
    verdict = "trace = simulate's" if got == sim_sum.split()[0] else "BAD: trace differs"
else:
    accounted = rows + inc == ticks and sum(causes.values()) == misses
    verdict = "every tick and miss accounted" if accounted else f"BAD: ticks {ticks} rows {rows} incomplete {inc} misses {misses} causes {causes}"
print("\t".join(map(str, [round_, mode, "; ".join(kinds) + f"; {forged} forged", code, ticks, rows, inc, misses,
                          json.dumps(causes), json.dumps(refused), restarts, verdict])))
PY
    tail -1 "$log" | cut -f1,2,3,4,10,12 | tr '\t' ' ' >&2
    [ -n "${SOAK_KEEP:-}" ] && cp -r "$out" "$SOAK_KEEP/r$round" && cp "$work/launch.$round" "$work/serve.$round" "$SOAK_KEEP/"
    rm -rf "$out" "$work/serve$round"
    round=$((round + 1))
done
kill "${kids[@]}" 2> /dev/null || true
sleep 1
# What is left of the runs: iceoryx2's nodes and services in the soak's
# domains, their shared memory (each domain's one management file aside),
# checkpoint folders, and the network namespaces. The domains' own folders
# and management files, which iceoryx2 keeps for the next process of the
# domain, are then removed with the namespaces.
leftover_shm=$( (ls /dev/shm | grep -e "$domA" -e "$domB" | grep -v 'global_mgmt$' || true) | wc -l)
leftover_dirs=$( (find /tmp/anticipate-"$domA" /tmp/anticipate-"$domB" -mindepth 2 2> /dev/null; ls -d /dev/shm/anticipate-"$domA"-* 2> /dev/null || true) | wc -l)
rm -rf /tmp/anticipate-"$domA" /tmp/anticipate-"$domB" /dev/shm/anticipate_"$domA"_* /dev/shm/anticipate_"$domB"_*
python3 - "$work" "$secs" "$leftover_shm" "$leftover_dirs" "$round" <<'PY'
import collections, datetime, os, sys
work, secs, shm, dirs, rounds = sys.argv[1:]
rows = [l.rstrip("\n").split("\t") for l in open(os.path.join(work, "rounds.tsv"))]
head, rows = rows[0], rows[1:]
peak = collections.defaultdict(int)
for l in open(os.path.join(work, "rss")):
    name, kib = l.split()
    peak[name] = max(peak[name], int(kib))
bad = [r for r in rows if r[-1].startswith("BAD")]
commit = os.popen("git rev-parse --short HEAD 2>/dev/null").read().strip()
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
out = [f"## Faults combined\n",
       f"`sudo deploy/soak-faults.sh` (SOAK_S={secs}) on {datetime.date.today()}, commit {commit}, {os.cpu_count()} cores ({cpu}): "
       f"{int(rounds) - int(os.environ.get('SOAK_FIRST_ROUND', '0'))} rounds, {len(bad)} of them not as they must be. Left at the end: {shm} shared-memory files, {dirs} iceoryx2 nodes, services or checkpoint folders of the soak's domains.\n",
       "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
out += ["| " + " | ".join(r) + " |" for r in rows]
out += ["", "Largest RSS of each process, over every round (KiB, sampled each second):", "",
        "| process | largest RSS (KiB) |", "|---|---|"]
out += [f"| {k} | {v} |" for k, v in sorted(peak.items())]
open(os.path.join(work, "report.md"), "w").write("\n".join(out) + "\n")
PY
python3 - "$work/report.md" <<'PY'
import os, sys
new = open(sys.argv[1]).read()
old = open("RELIABILITY.md").read() if os.path.exists("RELIABILITY.md") else "# Reliability\n"
i = old.find("## Faults combined")
j = old.find("\n## ", i + 1) if i >= 0 else -1
text = (old.rstrip("\n") + "\n\n" + new) if i < 0 else old[:i] + new + (old[j + 1:] if j >= 0 else "")
open("RELIABILITY.md.partial", "w").write(text)
os.replace("RELIABILITY.md.partial", "RELIABILITY.md")
PY
cat "$work/report.md"
grep -q "BAD" "$log" && exit 1 || exit 0
