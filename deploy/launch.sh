#!/usr/bin/env bash
# Launches the five-process pipeline (world-simulator, delayed-perception,
# adaptive-response, anticipating-response, event-detector) over iceoryx2.
# Builds its binaries if they are missing or stale, then hands over to
# `anticipate launch`, which starts, watches, collects and stops the services.
# The first build is what the report's run on this host needs; with --listen
# or --remote it adds the link to other hosts (zenoh), with a scenario that
# has a [camera] the sixth process, ball-tracker, with --bag FILE
# camera-source, and with --camera TOPIC (no --bag) camera-source with
# DDS, for a live ROS 2 camera (docs/ros2.md); deploy/install.sh builds
# everything.
#
#   deploy/launch.sh [--lockstep] [--scenario FILE] [--out DIR] [--namespace NS] [--no-anticipation] [--restart] [--ros2]
#   (every option: deploy/launch.sh --help)
#
# Exit code: 0 when the run completes (or is stopped by SIGTERM/SIGHUP), 130
# after Ctrl-C, 2 for bad input, 1 when a service fails.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
target="${CARGO_TARGET_DIR:-$root/target}"
source "$root/deploy/build.sh"
features=(core)
# --ros2 is this script's: it also starts `anticipate ros2` beside the run
# (the topics on ROS 2, docs/ros2.md; DDS on the host's network), and builds
# it the first time. Everything else goes to `anticipate launch`.
ros2=0
bag=0
live=0
ns=anticipate
args=()
prev=""
for a in "$@"; do
  case "$a" in --ros2) ros2=1; features+=(ros2); prev="$a"; continue ;; esac
  args+=("$a")
  case "$a" in --namespace=*) ns="${a#--namespace=}" ;; esac
  [ "$prev" = --namespace ] && ns="$a"
  case "$a" in --listen|--listen=*|--remote|--remote=*) features+=(link) ;; esac
  # A run on a rosbag2 file runs camera-source instead of world-simulator;
  # --camera without --bag, a live ROS 2 camera: camera-source with DDS.
  case "$a" in --bag|--bag=*) features+=(bag camera); bag=1 ;; esac
  case "$a" in --camera|--camera=*) live=1 ;; esac
  # A scenario with a [camera] (or [camera.tracker]) runs ball-tracker.
  scen=""
  case "$a" in --scenario=*) scen="${a#--scenario=}" ;; esac
  [ "$prev" = --scenario ] && scen="$a"
  if [ -n "$scen" ] && [ -f "$scen" ] && grep -qE '^[[:space:]]*\[camera[].]' "$scen"; then features+=(camera); fi
  prev="$a"
done
if [ "$live" = 1 ] && [ "$bag" = 0 ]; then features+=(ros2 camera); fi
# The binaries of the `launch` profile (target/launch: our crates optimised
# at level 1, the dependencies not at all but for those a tick runs through;
# the first build quicker than release's, the same results; Cargo.toml says
# what it costs), unless target/release already holds an up-to-date build
# with what this run needs (deploy/install.sh's, or `cargo build --release
# --workspace`): then that one, built for speed, with nothing to build;
# ANTICIPATE_PROFILE=release for release in any case (built if it must be).
profile="${ANTICIPATE_PROFILE:-}"
case "$profile" in
  ""|launch|release) ;;
  *) echo "deploy/launch.sh: ANTICIPATE_PROFILE is $profile; it is launch (the default) or release" >&2; exit 2 ;;
esac
if [ -z "$profile" ] && up_to_date release "${features[@]}"; then
  echo "deploy/launch.sh: using the release build in $target/release (up to date: nothing to build)" >&2
  profile=release
else
  if [ -z "$profile" ] && [ -x "$target/release/anticipate" ]; then
    echo "deploy/launch.sh: not using the release build in $target/release: $not_up_to_date (the first build, target/launch, is built instead; ANTICIPATE_PROFILE=release rebuilds release)" >&2
  fi
  profile="${profile:-launch}"
  build_binaries "$profile" "${features[@]}"
fi
if [ "$ros2" = 1 ]; then
  # Lossy, as every tool: it never holds the run up; it ends with the run.
  "$target/$profile/anticipate" ros2 --namespace "$ns" --wait-s 60 &
fi
exec "$target/$profile/anticipate" launch --bin-dir "$target/$profile" "${args[@]}"
