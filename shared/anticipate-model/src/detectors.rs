//! Change detectors on the prediction-error stream V, beyond the report's
//! rule: our two calibrated detectors and three standard peers. All but
//! `bocpd` O(1) per tick (amortised); none allocates after construction.
//!
//! **`peak-ratio` (ours, recommended)** compares V with its own maximum
//! over the last seconds; it is explained in [`crate::peak_ratio`].
//!
//! **`chi2` (ours, the first design).** V = 1/2 |e|^2 is a sum of squares, not a normal
//! variable: with Gaussian perception noise each component of e is close to
//! Gaussian, so V is close to a weighted sum of chi-square variables. We fit
//! the window of past V values (mean m, variance s^2) with the scaled
//! chi-square of the same two moments (Satterthwaite): V ~ c chi2_nu with
//! c = s^2 / (2 m) and nu = 2 m^2 / s^2, and report the surprise of V(k),
//! b = -log10 P(chi2_nu > V(k) / c). An event is declared when the p-value
//! falls below p = false_alarms_per_hour / (3600 rate_hz), once per
//! excursion, and not again within the refractory period. Under the model,
//! each change-free tick fires with probability p, so the false-alarm rate
//! is at most the one the user set (clusters are merged by the refractory
//! period, which makes it lower still).
//!
//! **`cusum`** (two-sided CUSUM, Page 1954) runs on V standardised by the
//! same window statistics; **`page-hinkley`** on V's deviations from its
//! mean since the last alarm, in the window's standard deviations. Their
//! threshold `h` (or `lambda`) is the scenario's `detector.threshold`, which
//! `anticipate evaluate` calibrates on change-free streams to a false-alarm
//! rate, so that the comparison is fair.
//!
//! **`bocpd`** is Bayesian online change-point detection (Adams and MacKay
//! 2007) on the cube root of V standardised by the window (the cube root of
//! a chi-square-like variable is close to Gaussian, Wilson-Hilferty), with a
//! Gaussian model of unknown mean and precision per run (a weak
//! Normal-Gamma prior and its Student-t predictive, from the `rv` crate) and
//! a constant hazard of one change per 30 s. Its statistic is the posterior
//! probability P that the current run began within the last 0.1 s, counted
//! only when V is above the window's mean, reported as b = -log10(1 - P);
//! `threshold` applies to b. A step costs O(run lengths kept): runs longer
//! than 1 s are merged into one. The recursion is ours: the `changepoint`
//! crate's (0.15) stops its run-length loop once 1 - 10^-3 of the mass is
//! seen, leaving the shortest run lengths unshifted while it renormalises.
//! On ln V of chi-square noise that put spurious mass on "a change just
//! now": b up to 10 and 2,970 alarms in an hour at b > 6, where the full
//! recursion on the same stream gave b up to 3.4 and none.

use crate::detector::{DetectorOutput, EventDetector, WindowStats};
pub use crate::peak_ratio::PeakRatioDetector;
use serde::{Deserialize, Serialize};

/// Which detector a run uses (`[detector] method`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// The report's rule: |b| > threshold on a windowed z-score.
    #[default]
    Paper,
    /// Our calibrated detector: scaled chi-square surprise at a set false-alarm rate.
    Chi2,
    /// Two-sided CUSUM on the standardised V.
    Cusum,
    /// Page-Hinkley on the standardised V.
    PageHinkley,
    /// Bayesian online change-point detection on the cube root of V.
    Bocpd,
    /// Ours: V against its own peak over the last seconds, at a set false-alarm rate.
    PeakRatio,
}

impl Method {
    /// Every method, for evaluations.
    pub const ALL: [Method; 6] = [
        Method::Paper,
        Method::Chi2,
        Method::Cusum,
        Method::PageHinkley,
        Method::Bocpd,
        Method::PeakRatio,
    ];

    /// The name used in scenario files.
    pub fn name(self) -> &'static str {
        match self {
            Method::Paper => "paper",
            Method::Chi2 => "chi2",
            Method::Cusum => "cusum",
            Method::PageHinkley => "page-hinkley",
            Method::Bocpd => "bocpd",
            Method::PeakRatio => "peak-ratio",
        }
    }
}

/// What every detector is configured with.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DetectorParams {
    /// The method.
    pub method: Method,
    /// Window of past V values, samples (>= 2).
    pub window: usize,
    /// paper: b_event; cusum: h; page-hinkley: lambda (all in units of the
    /// window's standard deviation); bocpd: -log10(1 - P). chi2 and
    /// peak-ratio ignore it.
    pub threshold: f64,
    /// chi2 and peak-ratio: the false-alarm rate to keep, per hour of run.
    pub false_alarms_per_hour: f64,
    /// Ticks after an event during which no other is reported (not for paper).
    pub refractory_ticks: u64,
    /// Sampling rate, Hz (chi2 and peak-ratio turn the hourly rate into a per-tick one).
    pub rate_hz: f64,
    /// peak-ratio: samples of the hold whose maximum V is compared with
    /// (at least `peak_ratio::MIN_HOLD`, 4).
    pub hold: usize,
}

impl DetectorParams {
    /// The level of b above which an event fires (|b| for `paper`): the
    /// threshold for the methods that take one, and the one implied by the
    /// false-alarm rate for `chi2` (-log10 p) and `peak-ratio` (log10 r).
    pub fn b_threshold(&self) -> f64 {
        match self.method {
            Method::Chi2 => -(self.false_alarms_per_hour / (3600.0 * self.rate_hz))
                .clamp(1e-300, 0.5)
                .log10(),
            Method::PeakRatio => crate::peak_ratio::threshold_for(
                self.hold,
                self.rate_hz,
                self.false_alarms_per_hour,
            ),
            Method::Paper | Method::Cusum | Method::PageHinkley | Method::Bocpd => self.threshold,
        }
    }
}

/// When a statistic above its threshold becomes an event: once per
/// excursion, and not again within the refractory period.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Alarm {
    refractory_ticks: u64,
    above: bool,
    quiet_until: u64,
}

impl Alarm {
    /// An alarm with this refractory period.
    pub fn new(refractory_ticks: u64) -> Self {
        Self {
            refractory_ticks,
            above: false,
            quiet_until: 0,
        }
    }

    /// Whether tick `k`, whose statistic is above the threshold when
    /// `fire`, is an event.
    pub fn check(&mut self, k: u64, fire: bool) -> bool {
        let event = fire && !self.above && k >= self.quiet_until;
        self.above = fire;
        if event {
            self.quiet_until = k + self.refractory_ticks;
        }
        event
    }
}

/// The events a detector whose state does not depend on its threshold
/// (`bocpd`) reports over its statistic `b`, for any threshold: what
/// `anticipate evaluate` calibrates with, without running it again.
pub fn events_over(b: &[f64], threshold: f64, refractory_ticks: u64) -> Vec<u64> {
    let mut alarm = Alarm::new(refractory_ticks);
    (0..b.len() as u64)
        .filter(|&k| alarm.check(k, b[k as usize] > threshold))
        .collect()
}

/// Drift of CUSUM and Page-Hinkley, in window standard deviations.
const DRIFT: f64 = 0.5;

/// Any of the detectors, stepped the same way.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub enum Detector {
    /// The report's rule.
    Paper(EventDetector),
    /// chi2, CUSUM and Page-Hinkley share the window and the refractory bookkeeping.
    Other(OtherDetector),
    /// Bayesian online change-point detection.
    Bocpd(Box<BocpdDetector>),
    /// Ours: V against its recent peak.
    PeakRatio(PeakRatioDetector),
}
/// State of the chi2, CUSUM and Page-Hinkley detectors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OtherDetector {
    params: DetectorParams,
    window: WindowStats,
    /// The level b is compared with (`DetectorParams::b_threshold`).
    level: f64,
    alarm: Alarm,
    tick: u64,
    g_pos: f64,
    g_neg: f64,
    ph_up: f64,
    ph_up_min: f64,
    ph_down: f64,
    ph_down_max: f64,
    ph_n: f64,
    ph_mean: f64,
}

/// State of the `bocpd` detector: the run-length posterior of Adams and
/// MacKay's recursion, with one Gaussian sufficient statistic per run length
/// (the Normal-Gamma prior and its Student-t predictive are `rv`'s).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BocpdDetector {
    /// P(run length = i | data so far), i = 0, 1, ...
    runs: std::collections::VecDeque<f64>,
    /// The statistics of ln V over each run.
    stats: std::collections::VecDeque<rv::data::GaussianSuffStat>,
    prior: rv::dist::NormalGamma,
    hazard: f64,
    /// The window of ln V: a change counts only upwards (a worse prediction).
    window: WindowStats,
    /// Run lengths (ticks) counted as "a change just now".
    recent: usize,
    /// Longest run length kept; longer runs are merged into it.
    horizon: usize,
    threshold: f64,
    alarm: Alarm,
    tick: u64,
    /// Scratch for the log weights (allocated once).
    #[serde(skip)]
    log_w: Vec<f64>,
}

/// Expected run length between changes for `bocpd`, s.
const BOCPD_HAZARD_S: f64 = 30.0;
/// What counts as a recent run start for `bocpd`, s.
const BOCPD_RECENT_S: f64 = 0.1;
/// Longest run length `bocpd` keeps apart, s.
const BOCPD_HORIZON_S: f64 = 1.0;

impl BocpdDetector {
    fn new(p: DetectorParams) -> Self {
        let recent = ((BOCPD_RECENT_S * p.rate_hz).round() as usize).max(2);
        let horizon = ((BOCPD_HORIZON_S * p.rate_hz).round() as usize).max(4 * recent);
        Self {
            runs: std::collections::VecDeque::with_capacity(horizon + 1),
            stats: std::collections::VecDeque::with_capacity(horizon + 1),
            // A weak prior: ln V may sit anywhere from -700 to 0.
            prior: rv::dist::NormalGamma::new_unchecked(0.0, 1e-3, 1.0, 1.0),
            hazard: 1.0 / (BOCPD_HAZARD_S * p.rate_hz).max(2.0),
            window: WindowStats::new(p.window),
            recent,
            horizon,
            threshold: p.threshold,
            alarm: Alarm::new(p.refractory_ticks),
            tick: 0,
            log_w: Vec::with_capacity(horizon + 1),
        }
    }

    /// One step of the run-length recursion on `x`, in log space (a jump
    /// of V by orders of magnitude makes every predictive underflow).
    fn observe(&mut self, x: f64) {
        use rv::traits::{ConjugatePrior, SuffStat};
        if self.runs.is_empty() {
            self.runs.push_back(1.0);
            self.stats.push_back(rv::data::GaussianSuffStat::new());
        } else {
            self.log_w.clear();
            for (r, st) in self.runs.iter().zip(&self.stats) {
                let pp = self
                    .prior
                    .ln_pp(&x, &rv::data::DataOrSuffStat::SuffStat(st));
                self.log_w.push(r.ln() + pp);
            }
            let top = self.log_w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let mut change = 0.0;
            let mut total = 0.0;
            for (r, w) in self.runs.iter_mut().zip(&self.log_w) {
                let joint = (w - top).exp();
                change += joint * self.hazard;
                *r = joint * (1.0 - self.hazard);
                total += joint;
            }
            // Run length i becomes i + 1; a new run starts at 0.
            self.runs.push_front(change);
            self.stats.push_front(rv::data::GaussianSuffStat::new());
            if self.runs.len() > self.horizon + 1 {
                // The oldest run joins the next oldest (its statistics are
                // the longer run's, the one kept).
                let oldest = self.runs.pop_back().unwrap_or(0.0);
                if let Some(r) = self.runs.back_mut() {
                    *r += oldest;
                }
                let longest = self.stats.pop_back();
                if let (Some(longest), Some(kept)) = (longest, self.stats.back_mut()) {
                    *kept = longest;
                }
            }
            for r in self.runs.iter_mut() {
                *r /= total;
            }
        }
        for st in self.stats.iter_mut() {
            st.observe(&x);
        }
    }

    fn step(&mut self, v: f64) -> DetectorOutput {
        let k = self.tick;
        self.tick += 1;
        if !v.is_finite() || v < 0.0 {
            return DetectorOutput {
                b: 0.0,
                event: false,
            };
        }
        // The cube root of a chi-square-like V is close to Gaussian
        // (Wilson-Hilferty); standardised by the window, so that the prior
        // fits every scale of V.
        let c = v.cbrt();
        let ready = self.window.is_full();
        let (m, sd) = (self.window.mean(), self.window.std_dev());
        self.window.push(c);
        if !ready || sd <= 0.0 {
            return DetectorOutput {
                b: 0.0,
                event: false,
            };
        }
        let x = ((c - m) / sd).clamp(-1e6, 1e6);
        self.observe(x);
        let up = x > 0.0;
        let p_recent: f64 = self.runs.iter().take(self.recent).sum();
        let b = if up {
            (-(1.0 - p_recent).max(1e-300).log10()).clamp(0.0, 300.0)
        } else {
            0.0
        };
        let event = self.alarm.check(k, b > self.threshold);
        DetectorOutput { b, event }
    }
}

impl Detector {
    /// A detector of the given parameters.
    pub fn new(p: DetectorParams) -> Self {
        match p.method {
            Method::Paper => Detector::Paper(EventDetector::new(p.window, p.threshold)),
            Method::Bocpd => Detector::Bocpd(Box::new(BocpdDetector::new(p))),
            Method::PeakRatio => Detector::PeakRatio(PeakRatioDetector::new(
                p.hold,
                p.rate_hz,
                p.false_alarms_per_hour,
                p.refractory_ticks,
            )),
            _ => Detector::Other(OtherDetector {
                params: p,
                window: WindowStats::new(p.window),
                level: p.b_threshold(),
                alarm: Alarm::new(p.refractory_ticks),
                tick: 0,
                g_pos: 0.0,
                g_neg: 0.0,
                ph_up: 0.0,
                ph_up_min: 0.0,
                ph_down: 0.0,
                ph_down_max: 0.0,
                ph_n: 0.0,
                ph_mean: 0.0,
            }),
        }
    }

    /// Consumes V(k).
    pub fn step(&mut self, v: f64) -> DetectorOutput {
        match self {
            Detector::Paper(d) => d.step(v),
            Detector::Other(d) => d.step(v),
            Detector::Bocpd(d) => d.step(v),
            Detector::PeakRatio(d) => d.step(v),
        }
    }
}

impl OtherDetector {
    fn step(&mut self, v: f64) -> DetectorOutput {
        let k = self.tick;
        self.tick += 1;
        let ready = self.window.is_full();
        let (m, s) = (self.window.mean(), self.window.std_dev());
        self.window.push(v);
        if !ready || s <= 0.0 || !v.is_finite() {
            return DetectorOutput {
                b: 0.0,
                event: false,
            };
        }
        let z = (v - m) / s;
        let (b, fire) = match self.params.method {
            Method::Chi2 => {
                let b = chi2_surprise(v, m, s);
                (b, b > self.level)
            }
            Method::Cusum => {
                self.g_pos = (self.g_pos + z - DRIFT).max(0.0);
                self.g_neg = (self.g_neg - z - DRIFT).max(0.0);
                let g = self.g_pos.max(self.g_neg);
                (g, g > self.params.threshold)
            }
            Method::PageHinkley | Method::Paper | Method::Bocpd | Method::PeakRatio => {
                // Page-Hinkley as in the data-stream literature: deviations
                // from the mean since the last alarm (not the window's, which
                // would make it CUSUM), in window standard deviations.
                self.ph_n += 1.0;
                self.ph_mean += (v - self.ph_mean) / self.ph_n;
                let d = (v - self.ph_mean) / s;
                self.ph_up += d - DRIFT;
                self.ph_up_min = self.ph_up_min.min(self.ph_up);
                self.ph_down += d + DRIFT;
                self.ph_down_max = self.ph_down_max.max(self.ph_down);
                let g = (self.ph_up - self.ph_up_min).max(self.ph_down_max - self.ph_down);
                (g, g > self.params.threshold)
            }
        };
        let event = self.alarm.check(k, fire);
        if event {
            self.g_pos = 0.0;
            self.g_neg = 0.0;
            self.ph_up = 0.0;
            self.ph_up_min = 0.0;
            self.ph_down = 0.0;
            self.ph_down_max = 0.0;
            self.ph_n = 0.0;
            self.ph_mean = 0.0;
        }
        DetectorOutput { b, event }
    }
}

/// -log10 of the probability that a scaled chi-square with mean `m` and
/// standard deviation `s` exceeds `v` (0 for v at or below the mean's left
/// tail; capped at 300).
pub fn chi2_surprise(v: f64, m: f64, s: f64) -> f64 {
    if m <= 0.0 || s <= 0.0 || v <= 0.0 {
        return 0.0;
    }
    let nu = (2.0 * m * m / (s * s)).clamp(1e-3, 1e6);
    let c = m / nu;
    let q = statrs::function::gamma::gamma_ur(nu / 2.0, v / c / 2.0);
    if q > 0.0 {
        (-q.log10()).clamp(0.0, 300.0)
    } else {
        300.0
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    fn params(method: Method, threshold: f64) -> DetectorParams {
        DetectorParams {
            method,
            window: 200,
            threshold,
            false_alarms_per_hour: 1.0,
            refractory_ticks: 100,
            rate_hz: 100.0,
            hold: 400,
        }
    }

    /// V of `components` independent Gaussian components of std `sd`: a
    /// scaled chi-square (also the peak-ratio tests' noise).
    pub(crate) fn noise_v(rng: &mut rand_chacha::ChaCha8Rng, components: usize, sd: f64) -> f64 {
        (0..components)
            .map(|_| {
                let z: f64 = StandardNormal.sample(rng);
                0.5 * (sd * z).powi(2)
            })
            .sum()
    }

    #[test]
    fn chi2_surprise_matches_the_chi_square_tail_when_v_is_one() {
        // chi2 with 2 degrees of freedom: P(X > x) = exp(-x / 2).
        let (m, s) = (2.0, 2.0); // nu = 2, c = 1
        let b = chi2_surprise(6.0, m, s);
        assert!((b - 3.0 / std::f64::consts::LN_10).abs() < 1e-9, "{b}");
    }

    #[test]
    fn chi2_detector_keeps_its_false_alarm_rate_on_chi_square_noise() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut d = Detector::new(params(Method::Chi2, 0.0));
        // Ten simulated hours at 100 Hz.
        let events = (0..3_600_000)
            .filter(|_| d.step(noise_v(&mut rng, 4, 0.01)).event)
            .count();
        assert!(
            events <= 30,
            "{events} false alarms in 10 h at a set rate of 1 per hour"
        );
    }

    /// What `--restart` relies on: a detector saved mid-run (bincode, as
    /// the checkpoints are) goes on exactly as the one that was not.
    #[test]
    fn every_detector_resumes_identically_from_its_checkpoint() {
        let config = bincode::config::standard();
        for m in Method::ALL {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
            let mut d = Detector::new(params(m, 3.0));
            let v: Vec<f64> = (0..3000u64)
                .map(|k| noise_v(&mut rng, 4, if k >= 2000 { 0.1 } else { 0.01 }))
                .collect();
            for x in &v[..1500] {
                d.step(*x);
            }
            let bytes = bincode::serde::encode_to_vec(&d, config).unwrap_or_default();
            let (mut resumed, _): (Detector, usize) =
                bincode::serde::decode_from_slice(&bytes, config)
                    .unwrap_or_else(|e| panic!("{}: {e}", m.name()));
            for (k, x) in v[1500..].iter().enumerate() {
                let (a, b) = (d.step(*x), resumed.step(*x));
                assert!(
                    a.b.to_bits() == b.b.to_bits() && a.event == b.event,
                    "{} differs {k} ticks after the checkpoint",
                    m.name()
                );
            }
        }
    }

    #[test]
    fn every_detector_finds_a_jump_in_the_error() {
        for (m, th) in [
            (Method::Paper, 3.0),
            (Method::Chi2, 0.0),
            (Method::Cusum, 10.0),
            (Method::PageHinkley, 10.0),
            (Method::Bocpd, 5.0),
            (Method::PeakRatio, 0.0),
        ] {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
            let mut d = Detector::new(params(m, th));
            let mut first = None;
            for k in 0..2000u64 {
                let sd = if k >= 1000 { 0.1 } else { 0.01 };
                if d.step(noise_v(&mut rng, 4, sd)).event && k >= 1000 && first.is_none() {
                    first = Some(k);
                }
            }
            let f = first.unwrap_or(u64::MAX);
            assert!(
                (1000..1010).contains(&f),
                "{}: first event at {f}",
                m.name()
            );
        }
    }
}
