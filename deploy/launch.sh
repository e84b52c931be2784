#!/usr/bin/env bash
# Launches the five-process pipeline (world-simulator, delayed-perception,
# adaptive-response, anticipating-response, event-detector) over iceoryx2.
# Builds the release binaries if they are missing or stale, then hands over to
# `anticipate launch`, which starts, watches, collects and stops the services.
# The first build is what the report's run on this host needs; with --listen
# or --remote it adds the link to other hosts (zenoh); deploy/install.sh
# builds everything.
#
#   deploy/launch.sh [--lockstep] [--scenario FILE] [--out DIR] [--namespace NS] [--no-anticipation] [--restart]
#   (every option: deploy/launch.sh --help)
#
# Exit code: 0 when the run completes (or is stopped by SIGTERM/SIGHUP), 130
# after Ctrl-C, 2 for bad input, 1 when a service fails.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
target="${CARGO_TARGET_DIR:-$root/target}"
source "$root/deploy/build.sh"
features=(core)
for a in "$@"; do
  case "$a" in --listen|--listen=*|--remote|--remote=*) features+=(link) ;; esac
done
build_binaries release "${features[@]}"
exec "$target/release/anticipate" launch --bin-dir "$target/release" "$@"
