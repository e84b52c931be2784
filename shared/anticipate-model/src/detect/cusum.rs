//! **`cusum`** (two-sided CUSUM, Page 1954) runs on V standardised by the
//! window statistics; its threshold `h` is the scenario's `detector.threshold`,
//! which `anticipate evaluate` calibrates on change-free streams to a
//! false-alarm rate, so that the comparison with the other detectors is fair.

use super::{DRIFT, DetectorOutput, DetectorParams, QUIET, Windowed};
use serde::{Deserialize, Serialize};

/// State of the `cusum` detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CusumDetector {
    window: Windowed,
    /// The threshold h, in window standard deviations.
    h: f64,
    g_pos: f64,
    g_neg: f64,
}

impl CusumDetector {
    /// A detector of these parameters.
    pub fn new(p: &DetectorParams) -> Self {
        Self {
            window: Windowed::new(p),
            h: p.threshold,
            g_pos: 0.0,
            g_neg: 0.0,
        }
    }

    /// Consumes V(k).
    pub fn step(&mut self, v: f64) -> DetectorOutput {
        let (k, Some((m, s))) = self.window.observe(v) else {
            return QUIET;
        };
        let z = (v - m) / s;
        self.g_pos = (self.g_pos + z - DRIFT).max(0.0);
        self.g_neg = (self.g_neg - z - DRIFT).max(0.0);
        let g = self.g_pos.max(self.g_neg);
        let event = self.window.alarm.check_v(k, g > self.h, v);
        if event {
            self.g_pos = 0.0;
            self.g_neg = 0.0;
        }
        DetectorOutput { b: g, event }
    }
}
