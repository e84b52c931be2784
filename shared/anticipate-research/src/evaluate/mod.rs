//! Every detector on a suite of seeded random scenarios and on long
//! change-free runs, each peer's threshold calibrated on the change-free runs
//! to the same false-alarm rate: recall, false alarms per hour, delay beyond
//! the perception delay and F1, with bootstrap confidence intervals.
//! (`anticipate evaluate` writes what this computes.)

use anticipate_model::Scenario;
use anticipate_model::detect::{self, DetectorParams, Gated, Method};
use anticipate_model::output::TraceRow;
use anticipate_model::output::{ChangeRecord, EventRecord};
use anticipate_model::reference;
use anticipate_model::score;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;
use tables::{PAIRED_REFERENCE, markdown_table, paired_table};

mod detail;
mod suite;
mod tables;

pub use detail::{ScenarioDetail, Scene};
use suite::random_scenario;
pub use suite::{MAX_DELAY_S, Regime};

/// What to evaluate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Config {
    /// Random scenarios with changes in the suite (>= 1).
    pub scenarios: usize,
    /// Simulated hours of change-free runs, for calibration and false alarms (> 0).
    pub calibration_hours: f64,
    /// The false-alarm rate every detector is set to, per hour (> 0).
    pub false_alarms_per_hour: f64,
    /// Seed of the suite.
    pub seed: u64,
    /// The loop sees through the camera (`[camera]` at its defaults) with
    /// this sensor noise, grey levels, instead of the drive's state with
    /// `perception.noise_std` (which is then 0): the same scenarios, drawn
    /// from the same seed, seen through pixels and the tracker.
    pub camera_noise: Option<f64>,
    /// The ranges the scenarios are drawn from.
    pub regime: Regime,
}

/// What an evaluation found.
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    /// One row per detector setting.
    pub results: Vec<MethodResult>,
    /// Every other detector's delays paired with ours at the matched rate.
    pub paired_delays: Vec<PairedDelays>,
    /// True changes of plane in the suite.
    pub changes: usize,
    /// The strongest sensor noise in the suite.
    pub noise_std_max: f64,
    /// Each scenario of the suite and what every setting made of it.
    pub per_scenario: Vec<ScenarioDetail>,
}

impl Evaluation {
    /// The results and the paired delays as Markdown tables.
    pub fn tables(&self) -> String {
        format!(
            "{}\n{}",
            markdown_table(&self.results),
            paired_table(&self.paired_delays)
        )
    }
}

/// Runs the evaluation on every core; `progress` is called once per
/// simulated run with the number of runs.
pub fn evaluate(cfg: &Config, progress: &(dyn Fn(usize) + Sync)) -> Evaluation {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let suite: Vec<Scenario> = (0..cfg.scenarios)
        .map(|_| random_scenario(&mut rng, None, cfg.camera_noise, cfg.regime))
        .collect();
    let free_runs = 4usize;
    let free_s = (cfg.calibration_hours * 3600.0 / free_runs as f64)
        .round()
        .max(120.0);
    let free: Vec<Scenario> = (0..free_runs)
        .map(|_| random_scenario(&mut rng, Some(free_s), cfg.camera_noise, cfg.regime))
        .collect();
    let all: Vec<&Scenario> = suite.iter().chain(&free).collect();
    let mut streams: Vec<Stream> = all
        .par_iter()
        .map(|s| {
            let st = stream(s);
            progress(all.len());
            st
        })
        .collect();
    let free_streams = streams.split_off(suite.len());
    let target = cfg.false_alarms_per_hour;
    // (name, method, threshold, the rate a rate-set method is set to)
    let mut configs: Vec<(String, Method, f64, f64)> = vec![(
        "paper (b = 3, the report's)".into(),
        Method::Paper,
        3.0,
        target,
    )];
    configs.push((
        "paper (calibrated)".into(),
        Method::Paper,
        calibrate(Method::Paper, target, &free_streams),
        target,
    ));
    // Ours, set to the rate by their models, and with the rate setting
    // calibrated like the peers' thresholds.
    for m in [Method::PeakRatio, Method::SmoothPeakRatio, Method::Chi2] {
        configs.push((
            format!("{} (ours, set to the rate)", m.name()),
            m,
            0.0,
            target,
        ));
        configs.push((
            format!("{} (ours, calibrated)", m.name()),
            m,
            0.0,
            calibrate_rate(m, target, &free_streams),
        ));
    }
    for m in [Method::Cusum, Method::PageHinkley, Method::Bocpd] {
        configs.push((
            format!("{} (calibrated)", m.name()),
            m,
            calibrate(m, target, &free_streams),
            target,
        ));
    }
    let mut results = Vec::new();
    // The same resamples for every detector, so that their intervals and
    // the paired differences are computed over the same draws.
    let picks = resamples(streams.len(), &mut rng);
    let mut scored: Vec<Vec<PerScenario>> = Vec::new();
    for (name, m, th, fa_set) in &configs {
        let per: Vec<PerScenario> = streams
            .iter()
            .map(|s| score_stream(params(*m, *th, *fa_set, s.rate), s))
            .collect();
        let [recall, fa, med, f1] = bootstrap(&per, &picks);
        let (_, _, _, p95, _) = metrics(&per.iter().collect::<Vec<_>>());
        scored.push(per);
        results.push(MethodResult {
            method: name.clone(),
            threshold: if set_by_rate(*m) { *fa_set } else { *th },
            false_alarms_per_hour_change_free: false_alarm_rate(*m, *th, *fa_set, &free_streams),
            recall,
            false_alarms_per_hour_suite: fa,
            median_delay_s: med,
            p95_delay_s: p95,
            f1,
        });
    }
    // Every other detector against ours at the matched rate.
    let reference = configs
        .iter()
        .position(|c| c.0 == PAIRED_REFERENCE)
        .unwrap_or(0);
    let pairs: Vec<PairedDelays> = configs
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != reference)
        .map(|(i, c)| {
            paired(
                &c.0,
                &scored[i],
                &configs[reference].0,
                &scored[reference],
                &picks,
            )
        })
        .collect();
    let names: Vec<&str> = configs.iter().map(|c| c.0.as_str()).collect();
    let scenes: Vec<&Scene> = streams.iter().map(|s| &s.scene).collect();
    Evaluation {
        per_scenario: detail::details(&scenes, &names, &scored),
        changes: streams.iter().map(|s| s.changes.len()).sum(),
        noise_std_max: streams.iter().map(|s| s.noise).fold(0.0, f64::max),
        results,
        paired_delays: pairs,
    }
}

/// One run's V stream and truth.
struct Stream {
    v: Vec<f64>,
    /// Whether each tick's x_tau was a measurement (the detectors pause
    /// where it was not: the ball lost).
    measured: Vec<bool>,
    /// The scenario's `DetectorParams::v_min` (0 without a camera).
    v_min: f64,
    /// The `bocpd` statistic over `v` (it does not depend on the threshold,
    /// and is the costliest to compute: once per stream).
    bocpd: Vec<f64>,
    /// The `peak-ratio` statistic over `v` (nor does it: calibrating its
    /// rate setting then only moves the threshold).
    peak: Vec<f64>,
    /// `smooth-peak-ratio`'s, the same way.
    smooth: Vec<f64>,
    changes: Vec<u64>,
    delay: u64,
    rate: f64,
    noise: f64,
    scene: Scene,
}

fn stream(s: &Scenario) -> Stream {
    let mut lp = reference::ReferenceLoop::new(s);
    let (rows, measured): (Vec<TraceRow>, Vec<bool>) =
        (0..s.ticks()).map(|_| (lp.step(), lp.measured())).unzip();
    let changes = rows
        .windows(2)
        .filter(|w| w[1].segment != w[0].segment)
        .map(|w| w[1].tick)
        .collect();
    let v: Vec<f64> = rows.iter().map(|r| r.v).collect();
    // As the loop runs them: paused without a measurement (detect::Gated).
    // (Their statistic does not depend on `v_min`: `detect` applies it.)
    let statistic = |method| {
        let mut d = Gated::new(params(method, f64::INFINITY, 1.0, s.time.rate_hz));
        v.iter()
            .zip(&measured)
            .map(|(x, m)| d.step(*x, *m).b)
            .collect()
    };
    Stream {
        bocpd: statistic(Method::Bocpd),
        peak: statistic(Method::PeakRatio),
        smooth: statistic(Method::SmoothPeakRatio),
        scene: detail::scene(s, &rows, lp.camera_counts()),
        v,
        measured,
        v_min: s.detector_params().v_min,
        changes,
        delay: s.perception.delay_ticks,
        rate: s.time.rate_hz,
        noise: s
            .camera
            .as_ref()
            .map_or(s.perception.noise_std, |c| c.noise),
    }
}

/// Event ticks of a detector over a stream (with the stream's `v_min`,
/// as the loop's detector of that scenario has it).
fn detect(p: DetectorParams, s: &Stream) -> Vec<u64> {
    let p = DetectorParams {
        v_min: s.v_min,
        ..p
    };
    let over = |b: &[f64], threshold: f64| {
        detect::events_over(b, &s.v, threshold, p.refractory_ticks, p.v_min)
    };
    match p.method {
        Method::Bocpd => return over(&s.bocpd, p.threshold),
        Method::PeakRatio => return over(&s.peak, p.b_threshold()),
        Method::SmoothPeakRatio => return over(&s.smooth, p.b_threshold()),
        _ => {}
    }
    let mut d = Gated::new(p);
    s.v.iter()
        .zip(&s.measured)
        .enumerate()
        .filter(|(_, (x, m))| d.step(**x, **m).event)
        .map(|(k, _)| k as u64)
        .collect()
}

/// The default scenario's detector settings with this method, threshold and
/// rate setting, at `rate` Hz (`Scenario::detector_params`).
fn params(method: Method, threshold: f64, fa: f64, rate: f64) -> DetectorParams {
    let mut s = Scenario::paper();
    s.time.rate_hz = rate;
    s.detector.method = method;
    s.detector.threshold = threshold;
    s.detector.false_alarms_per_hour = fa;
    s.detector_params()
}

fn false_alarm_rate(method: Method, threshold: f64, fa: f64, free: &[Stream]) -> f64 {
    let (mut alarms, mut hours) = (0usize, 0.0);
    for s in free {
        // Alarms while the responses learn from rest (first 60 s) do not count.
        let warm = (60.0 * s.rate) as u64;
        alarms += detect(params(method, threshold, fa, s.rate), s)
            .iter()
            .filter(|k| **k >= warm)
            .count();
        hours += (s.v.len() as f64 - warm as f64).max(0.0) / s.rate / 3600.0;
    }
    alarms as f64 / hours.max(1e-9)
}

/// The threshold at which `method` makes `target` false alarms per hour on
/// the change-free streams (bisection on a log scale).
fn calibrate(method: Method, target: f64, free: &[Stream]) -> f64 {
    let (mut lo, mut hi) = (0.1f64.ln(), 1e4f64.ln());
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if false_alarm_rate(method, mid.exp(), target, free) > target {
            lo = mid
        } else {
            hi = mid
        }
    }
    hi.exp()
}

/// The largest rate setting at which `method` (one set by its false-alarm
/// rate) makes at most `target` false alarms per hour on the change-free
/// streams: the same calibration as the peers' thresholds (a conservative
/// model is set above the target, an optimistic one below).
fn calibrate_rate(method: Method, target: f64, free: &[Stream]) -> f64 {
    let (mut lo, mut hi) = ((target * 1e-6).ln(), (target * 1e4).ln());
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if false_alarm_rate(method, 0.0, mid.exp(), free) > target {
            hi = mid
        } else {
            lo = mid
        }
    }
    lo.exp()
}

/// Whether `method` is set by its false-alarm rate rather than by a threshold.
fn set_by_rate(method: Method) -> bool {
    matches!(
        method,
        Method::Chi2 | Method::PeakRatio | Method::SmoothPeakRatio
    )
}

/// One detector on one scenario.
#[derive(Debug, Clone)]
struct PerScenario {
    /// Per change of plane: its detection's delay beyond tau, s, if found.
    delays: Vec<Option<f64>>,
    false_alarms: usize,
    hours: f64,
}

impl PerScenario {
    fn found(&self) -> impl Iterator<Item = f64> + '_ {
        self.delays.iter().flatten().copied()
    }
}

/// One detector's events on one stream, matched to the changes as
/// `score::score` does, causally within the perception delay and 1 s.
fn score_stream(p: DetectorParams, s: &Stream) -> PerScenario {
    let at = |tick: u64| tick as f64 / s.rate;
    let events: Vec<EventRecord> = detect(p, s)
        .into_iter()
        .map(|tick| EventRecord {
            tick,
            t_s: at(tick),
            b: 0.0,
            stamp_ns: None,
        })
        .collect();
    let changes: Vec<ChangeRecord> = s
        .changes
        .iter()
        .map(|&tick| ChangeRecord {
            tick,
            t_s: at(tick),
        })
        .collect();
    let margin_s = s.delay as f64 / s.rate + 1.0;
    let sc = score::score(&changes, &events, s.rate, s.delay, margin_s);
    PerScenario {
        delays: sc
            .changes
            .iter()
            .map(|m| m.delay_beyond_perception_s)
            .collect(),
        false_alarms: sc.false_alarms,
        hours: s.v.len() as f64 / s.rate / 3600.0,
    }
}

/// A metric with its 95 % bootstrap interval.
#[derive(Debug, Clone, Serialize)]
pub struct Ci {
    /// The estimate.
    pub value: f64,
    /// 2.5th percentile of the bootstrap.
    pub lo: f64,
    /// 97.5th percentile of the bootstrap.
    pub hi: f64,
}

/// One detector's results.
#[derive(Debug, Clone, Serialize)]
pub struct MethodResult {
    /// The method's name.
    pub method: String,
    /// The threshold used (calibrated, except for `paper (b = 3)`); for
    /// `peak-ratio` and `chi2`, their false-alarm setting per hour.
    pub threshold: f64,
    /// False alarms per hour on the change-free runs.
    pub false_alarms_per_hour_change_free: f64,
    /// Changes detected / changes in the suite.
    pub recall: Ci,
    /// False alarms per simulated hour of the suite (learning transients included).
    pub false_alarms_per_hour_suite: Ci,
    /// Median delay beyond the perception delay, s.
    pub median_delay_s: Ci,
    /// 95th percentile of that delay, s.
    pub p95_delay_s: f64,
    /// F1 with a causal margin of 1 s beyond the perception delay.
    pub f1: Ci,
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn metrics(per: &[&PerScenario]) -> (f64, f64, f64, f64, f64) {
    let mut delays: Vec<f64> = per.iter().flat_map(|p| p.found()).collect();
    let (m, c) = (
        delays.len(),
        per.iter().map(|p| p.delays.len()).sum::<usize>(),
    );
    let fa: usize = per.iter().map(|p| p.false_alarms).sum();
    let h: f64 = per.iter().map(|p| p.hours).sum();
    let recall = m as f64 / c.max(1) as f64;
    let precision = if m + fa == 0 {
        1.0
    } else {
        m as f64 / (m + fa) as f64
    };
    let f1 = if recall + precision == 0.0 {
        0.0
    } else {
        2.0 * recall * precision / (recall + precision)
    };
    let med = quantile(&mut delays, 0.5);
    let p95 = quantile(&mut delays, 0.95);
    (recall, fa as f64 / h.max(1e-9), med, p95, f1)
}

/// Bootstrap resamples: each a draw of scenario indices with replacement.
const RESAMPLES: usize = 1000;

fn resamples(n: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<usize>> {
    (0..RESAMPLES)
        .map(|_| (0..n).map(|_| rng.random_range(0..n)).collect())
        .collect()
}

fn ci(value: f64, samples: &mut [f64]) -> Ci {
    Ci {
        value,
        lo: quantile(samples, 0.025),
        hi: quantile(samples, 0.975),
    }
}

fn bootstrap(per: &[PerScenario], picks: &[Vec<usize>]) -> [Ci; 4] {
    let all: Vec<&PerScenario> = per.iter().collect();
    let (r, fa, med, _, f1) = metrics(&all);
    let mut samples: [Vec<f64>; 4] = Default::default();
    for pick in picks {
        let drawn: Vec<&PerScenario> = pick.iter().map(|i| &per[*i]).collect();
        let (a, b, c, _, d) = metrics(&drawn);
        for (s, x) in samples.iter_mut().zip([a, b, c, d]) {
            if x.is_finite() {
                s.push(x);
            }
        }
    }
    let [s0, s1, s2, s3] = &mut samples;
    [ci(r, s0), ci(fa, s1), ci(med, s2), ci(f1, s3)]
}

/// One detector's delays against the reference's, on the changes both find.
#[derive(Debug, Clone, Serialize)]
pub struct PairedDelays {
    /// The detector.
    pub method: String,
    /// What it is compared with.
    pub reference: String,
    /// Changes both detect.
    pub changes_both_find: usize,
    /// Median of (its delay - the reference's), s: positive when the
    /// reference is faster.
    pub median_difference_s: Ci,
    /// 5th percentile of that difference, s (where ours is slowest).
    pub p5_difference_s: f64,
    /// 95th percentile of that difference, s (where ours is fastest).
    pub p95_difference_s: f64,
    /// Changes the reference finds sooner, at the same tick, and later.
    pub reference_sooner: usize,
    /// (see `reference_sooner`)
    pub same_tick: usize,
    /// (see `reference_sooner`)
    pub reference_later: usize,
}

/// The differences (theirs - reference's) on the changes both find.
fn differences<'a>(
    theirs: impl Iterator<Item = &'a PerScenario>,
    reference: impl Iterator<Item = &'a PerScenario>,
) -> Vec<f64> {
    theirs
        .zip(reference)
        .flat_map(|(t, r)| t.delays.iter().zip(&r.delays))
        .filter_map(|(t, r)| Some((*t)? - (*r)?))
        .collect()
}

fn paired(
    name: &str,
    theirs: &[PerScenario],
    reference_name: &str,
    reference: &[PerScenario],
    picks: &[Vec<usize>],
) -> PairedDelays {
    let mut d = differences(theirs.iter(), reference.iter());
    // A tick is 1 / rate; differences below a thousandth of it are rounding.
    let count = |f: &dyn Fn(f64) -> bool| d.iter().filter(|x| f(**x)).count();
    let (sooner, same, later) = (
        count(&|x| x > 1e-9),
        count(&|x| x.abs() <= 1e-9),
        count(&|x| x < -1e-9),
    );
    let mut samples: Vec<f64> = picks
        .iter()
        .map(|pick| {
            let mut d = differences(
                pick.iter().map(|i| &theirs[*i]),
                pick.iter().map(|i| &reference[*i]),
            );
            quantile(&mut d, 0.5)
        })
        .filter(|x| x.is_finite())
        .collect();
    PairedDelays {
        method: name.to_owned(),
        reference: reference_name.to_owned(),
        changes_both_find: d.len(),
        median_difference_s: ci(quantile(&mut d, 0.5), &mut samples),
        p5_difference_s: quantile(&mut d, 0.05),
        p95_difference_s: quantile(&mut d, 0.95),
        reference_sooner: sooner,
        same_tick: same,
        reference_later: later,
    }
}
