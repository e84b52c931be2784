# Sourced by the deploy scripts: `build_binaries PROFILE [FEATURE...]` builds
# the binaries of the checkout at $root into $target/PROFILE (release,
# debug, or launch: deploy/launch.sh's, optimised less; Cargo.toml).
#
# With no FEATURE it builds everything: the anticipate command line with
# all its features (`link`: zenoh, for --listen, --remote, serve and
# --connect; `view`: axum, for anticipate view) and every service. With
# FEATURE words (`core` for none, or `link`, `view`, `camera`, `ros2`
# (DDS, for anticipate ros2, and camera-source with it, for a live ROS 2
# camera) and/or `bag`)
# it builds the command line with those only and the five services of the
# report's run (`camera`: and ball-tracker, for a scenario with a
# [camera], and the command line's recording of frames; `bag`: and
# camera-source, for launch --bag; no cargo feature), plus whatever an
# earlier build in this target folder had (recorded in
# $target/$PROFILE/.anticipate-features): what was built once stays built.
#
# When something has to be built it says so first and lets cargo's progress
# show (its bar on a terminal, one line per crate in a log); when everything
# is up to date it prints nothing.
# `up_to_date PROFILE FEATURE...` says whether $target/PROFILE already holds
# what `build_binaries PROFILE FEATURE...` would build, newer than every
# source, without building anything: its services' binaries, built with at
# least those features (as its record says; a folder with every service's
# binary and no record was built by `cargo build --workspace`, which has
# them all). If not, `$not_up_to_date` says why.
# Whether service binary $1 belongs to a build of the feature words $2:
# ball-tracker only with `camera`, camera-source only with `bag` or `ros2`.
wanted_service() {
  case "$1" in
    ball-tracker) [[ " $2 " == *" camera "* ]] ;;
    camera-source) [[ " $2 " == *" bag "* || " $2 " == *" ros2 "* ]] ;;
    *) true ;;
  esac
}

up_to_date() {
  local profile="$1"
  shift
  local dir="$target/$profile" record="$target/$profile/.anticipate-features" had f d
  local services=()
  for d in "$root"/services/*/; do
    d="$(basename "$d")"
    if wanted_service "$d" "$*"; then services+=("$d"); fi
  done
  not_up_to_date=""
  for d in "${services[@]}"; do
    [ -x "$dir/$d" ] || { not_up_to_date="$dir has no $d"; return 1; }
  done
  local all=1
  for d in "$root"/services/*/; do [ -x "$dir/$(basename "$d")" ] || all=0; done
  if [ -f "$record" ]; then
    had=" $(tr -s ' \n' '  ' < "$record") "
  elif [ "$all" -eq 1 ]; then
    had=" bag camera link ros2 view "
  else
    had=" "
  fi
  for f in "$@"; do
    [ "$f" = core ] && continue
    [[ "$had" == *" $f "* ]] || { not_up_to_date="$dir was built without $f"; return 1; }
  done
  local bins=()
  for d in "${services[@]}"; do bins+=("$dir/$d"); done
  # The newest binary against every source, as build_binaries judges: cargo
  # relinks only the binaries a change touches, so the others stay older.
  local newest
  newest="$(ls -t "${bins[@]}" | head -n 1)"
  if [ -n "$(find "$root/Cargo.toml" "$root/Cargo.lock" "$root/services" "$root/shared" "$root/deploy/scenarios" \
      \( -name '*.rs' -o -name '*.toml' -o -name Cargo.lock -o -name '*.html' \) -newer "$newest" -print -quit 2>/dev/null)" ]; then
    not_up_to_date="the sources changed since $dir was built"
    return 1
  fi
}

build_binaries() {
  local profile="${1:-release}"
  [ $# -gt 0 ] && shift
  local flags=(--bins --manifest-path "$root/Cargo.toml") want d
  case "$profile" in
    debug) ;;
    release) flags+=(--release) ;;
    *) flags+=(--profile "$profile") ;;
  esac
  local record="$target/$profile/.anticipate-features" had=""
  # Only the words this script writes are taken from the record: a file
  # edited or cut short by hand cannot inject a feature or a flag.
  [ -f "$record" ] && had="$(tr -s ' \n' '\n\n' < "$record" | grep -xE 'link|view|camera|bag|ros2' | sort -u | tr '\n' ' ' | sed 's/ $//' || true)"
  local services=()
  if [ $# -eq 0 ]; then
    flags+=(--workspace)
    want="bag camera link ros2 view"
    for d in "$root"/services/*/; do services+=("$(basename "$d")"); done
  else
    want="$(printf '%s\n' "$@" $had | { grep -vx core || true; } | sort -u | tr '\n' ' ' | sed 's/ $//')"
    for d in "$root"/services/*/; do
      d="$(basename "$d")"
      # The tracker only for the camera (its own binary costs a minute),
      # the bag's source only for a bag.
      if wanted_service "$d" "$want"; then services+=("$d"); fi
    done
    for d in "${services[@]}"; do flags+=(-p "$d"); done
    flags+=(--no-default-features)
    local cli
    cli="$(printf '%s\n' $want | { grep -vx bag || true; } | tr '\n' ' ' | sed 's/ $//')"
    local cargo_features=""
    [ -n "$cli" ] && cargo_features="$(printf 'anticipate/%s,' $cli | sed 's/,$//')"
    # With ros2, camera-source takes a live camera from ROS 2 as well.
    case " $want " in *" ros2 "*) cargo_features="$cargo_features,camera-source/ros2" ;; esac
    [ -n "$cargo_features" ] && flags+=(--features "${cargo_features#,}")
  fi
  # Up to date if the features are those of the last build and no source,
  # manifest or compiled-in file is newer than the newest of the binaries
  # (cargo relinks only what a change touches); cargo decides in the end,
  # quietly.
  local bins=() stale=1
  for d in "${services[@]}"; do bins+=("$target/$profile/$d"); done
  local bin
  bin="$(ls -t "${bins[@]}" 2>/dev/null | head -n 1 || true)"
  if [ -n "$bin" ] && [ "$(ls "${bins[@]}" 2>/dev/null | wc -l)" -eq "${#bins[@]}" ] && [ -f "$record" ] && [ "$had" = "$want" ]; then
    stale=$(find "$root/Cargo.toml" "$root/Cargo.lock" "$root/services" "$root/shared" "$root/deploy/scenarios" \
      \( -name '*.rs' -o -name '*.toml' -o -name Cargo.lock -o -name '*.html' \) -newer "$bin" -print -quit 2>/dev/null | wc -l)
  fi
  if [ "$stale" -eq 0 ]; then
    cargo build --quiet "${flags[@]}"
  else
    local what="the report's run and the tools on this host"
    case " $want " in *" link "*) what="$what, the link to other hosts (zenoh)" ;; esac
    case " $want " in *" view "*) what="$what, the live view" ;; esac
    case " $want " in *" camera "*) what="$what, the camera's tracker" ;; esac
    case " $want " in *" bag "*) what="$what, the bag's source" ;; esac
    case " $want " in *" ros2 "*) what="$what, ROS 2 (DDS: anticipate ros2, a live camera's source)" ;; esac
    echo "building $what into $target/$profile (a few minutes the first time)..." >&2
    cargo build "${flags[@]}"
  fi
  mkdir -p "$target/$profile" && printf '%s' "$want" > "$record"
}
