//! `anticipate sweep`: one scenario key across a range of values, each run in
//! process with and without anticipation; the tracking error and whether the
//! events are still found, as JSON, CSV and a plot.

use crate::{Failure, load_scenario};
use anticipate_model::Scenario;
use anticipate_model::output::Summary;
use anticipate_model::reference;
use anticipate_model::score::score;
use anyhow::anyhow;
use serde::Serialize;
use std::path::PathBuf;

/// `anticipate sweep`.
#[derive(Debug, clap::Args)]
pub struct SweepArgs {
    /// The key and its range, e.g. `perception.delay_ticks=5:200:5`.
    #[arg(long = "set", value_name = "KEY=FROM:TO:STEP")]
    pub set: String,
    /// The scenario to vary (default: the built-in report experiment).
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Output folder for sweep.json, sweep.csv and sweep.png.
    #[arg(long, value_name = "DIR", default_value = "out/sweep")]
    pub out: PathBuf,
}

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

fn parse_range(set: &str) -> Result<(String, Vec<f64>), Failure> {
    let bad = || {
        Failure::usage(anyhow!(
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
    let n = ((to - from) / step + 1e-9).floor() as usize + 1;
    if n > 100_000 {
        return Err(Failure::usage(anyhow!(
            "--set {set:?}: {n} values is too many"
        )));
    }
    Ok((
        key.trim().to_owned(),
        (0..n).map(|i| from + step * i as f64).collect(),
    ))
}

/// The scenario with `key` set to `value`, validated.
fn with_value(base: &Scenario, key: &str, value: f64) -> Result<Scenario, Failure> {
    let mut root: toml::Value = toml::Value::try_from(base).map_err(|e| Failure {
        error: e.into(),
        code: 1,
    })?;
    let mut slot = &mut root;
    for part in key.split('.') {
        slot = slot.get_mut(part).ok_or_else(|| {
            Failure::usage(anyhow!(
                "--set: no scenario key {key:?} (e.g. perception.delay_ticks)"
            ))
        })?;
    }
    *slot = match slot {
        toml::Value::Integer(_) => toml::Value::Integer(value.round() as i64),
        toml::Value::Float(_) => toml::Value::Float(value),
        _ => return Err(Failure::usage(anyhow!("--set: {key} is not a number"))),
    };
    let text = toml::to_string(&root).map_err(|e| Failure {
        error: e.into(),
        code: 1,
    })?;
    Scenario::from_toml_str(&text, &format!("the scenario with {key} = {value}"))
        .map_err(Failure::usage)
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
    let summary = Summary::from_rows("in-process", s, &rows);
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

/// Runs the sweep on both cores.
pub fn run(args: &SweepArgs) -> Result<(), Failure> {
    let (key, values) = parse_range(&args.set)?;
    let base = load_scenario(args.scenario.as_deref())?;
    let scenarios: Vec<(f64, Scenario)> = values
        .iter()
        .map(|v| with_value(&base, &key, *v).map(|s| (*v, s)))
        .collect::<Result<_, _>>()?;
    crate::check_out_dir(&args.out)?;
    let bar = indicatif::ProgressBar::new(scenarios.len() as u64);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(vec![None; scenarios.len()]);
    let workers = std::thread::available_parallelism().map_or(2, |n| n.get());
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some((value, s)) = scenarios.get(i) else {
                        break;
                    };
                    let (rms_with, found_with, events_with) = evaluate(s);
                    let mut off = s.clone();
                    off.controller.anticipation = false;
                    let (rms_without, found_without, _) = evaluate(&off);
                    let p = Point {
                        value: *value,
                        rms_with_m: rms_with,
                        rms_without_m: rms_without,
                        events_found_with: found_with,
                        events_found_without: found_without,
                        events_with,
                    };
                    if let Ok(mut r) = results.lock() {
                        r[i] = Some(p);
                    }
                    bar.inc(1);
                }
            });
        }
    });
    bar.finish_and_clear();
    let points: Vec<Point> = results
        .into_inner()
        .unwrap_or_default()
        .into_iter()
        .flatten()
        .collect();
    let needed = points
        .iter()
        .find(|p| p.rms_without_m.is_nan() || p.rms_without_m > 0.01)
        .map(|p| p.value);
    let lost = points
        .iter()
        .find(|p| p.rms_with_m.is_nan() || p.rms_with_m > 0.01)
        .map(|p| p.value);
    let sweep = Sweep {
        key: key.clone(),
        points,
        anticipation_needed_from: needed,
        synchronisation_lost_from: lost,
    };
    println!(
        "{:>12} {:>16} {:>16} {:>8} {:>8}",
        key.rsplit('.').next().unwrap_or(&key),
        "RMS with (m)",
        "RMS without (m)",
        "events",
        "found"
    );
    for p in &sweep.points {
        println!(
            "{:>12} {:>16.4e} {:>16.4e} {:>8} {:>8}",
            p.value,
            p.rms_with_m,
            p.rms_without_m,
            p.events_with,
            if p.events_found_with { "yes" } else { "no" }
        );
    }
    match needed {
        Some(v) => {
            println!("without anticipation the ball is no longer held within 1 cm from {key} = {v}")
        }
        None => println!(
            "without anticipation the ball is held within 1 cm over the whole range of {key}"
        ),
    }
    match sweep.synchronisation_lost_from {
        Some(v) => {
            println!("the ball is no longer held within 1 cm (settled RMS) from {key} = {v}")
        }
        None => {
            println!("the ball is held within 1 cm (settled RMS) over the whole range of {key}")
        }
    }
    let json = serde_json::to_vec_pretty(&sweep).map_err(|e| Failure {
        error: e.into(),
        code: 1,
    })?;
    anticipate_model::output::write_atomic(&args.out.join("sweep.json"), &json)
        .map_err(|e| Failure::usage(anyhow!("cannot write {}: {e}", args.out.display())))?;
    let mut csv = format!(
        "{key},rms_with_m,rms_without_m,events_found_with,events_found_without,events_with\n"
    );
    for p in &sweep.points {
        csv.push_str(&format!(
            "{:?},{:?},{:?},{},{},{}\n",
            p.value,
            p.rms_with_m,
            p.rms_without_m,
            u8::from(p.events_found_with),
            u8::from(p.events_found_without),
            p.events_with
        ));
    }
    anticipate_model::output::write_atomic(&args.out.join("sweep.csv"), csv.as_bytes())
        .map_err(|e| Failure::usage(anyhow!("cannot write {}: {e}", args.out.display())))?;
    crate::plot::sweep_chart(&args.out.join("sweep.png"), &sweep).map_err(|e| Failure {
        error: anyhow!("{e}"),
        code: 1,
    })?;
    println!(
        "wrote sweep.json, sweep.csv and sweep.png in {}",
        args.out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sweep_ranges_are_parsed_inclusively_and_bad_ones_refused() {
        let (k, v) = parse_range("perception.delay_ticks=5:20:5")
            .map_err(|e| e.error.to_string())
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
