#!/usr/bin/env bash
# Detection from pixels (issue #26): the detector suite of `anticipate
# evaluate` on the same seeded scenarios seen through the camera
# (640 x 480 mono8, `[camera]` at its defaults) at several levels of sensor
# noise, beside the same suite seen in the state without noise, and the
# report's run through the camera (deploy/scenarios/camera.toml). Writes the
# section between <!-- camera --> and <!-- /camera --> of EVALUATION.md and
# of deploy/evaluation-notes.md (which deploy/evaluate.sh keeps). Usage:
#
#   deploy/evaluate-camera.sh         # a few minutes on 2 cores
#
# Knobs (environment): SCENARIOS (10), HOURS (0.5 h of change-free runs for
# calibration), NOISES ("0 2 8 16 32" grey levels). Needs python3.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
scenarios="${SCENARIOS:-10}"
hours="${HOURS:-0.5}"
noises="${NOISES:-0 2 8 16 32}"
# Each run's evaluation.json is kept in target/evaluate-camera/ (the table
# can be made again from them).
keep="$target/evaluate-camera"
mkdir -p "$keep"
ev() { # name, extra args
  local name="$1"; shift
  echo "== evaluate $name" >&2
  "$bin/anticipate" evaluate --scenarios "$scenarios" --seed 1 --calibration-hours "$hours" \
    --out "$work/$name" "$@" > /dev/null
  mkdir -p "$keep/$name" && cp "$work/$name/evaluation.json" "$keep/$name/"
}
# The state, with its own sensor noise (noise_std 0 to 0.05), beside it.
ev state
for n in $noises; do ev "camera-$n" --camera-noise "$n"; done
echo "== simulate the report's run through the camera" >&2
"$bin/anticipate" simulate --scenario deploy/scenarios/camera.toml --out "$work/paper-camera" --no-plots > /dev/null
section="$work/section.md"
python3 - "$work" "$scenarios" "$hours" "$noises" > "$section" <<'PY'
import json, sys
w, scenarios, hours, noises = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4].split()
s = json.load(open(f"{w}/paper-camera/summary.json"))
tau = s["delay_ticks"] / s["rate_hz"]
ev = [e["t_s"] for e in s["events"]]
ch = [c["t_s"] for c in s["truth_changes"]]
print("<!-- camera -->")
print("## Detection from pixels")
print()
print("Regenerate with `deploy/evaluate-camera.sh` (a few minutes on 2 cores: a tick")
print("through the camera renders and tracks 640 x 480 pixels, about 45 µs).")
print()
late = [round((e - c - tau) * s["rate_hz"]) for e, c in zip(ev, ch)]
print(f"The report's run through the camera (deploy/scenarios/camera.toml, 2 grey levels of noise): changes at {', '.join(f'{c:.2f}' for c in ch)} s, "
      f"events at {', '.join(f'{e:.2f}' for e in ev)} s: {len(ev)} events for {len(ch)} changes, each "
      f"{', '.join(str(l) for l in late)} ticks beyond tau ({tau:.2f} s) after its change; "
      f"the tracker off by {s['camera']['position_error_rms_m'] * 1000:.2f} mm RMS, the ball not found in {s['camera']['ball_not_found']} of {s['camera']['frames']} frames.")
print()
print(f"The suite of `anticipate evaluate` ({scenarios} seeded scenarios, seed 1, {hours} h of change-free runs for calibration, every detector set to 1 false alarm an hour), "
      "in the state (`perception.noise_std` 0 to 0.05, as above) and through the camera (`--camera-noise N`: the same scenarios, `perception.noise_std` 0, the camera's sensor noise N grey levels on every pixel; the ball is 224 on 48, the tracker's threshold 160):")
print()
print("| seen | detector | recall [95% CI] | FA/h in the suite [95% CI] | FA/h change-free | median delay beyond tau, s [95% CI] | p95 delay, s |")
print("|---|---|---|---|---|---|---|")
def rows(name, label):
    d = json.load(open(f"{w}/{name}/evaluation.json"))
    for r in d["results"]:
        if r["method"] in ("peak-ratio (ours, set to the rate)", "smooth-peak-ratio (ours, calibrated)", "paper (b = 3, the report's)", "cusum (calibrated)"):
            f = lambda v, d=3: "-" if v is None else f"{v:.{d}f}"   # null: nothing found to take a delay of
            ci = lambda c: f"{f(c['value'])} [{f(c['lo'])}, {f(c['hi'])}]"
            print(f"| {label} | {r['method']} | {ci(r['recall'])} | {ci(r['false_alarms_per_hour_suite'])} | {f(r['false_alarms_per_hour_change_free'], 2)} | {ci(r['median_delay_s'])} | {f(r['p95_delay_s'])} |")
rows("state", "state, noise_std 0 to 0.05")
for n in noises:
    rows(f"camera-{n}", f"camera, {n} grey levels")
print()
# Which changes were missed, and on what planes (evaluation.json's per_scenario).
ours = "peak-ratio (ours, set to the rate)"
runs = {name: json.load(open(f"{w}/{name}/evaluation.json")) for name in ["state"] + [f"camera-{n}" for n in noises]}
def threshold(name, method):
    return next(r["threshold"] for r in runs[name]["results"] if r["method"] == method)
print(f"`cusum (calibrated)`'s threshold, calibrated on the change-free runs of each mode: "
      + ", ".join(f"{threshold(k, 'cusum (calibrated)'):.3g} ({k})" for k in runs) + ".")
print()
print(f"Losing the ball, per scenario of the suite where the camera lost it at any noise level (docs/camera.md, \"Losing the ball\"): the planes, tau, how far the ball got from the image centre (the frame's half sides are 9.6 m and 7.2 m) and the ticks its centre lay outside the frame, at {noises[0]} grey levels; then at each level the losses / re-acquisitions / the longest loss (s), and the changes `{ours}` missed:")
print()
print("| scenario | slopes, degrees | tau, ticks | ball's largest offset, m | ticks out of frame | " + " | ".join(f"{n} grey levels" for n in noises) + " | changes missed |")
print("|---|---|---|---|---|" + "---|" * len(noises) + "---|")
for i, sc in enumerate(runs[f"camera-{noises[0]}"]["per_scenario"]):
    at = [runs[f"camera-{n}"]["per_scenario"][i] for n in noises]
    if not any(a["camera"]["losses"] for a in at):
        continue
    rate = 100.0  # the report regime runs at 100 Hz
    cells = [f"{a['camera']['losses']} / {a['camera']['reacquisitions']} / {a['camera']['longest_loss_frames'] / rate:.2f}" for a in at]
    missed = sum(d is None for a in at for d in a["delays_beyond_tau_s"][ours])
    off = sc["max_image_offset_m"]
    print(f"| {i + 1} | {' -> '.join(f'{x:.1f}' for x in sc['slopes_deg'])} | {sc['delay_ticks']} | {off[0]:.2f}, {off[1]:.2f} | {sc['ticks_out_of_frame']} | "
          + " | ".join(cells) + f" | {missed} of {len(sc['changes_s']) * len(noises)} |")
print()
print("<!-- /camera -->")
PY
for f in EVALUATION.md deploy/evaluation-notes.md; do
  python3 - "$f" "$section" <<'PY'
import sys
path, section = sys.argv[1], open(sys.argv[2]).read().rstrip("\n")
text = open(path).read()
start, end = "<!-- camera -->", "<!-- /camera -->"
if start in text:
    text = text[: text.index(start)] + section + text[text.index(end) + len(end):]
else:
    text = text.rstrip("\n") + "\n\n" + section + "\n"
open(path, "w").write(text)
PY
done
cat "$section"
