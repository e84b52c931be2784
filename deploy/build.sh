# Sourced by the deploy scripts: `build_binaries PROFILE` builds the six
# binaries (release or debug) of the checkout at $root into $target. When
# something has to be built it says so first and lets cargo's progress show
# (its bar on a terminal, one line per crate in a log); when everything is
# up to date it prints nothing.
build_binaries() {
  local profile="${1:-release}" flags=(--workspace --bins --manifest-path "$root/Cargo.toml")
  [ "$profile" = release ] && flags+=(--release)
  # Up to date if no source, manifest or compiled-in file is newer than the
  # newest of the binaries (cargo relinks only what a change touches);
  # cargo decides in the end, quietly.
  local bins=() d stale=1
  for d in "$root"/services/*/; do bins+=("$target/$profile/$(basename "$d")"); done
  local bin
  bin="$(ls -t "${bins[@]}" 2>/dev/null | head -n 1 || true)"
  if [ -n "$bin" ] && [ "$(ls "${bins[@]}" 2>/dev/null | wc -l)" -eq "${#bins[@]}" ]; then
    stale=$(find "$root/Cargo.toml" "$root/Cargo.lock" "$root/services" "$root/shared" "$root/deploy/scenarios" \
      \( -name '*.rs' -o -name '*.toml' -o -name Cargo.lock \) -newer "$bin" -print -quit 2>/dev/null | wc -l)
  fi
  if [ "$stale" -eq 0 ]; then
    cargo build --quiet "${flags[@]}"
  else
    echo "building the $profile binaries (a few minutes the first time)..." >&2
    cargo build "${flags[@]}"
  fi
}
