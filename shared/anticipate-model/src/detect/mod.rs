//! Change detectors on the prediction-error stream V: the report's rule
//! (`paper`), our calibrated detectors (`peak_ratio`, recommended, its
//! `smooth-peak-ratio` for heavy noise, and `chi2`) and three standard
//! peers (`cusum`, `page_hinkley`, `bocpd`), one file each. All but
//! `bocpd` are O(1) per tick (amortised); none allocates after
//! construction. `Detector` holds any of them, one variant per method.

mod bocpd;
mod chi2;
mod cusum;
pub mod gated;
mod page_hinkley;
mod paper;
pub mod peak_ratio;
mod window;

pub use bocpd::BocpdDetector;
pub use chi2::{Chi2Detector, chi2_surprise};
pub use cusum::CusumDetector;
pub use gated::Gated;
pub use page_hinkley::PageHinkleyDetector;
pub use paper::EventDetector;
pub use peak_ratio::PeakRatioDetector;
pub use window::WindowStats;

use serde::{Deserialize, Serialize};

/// What the detector publishes at tick k.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DetectorOutput {
    /// b(k) = (V(k) - mu) / sigma (eq. 16), dimensionless; 0 while the window
    /// is not yet full or when sigma = 0.
    pub b: f64,
    /// True at the tick where |b| rises above the threshold: one event per
    /// excursion, not one per sample above it.
    pub event: bool,
}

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
    /// Ours: the mean of V over 0.15 s against its own peak, for heavy noise
    /// and small changes; meant to be calibrated (`peak_ratio::SMOOTH_S`).
    SmoothPeakRatio,
}

impl Method {
    /// Every method, for evaluations.
    pub const ALL: [Method; 7] = [
        Method::Paper,
        Method::Chi2,
        Method::Cusum,
        Method::PageHinkley,
        Method::Bocpd,
        Method::PeakRatio,
        Method::SmoothPeakRatio,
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
            Method::SmoothPeakRatio => "smooth-peak-ratio",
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
    /// window's standard deviation); bocpd: -log10(1 - P). chi2 and the
    /// peak-ratios ignore it.
    pub threshold: f64,
    /// chi2 and the peak-ratios: the false-alarm rate to keep, per hour of run.
    pub false_alarms_per_hour: f64,
    /// Ticks after an event during which no other is reported (not for paper).
    pub refractory_ticks: u64,
    /// Sampling rate, Hz (chi2 and the peak-ratios turn the hourly rate into a per-tick one).
    pub rate_hz: f64,
    /// The peak-ratios: samples of the hold whose maximum V is compared with
    /// (at least `peak_ratio::MIN_HOLD`, 4, and one smooth-peak-ratio scale).
    pub hold: usize,
    /// V at or below this never makes an event (0: no bound; not `paper`,
    /// the report's rule). With a camera `Scenario::detector_params` sets it
    /// to ten times the V of the tracker's resolution (docs/detection.md,
    /// "Through the camera").
    pub v_min: f64,
}

impl DetectorParams {
    /// The level of b above which an event fires (|b| for `paper`): the
    /// threshold for the methods that take one, and the one implied by the
    /// false-alarm rate for `chi2` (-log10 p) and the peak-ratios (log10 r).
    pub fn b_threshold(&self) -> f64 {
        match self.method {
            Method::Chi2 => -(self.false_alarms_per_hour / (3600.0 * self.rate_hz))
                .clamp(1e-300, 0.5)
                .log10(),
            Method::PeakRatio => {
                peak_ratio::threshold_for(self.hold, self.rate_hz, self.false_alarms_per_hour)
            }
            Method::SmoothPeakRatio => peak_ratio::smooth_threshold_for(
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
    /// V at or below this never fires (`DetectorParams::v_min`; 0: no such bound).
    v_min: f64,
}

impl Alarm {
    /// An alarm with this refractory period.
    pub fn new(refractory_ticks: u64) -> Self {
        Self {
            refractory_ticks,
            above: false,
            quiet_until: 0,
            v_min: 0.0,
        }
    }

    /// The alarm with V at or below `v_min` never firing (0: any V fires).
    pub fn needing(mut self, v_min: f64) -> Self {
        self.v_min = v_min;
        self
    }

    /// `check` of a statistic that `fire`s at V(k) = `v`: with a `v_min`,
    /// only when V is above it.
    pub fn check_v(&mut self, k: u64, fire: bool, v: f64) -> bool {
        let big_enough = self.v_min <= 0.0 || v > self.v_min;
        self.check(k, fire && big_enough)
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
/// (`bocpd`, the peak-ratios) reports over its statistic `b` of the V stream
/// `v`, for any threshold, with its `v_min` (`Alarm::check_v`): what
/// `anticipate evaluate` calibrates with, without running it again.
pub fn events_over(
    b: &[f64],
    v: &[f64],
    threshold: f64,
    refractory_ticks: u64,
    v_min: f64,
) -> Vec<u64> {
    let mut alarm = Alarm::new(refractory_ticks).needing(v_min);
    (0..b.len().min(v.len()))
        .filter(|&k| alarm.check_v(k as u64, b[k] > threshold, v[k]))
        .map(|k| k as u64)
        .collect()
}

/// Drift of CUSUM and Page-Hinkley, in window standard deviations.
const DRIFT: f64 = 0.5;

/// Any of the detectors, stepped the same way: one variant per `Method`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub enum Detector {
    /// The report's rule.
    Paper(EventDetector),
    /// Ours: the scaled chi-square surprise at a set false-alarm rate.
    Chi2(Chi2Detector),
    /// Two-sided CUSUM on the standardised V.
    Cusum(CusumDetector),
    /// Page-Hinkley on the standardised V.
    PageHinkley(PageHinkleyDetector),
    /// Bayesian online change-point detection.
    Bocpd(Box<BocpdDetector>),
    /// Ours: V against its recent peak.
    PeakRatio(PeakRatioDetector),
}

impl Detector {
    /// A detector of the given parameters.
    pub fn new(p: DetectorParams) -> Self {
        match p.method {
            Method::Paper => Detector::Paper(EventDetector::new(p.window, p.threshold)),
            Method::Chi2 => Detector::Chi2(Chi2Detector::new(&p)),
            Method::Cusum => Detector::Cusum(CusumDetector::new(&p)),
            Method::PageHinkley => Detector::PageHinkley(PageHinkleyDetector::new(&p)),
            Method::Bocpd => Detector::Bocpd(Box::new(BocpdDetector::new(p))),
            Method::PeakRatio => Detector::PeakRatio(
                PeakRatioDetector::new(
                    p.hold,
                    p.rate_hz,
                    p.false_alarms_per_hour,
                    p.refractory_ticks,
                )
                .needing(p.v_min),
            ),
            Method::SmoothPeakRatio => Detector::PeakRatio(
                PeakRatioDetector::smooth(
                    p.hold,
                    p.rate_hz,
                    p.false_alarms_per_hour,
                    p.refractory_ticks,
                )
                .needing(p.v_min),
            ),
        }
    }

    /// Consumes V(k).
    pub fn step(&mut self, v: f64) -> DetectorOutput {
        match self {
            Detector::Paper(d) => d.step(v),
            Detector::Chi2(d) => d.step(v),
            Detector::Cusum(d) => d.step(v),
            Detector::PageHinkley(d) => d.step(v),
            Detector::Bocpd(d) => d.step(v),
            Detector::PeakRatio(d) => d.step(v),
        }
    }
}

/// What the windowed detectors (`chi2`, `cusum`, `page-hinkley`) share:
/// the window of past V, the alarm and the tick count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Windowed {
    window: WindowStats,
    alarm: Alarm,
    tick: u64,
}

impl Windowed {
    fn new(p: &DetectorParams) -> Self {
        Self {
            window: WindowStats::new(p.window),
            alarm: Alarm::new(p.refractory_ticks).needing(p.v_min),
            tick: 0,
        }
    }

    /// Tick k of V(k): the mean and standard deviation of the values before
    /// k, once the window is full (and its spread not zero); V(k) then joins
    /// the window.
    fn observe(&mut self, v: f64) -> (u64, Option<(f64, f64)>) {
        let k = self.tick;
        self.tick += 1;
        let ready = self.window.is_full();
        let (m, s) = (self.window.mean(), self.window.std_dev());
        self.window.push(v);
        (k, (ready && s > 0.0 && v.is_finite()).then_some((m, s)))
    }
}

/// The output of a tick without a statistic.
const QUIET: DetectorOutput = DetectorOutput {
    b: 0.0,
    event: false,
};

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
            v_min: 0.0,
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
    fn below_v_min_nothing_fires_and_above_it_a_rise_still_does() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        // Noise about a five-thousandth of the bound, with a thirtyfold
        // jump in it: the plain peak-ratio fires on the jump, the bounded
        // one does not.
        let bounded = DetectorParams {
            v_min: 1e-4,
            ..params(Method::PeakRatio, 0.0)
        };
        let (mut plain, mut low) = (
            Detector::new(params(Method::PeakRatio, 0.0)),
            Detector::new(bounded),
        );
        let (mut fired_plain, mut fired_low) = (0, 0);
        for k in 0..20_000 {
            let jump = if (10_000..10_050).contains(&k) {
                30.0
            } else {
                1.0
            };
            let v = jump * noise_v(&mut rng, 4, 1e-4);
            fired_plain += usize::from(plain.step(v).event);
            fired_low += usize::from(low.step(v).event);
        }
        assert!(
            fired_plain >= 1 && fired_low == 0,
            "{fired_plain} {fired_low}"
        );
        // A change that lifts V far above the bound is still found.
        let mut low = Detector::new(bounded);
        let found = (0..20_000).any(|k| {
            let v = if k < 10_000 {
                noise_v(&mut rng, 4, 1e-4)
            } else {
                1e-2
            };
            low.step(v).event && k >= 10_000
        });
        assert!(found);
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
            (Method::SmoothPeakRatio, 0.0),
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
