//! One scenario key swept across a range, each value run in process with
//! and without anticipation: the tracking error and whether the changes
//! were found. (`anticipate sweep` writes what this computes.)

use anticipate_model::Scenario;
use anticipate_model::output::Summary;
use anticipate_model::reference;
use anticipate_model::score::score;
use rayon::prelude::*;
use serde::Serialize;
use std::fmt;

/// Why a sweep could not be set up: a bad range or key (the message names it).
#[derive(Debug, Clone, PartialEq)]
pub struct SweepError(pub String);

impl fmt::Display for SweepError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for SweepError {}

/// One value of the sweep.
#[derive(Debug, Clone, Serialize)]
pub struct Point {
    /// The value of the key.
    pub value: f64,
    /// RMS of the ball's distance from the image centre over the settled
    /// parts of the run (13 s before each change and before the end), with anticipation (m).
    pub rms_with_m: f64,
    /// The same without anticipation (m).
    pub rms_without_m: f64,
    /// Every true change detected (within the perception delay + 1 s), with anticipation.
    pub events_found_with: bool,
    /// The same without anticipation.
    pub events_found_without: bool,
    /// Events detected with anticipation.
    pub events_with: usize,
}

/// The sweep's result.
#[derive(Debug, Clone, Serialize)]
pub struct Sweep {
    /// The key swept.
    pub key: String,
    /// One entry per value.
    pub points: Vec<Point>,
    /// The first value at which the controller fed y* (no anticipation) no
    /// longer holds the ball within 1 cm (settled RMS): anticipation is needed.
    pub anticipation_needed_from: Option<f64>,
    /// The first value at which the anticipating response no longer holds
    /// the ball near the centre (settled RMS above 1 cm, the report's claim).
    pub synchronisation_lost_from: Option<f64>,
}

/// Parses `KEY=FROM:TO:STEP` (inclusive) into the key and its values.
pub fn parse_range(set: &str) -> Result<(String, Vec<f64>), SweepError> {
    let bad = || {
        SweepError(format!(
            "--set {set:?}: expected KEY=FROM:TO:STEP, e.g. perception.delay_ticks=5:200:5"
        ))
    };
    let (key, range) = set.split_once('=').ok_or_else(bad)?;
    let parts: Vec<f64> = range
        .split(':')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad())?;
    let [from, to, step] = parts[..] else {
        return Err(bad());
    };
    if !(from.is_finite() && to.is_finite() && step.is_finite()) || step <= 0.0 || to < from {
        return Err(bad());
    }
    // Counted in floating point first: a range of 1e100 steps would
    // saturate the cast and wrap the count to none (fuzz target sweep_set).
    let steps = ((to - from) / step + 1e-9).floor();
    if steps.is_nan() || steps >= 100_000.0 {
        return Err(SweepError(format!(
            "--set {set:?}: {} values is too many (at most 100000)",
            steps + 1.0
        )));
    }
    let n = steps as usize + 1;
    Ok((
        key.trim().to_owned(),
        (0..n).map(|i| from + step * i as f64).collect(),
    ))
}

/// The scenario with `key` set to `value`, validated.
pub fn with_value(base: &Scenario, key: &str, value: f64) -> Result<Scenario, SweepError> {
    let mut root: toml::Value =
        toml::Value::try_from(base).map_err(|e| SweepError(e.to_string()))?;
    let mut slot = &mut root;
    for part in key.split('.') {
        slot = slot.get_mut(part).ok_or_else(|| {
            SweepError(format!(
                "--set: no scenario key {key:?} (e.g. perception.delay_ticks)"
            ))
        })?;
    }
    *slot = match slot {
        toml::Value::Integer(_) => toml::Value::Integer(value.round() as i64),
        toml::Value::Float(_) => toml::Value::Float(value),
        _ => return Err(SweepError(format!("--set: {key} is not a number"))),
    };
    let text = toml::to_string(&root).map_err(|e| SweepError(e.to_string()))?;
    Scenario::from_toml_str(&text, &format!("the scenario with {key} = {value}"))
        .map_err(|e| SweepError(e.to_string()))
}

/// RMS of the ball's distance from the image centre over the settled parts
/// of a run: the `SETTLED_S` seconds before each change of plane and before
/// the end (the learning transients after the start and after each change
/// are left out: they are the same with and without anticipation).
const SETTLED_S: f64 = 13.0;

fn settled_rms(rows: &[anticipate_model::output::TraceRow], rate_hz: f64) -> f64 {
    let n = rows.len();
    let span = (SETTLED_S * rate_hz) as usize;
    let mut ends: Vec<usize> = rows
        .windows(2)
        .enumerate()
        .filter(|(_, w)| w[1].segment != w[0].segment)
        .map(|(i, _)| i + 1)
        .collect();
    ends.push(n);
    let (mut sum, mut count) = (0.0, 0usize);
    for e in ends {
        for r in &rows[e.saturating_sub(span)..e] {
            sum += r.x[2] * r.x[2] + r.x[3] * r.x[3];
            count += 1;
        }
    }
    (sum / count.max(1) as f64).sqrt()
}

fn evaluate(s: &Scenario) -> (f64, bool, usize) {
    let rows = reference::simulate(s);
    let summary = Summary::from_rows(anticipate_model::output::RunMode::InProcess, s, &rows);
    let settled = settled_rms(&rows, s.time.rate_hz);
    let diverged = !settled.is_finite() || settled > 1e6;
    let margin = s.perception.delay_ticks as f64 / s.time.rate_hz + 1.0;
    let sc = score(
        &summary.truth_changes,
        &summary.events,
        s.time.rate_hz,
        s.perception.delay_ticks,
        margin,
    );
    let rms = if diverged { f64::INFINITY } else { settled };
    (rms, sc.misses == 0 && !diverged, summary.events.len())
}

/// `base` with `key` at each of `values`, every one validated (see
/// `with_value`): what `sweep` runs.
pub fn scenarios(
    base: &Scenario,
    key: &str,
    values: &[f64],
) -> Result<Vec<(f64, Scenario)>, SweepError> {
    values
        .iter()
        .map(|v| with_value(base, key, *v).map(|s| (*v, s)))
        .collect()
}

/// Runs each of `scenarios` (from `scenarios`) with and without
/// anticipation, on every core; `progress` is called once per value with
/// the number of values.
pub fn sweep(key: &str, scenarios: &[(f64, Scenario)], progress: &(dyn Fn(usize) + Sync)) -> Sweep {
    let points: Vec<Point> = scenarios
        .par_iter()
        .map(|(value, s)| {
            let (rms_with, found_with, events_with) = evaluate(s);
            let mut off = s.clone();
            off.controller.anticipation = false;
            let (rms_without, found_without, _) = evaluate(&off);
            progress(scenarios.len());
            Point {
                value: *value,
                rms_with_m: rms_with,
                rms_without_m: rms_without,
                events_found_with: found_with,
                events_found_without: found_without,
                events_with,
            }
        })
        .collect();
    let needed = points
        .iter()
        .find(|p| p.rms_without_m.is_nan() || p.rms_without_m > 0.01)
        .map(|p| p.value);
    let lost = points
        .iter()
        .find(|p| p.rms_with_m.is_nan() || p.rms_with_m > 0.01)
        .map(|p| p.value);
    Sweep {
        key: key.to_owned(),
        points,
        anticipation_needed_from: needed,
        synchronisation_lost_from: lost,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sweep_ranges_are_parsed_inclusively_and_bad_ones_refused() {
        let (k, v) = parse_range("perception.delay_ticks=5:20:5")
            .map_err(|e| e.to_string())
            .unwrap_or_default();
        assert_eq!(k, "perception.delay_ticks");
        assert_eq!(v, vec![5.0, 10.0, 15.0, 20.0]);
        for bad in ["x", "a=1:2", "a=1:0:1", "a=1:2:0", "a=1:b:1"] {
            assert!(parse_range(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_swept_value_goes_through_scenario_validation() {
        let base = Scenario::paper();
        let s = with_value(&base, "perception.delay_ticks", 30.0)
            .map(|s| s.perception.delay_ticks)
            .ok();
        assert_eq!(s, Some(30));
        assert!(with_value(&base, "perception.delay_ticks", 0.0).is_err());
        assert!(with_value(&base, "perception.nope", 1.0).is_err());
    }
}
