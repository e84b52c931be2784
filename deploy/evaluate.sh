#!/usr/bin/env bash
# Regenerates EVALUATION.md: the detector suite (`anticipate evaluate`) and
# the delay sweep (`anticipate sweep`), with their figures in docs/figures/.
#
#   deploy/evaluate.sh
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
anticipate="$bin/anticipate"
"$anticipate" evaluate --scenarios 40 --seed 1 --calibration-hours 2 --out "$work/ev" --report "$work/suite.md" > /dev/null
"$anticipate" evaluate --scenarios 40 --seed 1 --calibration-hours 2 --regime stress --out "$work/stress" --report "$work/stress.md" > /dev/null
"$anticipate" sweep --set perception.delay_ticks=5:200:5 --out "$work/sweep" > "$work/sweep.txt"
"$anticipate" sweep --set perception.delay_ticks=90:110:1 --out "$work/fine" > "$work/fine.txt"
mkdir -p docs/figures
cp "$work/ev/evaluation.png" docs/figures/evaluation.png
cp "$work/sweep/sweep.png" docs/figures/sweep_delay.png
{
  sed -n '1,/<!-- results -->/p' deploy/evaluation-notes.md
  echo
  cat "$work/suite.md"
  echo
  echo '![delay against false alarms](docs/figures/evaluation.png)'
  echo
  echo '## The stress regime'
  echo
  echo 'The same detectors on scenarios from harder ranges (`anticipate evaluate --regime stress`: consecutive planes only 3 degrees apart, perception noise to 0.1, learning rates 0.5 to 2, delays 10 to 130 ticks but at most 0.9 s, rates 50 to 200 Hz), calibrated on 2 h of change-free runs of the same ranges:'
  echo
  cat "$work/stress.md"
  echo
  echo '## The delay sweep'
  echo
  echo 'Settled tracking error (RMS of the ball'"'"'s distance from the image centre over the 13 s before each change and before the end) against the perception delay, default scenario:'
  echo
  echo '```'
  tail -n +1 "$work/sweep.txt" | grep -v '^wrote'
  echo
  grep -v '^wrote' "$work/fine.txt" | tail -n 1
  echo '```'
  echo
  echo '![sweep](docs/figures/sweep_delay.png)'
  sed -n '/<!-- results -->/,$p' deploy/evaluation-notes.md | tail -n +2
} > EVALUATION.md
echo "wrote EVALUATION.md" >&2
