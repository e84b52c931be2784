#!/usr/bin/env bash
# Installs the whole set, the `anticipate` command line and the five service
# binaries, into DIR/bin (default: cargo's install root, ~/.cargo/bin), so
# that `anticipate launch`, the tools and everything deploy/launch.sh does
# work from any directory.
#
#   deploy/install.sh [--root DIR] [--debug] [--no-build]
#
# --debug installs the unoptimised build (quicker to build; for tests).
# --no-build installs the binaries already in target/PROFILE as they are
# (built by `cargo build --workspace --bins`, or by the tests' own build)
# instead of building them first; one that is not there is an error.
# Exit code: 0 when installed, 2 for bad arguments, 1 when the build, a
# binary or a copy is missing or fails (the binaries already in DIR/bin are
# then left as they were).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
target="${CARGO_TARGET_DIR:-$root/target}"
dest="${CARGO_INSTALL_ROOT:-${CARGO_HOME:-$HOME/.cargo}}"
profile=release
build=1
while [ $# -gt 0 ]; do
  case "$1" in
    --root) [ $# -ge 2 ] || { echo "install.sh: --root needs a folder" >&2; exit 2; }; dest="$2"; shift 2 ;;
    --root=*) dest="${1#--root=}"; shift ;;
    --debug) profile=debug; shift ;;
    --no-build) build=0; shift ;;
    -h|--help) sed -n '2,15p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "install.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
# One binary per folder of services/ (folder = crate = binary).
names=()
for d in "$root"/services/*/; do names+=("$(basename "$d")"); done
if [ "$build" -eq 1 ]; then
  source "$root/deploy/build.sh"
  # deploy/launch.sh's first build (target/launch) is not what is installed:
  # its dependencies are optimised less. Said, since it costs a build.
  if [ "$profile" = release ] && [ -x "$target/launch/anticipate" ] && ! up_to_date release bag camera link ros2 view; then
    echo "install.sh: $target/launch holds deploy/launch.sh's first build, optimised less than what is installed: building release (once; deploy/launch.sh then uses it too)" >&2
  fi
  build_binaries "$profile"
else
  how="cargo build --workspace --bins"
  [ "$profile" = release ] && how="$how --release"
  for n in "${names[@]}"; do
    [ -x "$target/$profile/$n" ] || { echo "install.sh: --no-build: $target/$profile/$n is not built ($how builds it)" >&2; exit 1; }
  done
fi
mkdir -p "$dest/bin"
# Copy all first, then rename each into place: a failed copy leaves the
# installed set as it was.
stage="$(mktemp -d "$dest/bin/.install.XXXXXX")"
trap 'rm -rf "$stage"' EXIT
for n in "${names[@]}"; do
  install -m 0755 "$target/$profile/$n" "$stage/$n" || { echo "install.sh: cannot copy $n into $dest/bin" >&2; exit 1; }
done
for n in "${names[@]}"; do mv -f "$stage/$n" "$dest/bin/$n"; done
echo "installed ${names[*]} into $dest/bin"
case ":$PATH:" in
  *":$dest/bin:"*) ;;
  *) echo "note: $dest/bin is not on your PATH; add it (e.g. export PATH=\"$dest/bin:\$PATH\") to run anticipate by name" >&2 ;;
esac
