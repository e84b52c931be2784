//! The detector as the loop runs it: only on V of measured ticks. A tick
//! whose x_tau is not a measurement (the ball lost, `Quality::measured`)
//! neither fires nor enters the statistic; after `RESTART_S` or more of
//! such ticks the first measured one starts the detector again as at the
//! run's start (the learning restarts from a re-synchronised y*, whose
//! transient is not a change of the drive). A shorter gap (frames a live
//! camera missed) only pauses it: a detector restarted at every missed
//! frame would spend the run warming up.

use super::{Detector, DetectorOutput, DetectorParams, QUIET};
use serde::{Deserialize, Serialize};

/// Ticks without a measurement after which the detector starts afresh, s.
pub const RESTART_S: f64 = 1.0;

/// `RESTART_S` in ticks of `dt` s, at least 1.
fn restart_ticks(dt: f64) -> u64 {
    ((RESTART_S / dt).round() as u64).max(1)
}

/// At a measured tick after `paused` ticks without one (reset to 0):
/// whether the gap lasted `RESTART_S` or more, so that what follows starts
/// afresh. The one rule of the detector and of the adaptive response
/// (`AdaptiveResponse::pause`); worked out only after a gap, not at every
/// tick.
pub fn ends_long_gap(paused: &mut u64, dt: f64) -> bool {
    let gap = std::mem::take(paused);
    gap > 0 && gap >= restart_ticks(dt)
}

/// A `Detector` that pauses without a measurement.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Gated {
    params: DetectorParams,
    detector: Detector,
    /// Consecutive ticks without a measurement so far.
    paused: u64,
}

impl Gated {
    /// The detector of `params`, at its start.
    pub fn new(params: DetectorParams) -> Self {
        Self {
            params,
            detector: Detector::new(params),
            paused: 0,
        }
    }

    /// V(k), and whether x_tau(k) was a measurement.
    pub fn step(&mut self, v: f64, measured: bool) -> DetectorOutput {
        if !measured {
            self.paused = self.paused.saturating_add(1);
            return QUIET;
        }
        if ends_long_gap(&mut self.paused, 1.0 / self.params.rate_hz) {
            self.detector = Detector::new(self.params);
        }
        self.detector.step(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::Method;

    #[test]
    fn a_paused_detector_never_fires_and_starts_again_afresh() {
        let p = DetectorParams {
            method: Method::Paper,
            window: 10,
            threshold: 3.0,
            false_alarms_per_hour: 1.0,
            refractory_ticks: 0,
            rate_hz: 100.0,
            hold: 400,
            v_min: 0.0,
        };
        let mut d = Gated::new(p);
        let mut plain = Detector::new(p);
        // Measured ticks: the same as the plain detector.
        for k in 0..30 {
            let v = 1.0 + 0.01 * f64::from(k % 3);
            assert_eq!(d.step(v, true), plain.step(v));
        }
        // A short gap (under RESTART_S): no event, b 0, and it goes on as
        // the plain detector does without those ticks.
        let out = d.step(1e9, false);
        assert!(!out.event && out.b == 0.0);
        for k in 0..5 {
            let v = 1.0 + 0.01 * f64::from(k % 3);
            assert_eq!(d.step(v, true), plain.step(v));
        }
        // A huge V for a second without a measurement: no event, b 0.
        for _ in 0..100 {
            let out = d.step(1e9, false);
            assert!(!out.event && out.b == 0.0);
        }
        // Then a fresh start: its window fills again before any b.
        let mut fresh = Detector::new(p);
        for k in 0..30 {
            let v = 5.0 + f64::from(k % 2);
            assert_eq!(d.step(v, true), fresh.step(v));
        }
    }
}
