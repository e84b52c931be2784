#!/usr/bin/env bash
# One hop between two processes against the payload's size (issue #26):
# iceoryx2 with the frame written in place into the loaned sample, iceoryx2
# with one copy into the loan, zenoh over TCP loopback as the bridge puts a
# real-time frame, and a Unix-domain socket, side by side in one run of
# `anticipate frames-bench` (each size: the four transports in turn).
# Prints a Markdown table for BENCHMARKS.md with each transport's ratio to
# its own 96-byte figure. Usage:
#
#   deploy/frames-bench.sh            # 1000 frames a row at 100 Hz
#
# Knobs (environment): FRAMES (1000), RATE_HZ (100). Needs python3 for the
# table only.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
frames="${FRAMES:-1000}"
rate="${RATE_HZ:-100}"
"$bin/anticipate" frames-bench --frames "$frames" --rate-hz "$rate" --json "$work/frames.json" >&2
python3 - "$work/frames.json" <<'PY'
import json, sys
rows = json.load(open(sys.argv[1]))
base = {r["transport"]: r for r in rows if r["bytes"] == min(x["bytes"] for x in rows)}
print("| transport | payload | p50 µs | p99 µs | p50 / own smallest | sender CPU µs/frame | receiver CPU µs/frame | lost |")
print("|---|---|---|---|---|---|---|---|")
for r in rows:
    b = r["bytes"]
    size = f"{b} B" if b < 1024 else (f"{b / 1024:.0f} KiB" if b < 1 << 20 else f"{b / (1 << 20):.2f} MiB")
    ratio = r["p50_us"] / base[r["transport"]]["p50_us"]
    print(f"| {r['transport']} | {size} | {r['p50_us']:.0f} | {r['p99_us']:.0f} | {ratio:.2f}x | {r['send_cpu_us']:.0f} | {r['recv_cpu_us']:.0f} | {r['lost']} |")
PY
