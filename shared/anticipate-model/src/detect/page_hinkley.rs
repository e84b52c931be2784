//! **`page-hinkley`** runs on V's deviations from its mean since the last
//! alarm, in the window's standard deviations; its threshold `lambda` is the
//! scenario's `detector.threshold` (calibrated by `anticipate evaluate` as for
//! `cusum`).

use super::{DRIFT, DetectorOutput, DetectorParams, QUIET, Windowed};
use serde::{Deserialize, Serialize};

/// State of the `page-hinkley` detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PageHinkleyDetector {
    window: Windowed,
    /// The threshold lambda, in window standard deviations.
    lambda: f64,
    up: f64,
    up_min: f64,
    down: f64,
    down_max: f64,
    n: f64,
    mean: f64,
}

impl PageHinkleyDetector {
    /// A detector of these parameters.
    pub fn new(p: &DetectorParams) -> Self {
        Self {
            window: Windowed::new(p),
            lambda: p.threshold,
            up: 0.0,
            up_min: 0.0,
            down: 0.0,
            down_max: 0.0,
            n: 0.0,
            mean: 0.0,
        }
    }

    /// Consumes V(k).
    pub fn step(&mut self, v: f64) -> DetectorOutput {
        let (k, Some((_, s))) = self.window.observe(v) else {
            return QUIET;
        };
        // Page-Hinkley as in the data-stream literature: deviations from
        // the mean since the last alarm (not the window's, which would make
        // it CUSUM), in window standard deviations.
        self.n += 1.0;
        self.mean += (v - self.mean) / self.n;
        let d = (v - self.mean) / s;
        self.up += d - DRIFT;
        self.up_min = self.up_min.min(self.up);
        self.down += d + DRIFT;
        self.down_max = self.down_max.max(self.down);
        let g = (self.up - self.up_min).max(self.down_max - self.down);
        let event = self.window.alarm.check_v(k, g > self.lambda, v);
        if event {
            (self.up, self.up_min, self.down, self.down_max) = (0.0, 0.0, 0.0, 0.0);
            (self.n, self.mean) = (0.0, 0.0);
        }
        DetectorOutput { b: g, event }
    }
}
