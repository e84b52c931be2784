//! `bocpd` is Bayesian online change-point detection (Adams and MacKay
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

use super::{Alarm, DetectorOutput, DetectorParams, WindowStats};
use serde::{Deserialize, Serialize};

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
    /// A detector of these parameters.
    pub fn new(p: DetectorParams) -> Self {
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
            alarm: Alarm::new(p.refractory_ticks).needing(p.v_min),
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

    /// Consumes V(k).
    pub fn step(&mut self, v: f64) -> DetectorOutput {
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
        let event = self.alarm.check_v(k, b > self.threshold, v);
        DetectorOutput { b, event }
    }
}
