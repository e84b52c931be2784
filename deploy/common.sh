# Sourced by the measurement scripts (bench.sh, evaluate.sh, restart.sh,
# soak.sh): works from the repository root, builds the release binaries,
# and sets $root, $bin (the binaries' folder) and $work (a scratch folder
# removed at exit).
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
target="${CARGO_TARGET_DIR:-$root/target}"
source "$root/deploy/build.sh"
build_binaries release
bin="$target/release"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
