//! **`chi2`** (ours, the first design). V = 1/2 |e|^2 is a sum of squares,
//! not a normal variable: with Gaussian perception noise each component of e is close to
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

use super::{DetectorOutput, DetectorParams, QUIET, Windowed};
use serde::{Deserialize, Serialize};

/// State of the `chi2` detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Chi2Detector {
    window: Windowed,
    /// The level b is compared with (`DetectorParams::b_threshold`).
    level: f64,
}

impl Chi2Detector {
    /// A detector of these parameters.
    pub fn new(p: &DetectorParams) -> Self {
        Self {
            window: Windowed::new(p),
            level: p.b_threshold(),
        }
    }

    /// Consumes V(k).
    pub fn step(&mut self, v: f64) -> DetectorOutput {
        let (k, Some((m, s))) = self.window.observe(v) else {
            return QUIET;
        };
        let b = chi2_surprise(v, m, s);
        let event = self.window.alarm.check_v(k, b > self.level, v);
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
