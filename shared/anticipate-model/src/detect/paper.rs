//! The event detector of Event Segmentation Theory as the report casts it
//! (eq. 16): b(k) = (V(k) - mu) / sigma over the W values of V before k, and
//! an event boundary when |b| rises above the threshold.

use super::{DetectorOutput, WindowStats};
use serde::{Deserialize, Serialize};

/// The report's detector: a window of W values of V and a threshold b_event.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventDetector {
    window: WindowStats,
    threshold: f64,
    above: bool,
}

impl EventDetector {
    /// A detector over `window` samples (W >= 2) with threshold `threshold`
    /// (b_event > 0; report: 3).
    pub fn new(window: usize, threshold: f64) -> Self {
        Self {
            window: WindowStats::new(window),
            threshold,
            above: false,
        }
    }

    /// Consumes V(k): b(k) against the W values before k, then V(k) joins the window.
    pub fn step(&mut self, v: f64) -> DetectorOutput {
        let sigma = self.window.std_dev();
        let b = if self.window.is_full() && sigma > 0.0 {
            (v - self.window.mean()) / sigma
        } else {
            0.0
        };
        let above = b.abs() > self.threshold;
        let event = above && !self.above;
        self.above = above;
        self.window.push(v);
        DetectorOutput { b, event }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detector_reports_one_event_per_excursion_above_the_threshold() {
        let mut d = EventDetector::new(4, 3.0);
        let mut events = Vec::new();
        let series = [
            1.0, 2.0, 1.0, 2.0, 1.0, 100.0, 200.0, 1.0, 2.0, 1.0, 2.0, 1.0, 2.0, 1.0, 2.0, 500.0,
        ];
        for (k, v) in series.iter().enumerate() {
            if d.step(*v).event {
                events.push(k);
            }
        }
        assert_eq!(events, vec![5, 15]);
    }

    #[test]
    fn detector_reports_b_zero_until_the_window_is_full_and_when_sigma_is_zero() {
        let mut d = EventDetector::new(3, 3.0);
        for _ in 0..3 {
            assert_eq!(d.step(1.0).b, 0.0);
        }
        let out = d.step(50.0);
        assert_eq!(
            (out.b, out.event),
            (0.0, false),
            "sigma of three equal values is 0"
        );
    }
}
