#!/usr/bin/env bash
# fuzz/run.sh [SECONDS] [TARGET...]: fuzzes each target (default: all of
# them) for SECONDS (default 600) with cargo-fuzz on nightly, two at a
# time (PARALLEL=N), from its seeds (fuzz/corpus/<target>, kept as they
# are; what the run adds goes to fuzz/corpus-new/<target>, not committed).
# A crash, a timeout (10 s an input) or memory past 2 GiB stops a target
# and leaves its input in fuzz/artifacts/<target>/; keep it, once fixed, in
# fuzz/regressions/<target>/ (stable `cargo test` runs it). At the end a
# table of each target's executions, coverage and peak memory, from
# libFuzzer's own final lines (fuzz/logs/<target>.log).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
secs=${1:-600}
shift || true
if ! cargo +nightly --version > /dev/null 2>&1; then
    echo "fuzz/run.sh: no nightly toolchain here (rustup toolchain install nightly): not fuzzed" >&2
    exit 3
fi
command -v cargo-fuzz > /dev/null || cargo install --locked cargo-fuzz
targets=("$@")
[ ${#targets[@]} -gt 0 ] || mapfile -t targets < <(cargo +nightly fuzz list)
# Inputs a target is given at most: a recording of 0.3 s and a frame of
# the 48 x 32 rgb8 camera fit with room to grow (and six frames of a
# rosbag2); texts are short.
max_len() {
    case "$1" in
        recording) echo 131072 ;;
        frame) echo 16384 ;;
        checkpoint) echo 65536 ;;
        bag) echo 65536 ;;
        *) echo 4096 ;;
    esac
}
cargo +nightly fuzz build -O
mkdir -p fuzz/logs
one() {
    local t=$1
    mkdir -p "fuzz/corpus-new/$t" "fuzz/artifacts/$t"
    cargo +nightly fuzz run -O "$t" "fuzz/corpus-new/$t" "fuzz/corpus/$t" -- \
        -max_total_time="$secs" -rss_limit_mb=2048 -malloc_limit_mb=2048 -timeout=10 \
        -max_len="$(max_len "$t")" -print_final_stats=1 > "fuzz/logs/$t.log" 2>&1
    echo "$t: $?" >> fuzz/logs/status
}
export -f one max_len
export secs
: > fuzz/logs/status
printf '%s\n' "${targets[@]}" | xargs -P "${PARALLEL:-2}" -I{} bash -c 'one {}' || true
printf '| target | seconds | executions | exec/s | coverage (edges) | features | corpus | peak RSS | result |\n|---|---|---|---|---|---|---|---|---|\n'
failed=0
for t in "${targets[@]}"; do
    log="fuzz/logs/$t.log"
    stat() { grep -o "stat::$1: *[0-9]*" "$log" | tail -1 | grep -o '[0-9]*$' || echo '?'; }
    last=$(grep -E '^#[0-9]+' "$log" | tail -1)
    cov=$(echo "$last" | grep -o 'cov: [0-9]*' | grep -o '[0-9]*' || echo '?')
    ft=$(echo "$last" | grep -o 'ft: [0-9]*' | grep -o '[0-9]*' || echo '?')
    corp=$(echo "$last" | grep -o 'corp: [0-9]*' | grep -o '[0-9]*' || echo '?')
    result=$(grep -q "Done [0-9]* runs" "$log" && echo "no crash" || echo "STOPPED: see $log")
    [ "$result" = "no crash" ] || failed=1
    took=$(grep -o 'Done [0-9]* runs in [0-9]* second' "$log" | grep -o 'in [0-9]*' | grep -o '[0-9]*' || echo '?')
    printf '| %s | %s | %s | %s | %s | %s | %s | %s MB | %s |\n' "$t" "$took" \
        "$(stat number_of_executed_units)" "$(stat average_exec_per_sec)" "$cov" "$ft" "$corp" "$(stat peak_rss_mb)" "$result"
done
exit $failed
