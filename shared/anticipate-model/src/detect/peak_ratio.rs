//! The `peak-ratio` detector (ours): V against its own recent peak.
//!
//! **Why.** Between changes V is sensor noise plus the decaying learning
//! transient of the last change. That transient is a damped oscillation:
//! for each velocity component Chen's rule gives e' = (alpha - theta) - e,
//! alpha' = -gamma e, so e follows s^2 + s + gamma = 0, and V ~ e^-t
//! sin^2(omega t) with omega = sqrt(gamma - 1/4). Its peaks come every
//! pi / omega (3.6 s at gamma = 1), each e^(-pi / omega) (1/37) of the one
//! before. So without a change V does not rise above its maximum over the
//! last few seconds but by noise, at any noise level and however recent the
//! last change; after a change of plane it grows far beyond it (the
//! velocity error grows linearly, V quadratically). A window's mean and
//! variance instead are dominated by the transient's older, larger values,
//! which is where windowed detectors miss a change that comes 15 s after
//! the previous one.
//!
//! **The statistic.** For a scale L (one sample, and the mean of the last
//! four), R_L(k) = S_L(k) / M_L(k): S_L(k) is the mean of V over the last L
//! ticks and M_L(k) the maximum of S_L over the `hold` ticks that end a gap
//! g = 0.3 s before k (so that a rise in progress is not its own
//! reference). b(k) = log10 max(R_1, R_4); V below 1e-20 counts as 1e-20
//! (the rounding noise of a synchronised response). It is scale-free:
//! nothing about the noise level is estimated. The single sample reacts
//! first to a large jump; the four-sample mean, whose noise is smaller,
//! sooner to a rise out of strong noise. An event fires when b rises above
//! log10 r, once per excursion and not again within the refractory period.
//! O(1) amortised per tick (a monotone deque per scale for the running
//! maximum); no allocation after construction.
//!
//! **Calibration to a false-alarm rate.** Suppose V(k) and the samples of
//! the hold are independent exponential variables (V made of two Gaussian
//! components of equal variance: a chi-square with 2 degrees of freedom).
//! Whatever their scale, for the single sample and a hold of n,
//!
//! P(R_1 > r) = E[exp(-r M)] = n! Gamma(r + 1) / Gamma(n + r + 1)
//!
//! (M, the maximum of n unit exponentials, has P(M <= m) = (1 - e^-m)^n;
//! substitute u = e^-m and the integral is n B(r + 1, n)). For the
//! four-sample mean S_4(k) ~ Gamma(4) and M_4 is at least the maximum of the
//! floor(n / 4) disjoint four-sample means of the hold, so P(R_4 > r) is at
//! most the record probability of Gamma(4) over that many independent
//! blocks, which we integrate numerically. We take the r at which the sum of
//! the two is p = false_alarms_per_hour / (3600 rate_hz). The expected
//! number of ticks above r per hour is then at most the set rate, whatever
//! the dependence between ticks, and events are fewer still (one per
//! excursion, refractory). With more Gaussian components of V (our e has
//! four, and V's moments on change-free runs give 4.0 degrees of freedom)
//! the tails of the ratios are lighter, so the set rate is an upper bound;
//! with a single dominant component it is exceeded. Set to 1 per hour, on
//! 20 h of independent chi-square noise: 0.75 events per hour with two
//! components, none with four, 4.35 with one (`cargo run --release -p
//! anticipation --example peak_ratio_rate`).
//!
//! **`smooth-peak-ratio`** is the same ratio of one scale only, the mean
//! of V over `SMOOTH_S` (0.15 s) against the maximum of such means over
//! the hold: its noise is a fraction of the single sample's, so a change
//! whose V rises by half again, too little for the single sample's
//! threshold, clears its own, at up to 0.15 s more delay on a large jump.
//! Its model takes V's four Gaussian components as they are (each sample
//! Gamma(2), the mean of L of them Gamma(2L)) rather than the bound of two,
//! since a bound loose by the power L would leave it blind: the record
//! probability of Gamma(2L) over the hold's floor(n / L) disjoint means.
//! On V it is conservative (the hold's overlapping means lie above the
//! disjoint ones; V's samples, correlated over 0.15 s, pull the other way):
//! on the evaluation's change-free runs a setting of 9 to 25 keeps 1 false
//! alarm an hour, so the detector is meant to be calibrated on change-free
//! runs (`anticipate evaluate` does: EVALUATION.md, the stress regime).
//!
//! **Its assumption** is the shape of the learning transient: the hold
//! (`detector.hold_s`, 4 s) must outlast the half-period pi / omega between
//! the transient's peaks of V, or a later peak of the same transient is
//! taken for a change.

use super::{Alarm, DetectorOutput};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Gap between the tick tested and the newest sample of the hold, s.
pub const GAP_S: f64 = 0.3;
/// V below this counts as this.
pub const V_FLOOR: f64 = 1e-20;
/// The scales: V itself and the mean of its last four samples.
const SCALES: [usize; 2] = [1, 4];
/// The shortest hold, samples: one block of the longest scale.
pub const MIN_HOLD: usize = SCALES[1];
/// `smooth-peak-ratio`'s one scale, s.
pub const SMOOTH_S: f64 = 0.15;

/// `smooth-peak-ratio`'s scale at `rate_hz`, samples (at least one).
pub fn smooth_len(rate_hz: f64) -> usize {
    ((SMOOTH_S * rate_hz).round() as usize).max(1)
}

/// P(X > r max(Y_1..Y_m)) for independent unit exponentials:
/// m! Gamma(r + 1) / Gamma(m + r + 1).
fn exponential_record(m: usize, r: f64) -> f64 {
    use statrs::function::gamma::ln_gamma;
    let m = m as f64;
    (ln_gamma(m + 1.0) + ln_gamma(r + 1.0) - ln_gamma(m + r + 1.0)).exp()
}

/// Gamma(k)'s survival, e^-y sum_{j<k} y^j / j!.
fn gamma_survival(shape: usize, y: f64) -> f64 {
    let (mut term, mut sum) = (1.0, 0.0);
    for j in 0..shape {
        if j > 0 {
            term *= y / j as f64;
        }
        sum += term;
    }
    (-y).exp() * sum
}

/// P(X > r max(Y_1..Y_m)) for independent Gamma(`shape`) variables (the
/// sum of `shape` exponentials), as a function of r: Simpson's rule over
/// the density of the maximum, m F(y)^(m-1) f(y), times P(X > r y); 1 when
/// there is nothing to exceed. The density of the maximum does not depend
/// on r and is worked out once, for the bisection's many r.
struct GammaRecord {
    shape: usize,
    h: f64,
    /// At each point of the grid, the density of the maximum (`None` where
    /// F(y) rounds to 0: no mass, and P(X > r y) not evaluated there).
    max_density: Vec<Option<f64>>,
}

impl GammaRecord {
    fn new(shape: usize, m: usize) -> Self {
        if m == 0 {
            return Self {
                shape,
                h: 0.0,
                max_density: Vec::new(),
            };
        }
        let m = m as f64;
        // Gamma(k)'s density, y^(k-1) e^-y / (k-1)!.
        let density = |y: f64| {
            let mut term = (-y).exp();
            for j in 1..shape {
                term *= y / j as f64;
            }
            term
        };
        // The mass of Gamma(k) lies within k + 12 sqrt(k) (60 for k = 4).
        let spread = (shape as f64 - 4.0).max(0.0);
        let (n, top) = (4000, 60.0 + 2.0 * m.ln() + spread + 12.0 * spread.sqrt());
        let h = top / n as f64;
        let max_density = (0..=n)
            .map(|i| {
                let x = i as f64 * h;
                let s = gamma_survival(shape, x);
                (s < 1.0).then(|| m * ((m - 1.0) * (-s).ln_1p()).exp() * density(x))
            })
            .collect();
        Self {
            shape,
            h,
            max_density,
        }
    }

    fn at(&self, r: f64) -> f64 {
        let Some(n) = self.max_density.len().checked_sub(1) else {
            return 1.0;
        };
        let h = self.h;
        let sum: f64 = self
            .max_density
            .iter()
            .enumerate()
            .map(|(i, d)| {
                let w = if i == 0 || i == n {
                    1.0
                } else if i % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                w * d.map_or(0.0, |d| d * gamma_survival(self.shape, r * (i as f64 * h)))
            })
            .sum();
        sum * h / 3.0
    }
}

/// The probability per tick that b exceeds log10 r with a hold of `n`
/// samples under the model, as a function of r: the two scales' record
/// probabilities summed (the four-sample scale's sums are Gamma(4)).
fn false_alarm(n: usize) -> impl Fn(f64) -> f64 {
    let four = GammaRecord::new(4, n / SCALES[1]);
    move |r| exponential_record(n, r) + four.at(r)
}

/// The probability per tick that b exceeds log10 `r` with a hold of `n`
/// samples under the model.
pub fn false_alarm_probability(n: usize, r: f64) -> f64 {
    false_alarm(n)(r)
}

/// The ratio r at which `false_alarm_probability(n, r)` is `p`.
pub fn record_ratio(n: usize, p: f64) -> f64 {
    ratio_at(p, false_alarm(n))
}

/// The r at which the decreasing `probability(r)` is `p`.
fn ratio_at(p: f64, probability: impl Fn(f64) -> f64) -> f64 {
    let p = p.clamp(1e-300, 1.0);
    // The probability falls from 1 or 2 at r = 0; bracket, then bisect.
    let (mut lo, mut hi) = (0.0, 1.0);
    while probability(hi) > p && hi < 1e6 {
        lo = hi;
        hi *= 2.0;
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if probability(mid) > p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi
}

/// log10 r, the threshold on b, for a hold of `hold_len` samples (at least
/// `MIN_HOLD`) at `rate_hz` and a set rate of `false_alarms_per_hour`.
pub fn threshold_for(hold_len: usize, rate_hz: f64, false_alarms_per_hour: f64) -> f64 {
    record_ratio(
        hold_len.max(MIN_HOLD),
        false_alarms_per_hour / (3600.0 * rate_hz),
    )
    .log10()
}

/// `smooth-peak-ratio`'s threshold on b, log10 r: a hold of `hold_len`
/// samples (at least one scale) at `rate_hz`, a set rate of
/// `false_alarms_per_hour`, the Gamma(2L) record over the hold's disjoint
/// means of L samples.
pub fn smooth_threshold_for(hold_len: usize, rate_hz: f64, false_alarms_per_hour: f64) -> f64 {
    let len = smooth_len(rate_hz);
    let blocks = hold_len.max(len) / len;
    let p = false_alarms_per_hour / (3600.0 * rate_hz);
    let record = GammaRecord::new(2 * len, blocks);
    ratio_at(p, |r| record.at(r)).log10()
}

/// One scale: the mean of the last `len` samples against its maximum over the hold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Scale {
    len: usize,
    /// The last `len` samples.
    recent: VecDeque<f64>,
    /// The last `gap` means, oldest first, not yet in the hold.
    pending: VecDeque<f64>,
    /// (tick, mean) over the hold, means strictly decreasing: the front is the maximum.
    hold: VecDeque<(u64, f64)>,
}

impl Scale {
    fn new(len: usize, gap: usize, hold_len: usize) -> Self {
        Self {
            len,
            recent: VecDeque::with_capacity(len + 1),
            pending: VecDeque::with_capacity(gap + 1),
            hold: VecDeque::with_capacity(hold_len + 1),
        }
    }

    /// log10(S(k) / M(k)) before x(k) enters the hold, if the hold has a maximum.
    fn step(&mut self, k: u64, x: f64, gap: usize, hold_len: usize) -> Option<f64> {
        self.recent.push_back(x);
        if self.recent.len() > self.len {
            self.recent.pop_front();
        }
        let mean = self.recent.iter().sum::<f64>() / self.recent.len() as f64;
        let ratio = self.hold.front().map(|&(_, peak)| (mean / peak).log10());
        self.pending.push_back(mean);
        if self.pending.len() > gap {
            let entering = self.pending.pop_front().unwrap_or(mean);
            let j = k - gap as u64;
            while self.hold.back().is_some_and(|&(_, y)| y <= entering) {
                self.hold.pop_back();
            }
            self.hold.push_back((j, entering));
            while self
                .hold
                .front()
                .is_some_and(|&(i, _)| i + hold_len as u64 <= j)
            {
                self.hold.pop_front();
            }
        }
        ratio
    }
}

/// State of the `peak-ratio` detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeakRatioDetector {
    scales: Vec<Scale>,
    gap: usize,
    hold_len: usize,
    /// log10 r: the threshold on b.
    threshold: f64,
    alarm: Alarm,
    tick: u64,
}

impl PeakRatioDetector {
    /// A detector whose hold has `hold_len` samples (at least `MIN_HOLD`)
    /// at `rate_hz`, firing at `false_alarms_per_hour` under the exponential model.
    pub fn new(
        hold_len: usize,
        rate_hz: f64,
        false_alarms_per_hour: f64,
        refractory_ticks: u64,
    ) -> Self {
        let hold_len = hold_len.max(MIN_HOLD);
        let threshold = threshold_for(hold_len, rate_hz, false_alarms_per_hour);
        Self::of_scales(&SCALES, hold_len, rate_hz, threshold, refractory_ticks)
    }

    /// `smooth-peak-ratio`: the one scale of `SMOOTH_S`, its own threshold.
    pub fn smooth(
        hold_len: usize,
        rate_hz: f64,
        false_alarms_per_hour: f64,
        refractory_ticks: u64,
    ) -> Self {
        let len = smooth_len(rate_hz);
        let hold_len = hold_len.max(len);
        let threshold = smooth_threshold_for(hold_len, rate_hz, false_alarms_per_hour);
        Self::of_scales(&[len], hold_len, rate_hz, threshold, refractory_ticks)
    }

    fn of_scales(
        scales: &[usize],
        hold_len: usize,
        rate_hz: f64,
        threshold: f64,
        refractory_ticks: u64,
    ) -> Self {
        let gap = ((GAP_S * rate_hz).round() as usize).max(SCALES[1]);
        Self {
            scales: scales
                .iter()
                .map(|l| Scale::new(*l, gap, hold_len))
                .collect(),
            gap,
            hold_len,
            threshold,
            alarm: Alarm::new(refractory_ticks),
            tick: 0,
        }
    }

    /// The detector with V at or below `v_min` never firing.
    pub fn needing(mut self, v_min: f64) -> Self {
        self.alarm = self.alarm.needing(v_min);
        self
    }

    /// The threshold on b, log10 r.
    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    /// Consumes V(k).
    pub fn step(&mut self, v: f64) -> DetectorOutput {
        let k = self.tick;
        self.tick += 1;
        if !v.is_finite() {
            return DetectorOutput {
                b: 0.0,
                event: false,
            };
        }
        let x = v.max(V_FLOOR);
        let (gap, hold_len) = (self.gap, self.hold_len);
        let mut b = f64::NEG_INFINITY;
        for s in &mut self.scales {
            if let Some(r) = s.step(k, x, gap, hold_len) {
                b = b.max(r);
            }
        }
        // Every scale's hold is full (and its mean complete) from here on.
        let longest = self.scales.iter().map(|s| s.len).max().unwrap_or(1);
        let ready = k >= (gap + hold_len + longest) as u64;
        let b = if ready { b } else { 0.0 };
        let event = self.alarm.check_v(k, b > self.threshold, v);
        DetectorOutput { b, event }
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::noise_v as chi2_v;
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn record_probabilities_match_their_closed_forms() {
        // n = 1: P(X > r Y) = 1 / (r + 1) for two unit exponentials.
        assert!((exponential_record(1, 3.0) - 0.25).abs() < 1e-12);
        // r = 1: the newest of m + 1 exchangeable samples is the largest
        // with probability 1 / (m + 1), for any distribution.
        for m in [1, 10, 92, 1000] {
            let want = 1.0 / (m as f64 + 1.0);
            for (shape, got) in [
                (1, exponential_record(m, 1.0)),
                (4, GammaRecord::new(4, m).at(1.0)),
                (60, GammaRecord::new(60, m).at(1.0)),
            ] {
                assert!((got / want - 1.0).abs() < 1e-6, "{shape} {m}: {got}");
            }
        }
        // Gamma(2) against Gamma(2), m = 1, r = 2: P(Beta(2, 2) > 2/3) = 7 / 27.
        let got = GammaRecord::new(2, 1).at(2.0);
        assert!((got - 7.0 / 27.0).abs() < 1e-6, "{got}");
        // Gamma(4) against Gamma(4), m = 1, r = 2: P(X > 2Y) =
        // P(Beta(4, 4) < 1/3) = sum_{j=4..7} C(7, j) 2^(7-j) / 3^7 = 379 / 2187.
        let got = GammaRecord::new(4, 1).at(2.0);
        assert!((got - 379.0 / 2187.0).abs() < 1e-6, "{got}");
        // The threshold meets its probability; 1 per hour at 100 Hz with a 4 s hold.
        let p = 1.0 / 360_000.0;
        let r = record_ratio(400, p);
        assert!((false_alarm_probability(400, r) / p - 1.0).abs() < 1e-6);
        assert!((2.3..2.6).contains(&r), "{r}");
    }

    #[test]
    fn the_hold_is_the_maximum_of_the_samples_a_gap_before() {
        // The single-sample scale alone: gap = 3 samples at 10 Hz, hold of
        // 5, so the hold of tick k is ticks k-8 ..= k-4.
        let mut s = Scale::new(1, 3, 5);
        let v = [
            1.0, 8.0, 2.0, 3.0, 4.0, 1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0,
        ];
        let b: Vec<Option<f64>> = (0..v.len()).map(|k| s.step(k as u64, v[k], 3, 5)).collect();
        assert_eq!(&b[..4], &[None; 4]);
        let ratio = |k: usize, peak: f64| (b[k].unwrap_or(f64::NAN) - (v[k] / peak).log10()).abs();
        // k = 8: hold = ticks 0..=4, peak 8; k = 9: ticks 1..=5, peak 8;
        // k = 10: ticks 2..=6, peak 4; k = 12: ticks 4..=8, peak 4.
        for (k, peak) in [(8, 8.0), (9, 8.0), (10, 4.0), (12, 4.0)] {
            assert!(ratio(k, peak) < 1e-12, "k = {k}: {:?}", b[k]);
        }
        // The four-sample scale compares means: at k = 12 its mean is 2 and
        // the largest mean of ticks 1..=8 (means of k-3..=k) is (8+2+3+4)/4.
        let mut s = Scale::new(4, 3, 5);
        let b: Vec<Option<f64>> = (0..v.len()).map(|k| s.step(k as u64, v[k], 3, 5)).collect();
        let want = (2.0f64 / (17.0 / 4.0)).log10();
        assert!(
            (b[12].unwrap_or(f64::NAN) - want).abs() < 1e-12,
            "{:?}",
            b[12]
        );
    }

    /// Events per hour on `hours` of independent chi-square noise.
    fn alarms_per_hour(components: usize, hours: f64, seed: u64) -> f64 {
        alarms_per_hour_of(
            PeakRatioDetector::new(400, 100.0, 1.0, 100),
            components,
            hours,
            seed,
        )
    }

    fn alarms_per_hour_of(
        mut d: PeakRatioDetector,
        components: usize,
        hours: f64,
        seed: u64,
    ) -> f64 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let ticks = (hours * 360_000.0) as usize;
        let events = (0..ticks)
            .filter(|_| d.step(chi2_v(&mut rng, components, 0.01)).event)
            .count();
        events as f64 / hours
    }

    #[test]
    fn keeps_its_false_alarm_rate_on_two_and_four_component_noise() {
        // The model is exact for two components; 10 h at a set rate of 1/h:
        // Poisson(10) stays below 22 with probability 0.9997.
        let two = alarms_per_hour(2, 10.0, 7);
        assert!(two <= 2.2, "{two} per hour with two components");
        let four = alarms_per_hour(4, 10.0, 8);
        assert!(four <= two.max(1.0), "{four} per hour with four components");
    }

    #[test]
    fn ignores_a_decaying_learning_transient_and_finds_a_change_within_it() {
        // V of a damped oscillation (gamma = 1) from a change at t = 0, then
        // a second change 15 s later whose error grows linearly; noise 1e-3.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut d = PeakRatioDetector::new(400, 100.0, 1.0, 100);
        let omega = 0.75f64.sqrt();
        let mut events = Vec::new();
        for k in 0..3000u64 {
            let t = k as f64 / 100.0;
            let e1 = 0.8 * (-t / 2.0).exp() * (omega * t).sin() / omega;
            let e2 = if t >= 15.0 { 0.8 * (t - 15.0) } else { 0.0 };
            let v = 0.5 * (e1 + e2).powi(2) + chi2_v(&mut rng, 4, 1e-3);
            if d.step(v).event {
                events.push(k);
            }
        }
        assert_eq!(events.len(), 1, "{events:?}");
        assert!((1500..1520).contains(&events[0]), "{events:?}");
    }

    #[test]
    fn the_smooth_scale_keeps_its_rate_on_four_components_and_finds_a_threefold_rise() {
        // Its model is exact for independent four-component V but for the
        // hold's overlapping means; 10 h at a set rate of 1/h.
        let smooth = || PeakRatioDetector::smooth(400, 100.0, 1.0, 100);
        let rate = alarms_per_hour_of(smooth(), 4, 10.0, 12);
        assert!(rate <= 2.2, "{rate} per hour");
        // V three times its level for 1 s: the 0.15 s mean clears its
        // threshold (log10 r about 0.2) within half a second.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        let mut d = smooth();
        let events: Vec<u64> = (0..20_000u64)
            .filter(|k| {
                let level = if (10_000..10_100).contains(k) {
                    3.0
                } else {
                    1.0
                };
                d.step(level * chi2_v(&mut rng, 4, 0.01)).event
            })
            .collect();
        assert_eq!(events.len(), 1, "{events:?}");
        assert!((10_000..10_050).contains(&events[0]), "{events:?}");
    }
}
