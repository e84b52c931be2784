//! Mean and standard deviation over a sliding window of V, exact and O(1)
//! amortised: the statistics the report's detector and the windowed peers use.

use serde::{Deserialize, Serialize};

/// Count, mean and sum of squared deviations of a set of samples. Combining
/// two sets (Chan, Golub and LeVeque) never subtracts a sample back out, so
/// the statistics stay as exact as a two-pass computation even when V spans
/// thirty orders of magnitude within one window.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
struct Moments {
    n: f64,
    mean: f64,
    m2: f64,
}

impl Moments {
    fn one(x: f64) -> Self {
        Self {
            n: 1.0,
            mean: x,
            m2: 0.0,
        }
    }

    fn merge(a: Self, b: Self) -> Self {
        if a.n == 0.0 {
            return b;
        }
        if b.n == 0.0 {
            return a;
        }
        let n = a.n + b.n;
        let delta = b.mean - a.mean;
        Self {
            n,
            mean: a.mean + delta * (b.n / n),
            m2: a.m2 + b.m2 + delta * delta * (a.n * b.n / n),
        }
    }
}

/// Mean and population standard deviation of the last `capacity` samples,
/// in amortised O(1) per sample with no allocation after construction: a
/// sliding-window aggregation on two stacks. The window is split into an
/// older "front" part, for which suffix aggregates are kept, and a newer
/// "back" part with one running aggregate; when the front runs empty the back
/// becomes the new front (one pass of `capacity` merges every `capacity`
/// samples).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WindowStats {
    values: Vec<f64>,
    /// suffix[i]: aggregate of the front from ring slot i to the front's end.
    suffix: Vec<Moments>,
    head: usize,
    len: usize,
    front_len: usize,
    back: Moments,
}

impl WindowStats {
    /// A window of `capacity` samples (at least 1).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            values: vec![0.0; capacity],
            suffix: vec![Moments::default(); capacity],
            head: 0,
            len: 0,
            front_len: 0,
            back: Moments::default(),
        }
    }

    /// The number of samples held (at most the capacity).
    pub fn len(&self) -> usize {
        self.len
    }

    /// True before the first push.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// True once the window holds `capacity` samples.
    pub fn is_full(&self) -> bool {
        self.len == self.values.len()
    }

    /// Adds a sample, dropping the oldest once the window is full.
    pub fn push(&mut self, x: f64) {
        let cap = self.values.len();
        if self.len == cap {
            if self.front_len == 0 {
                self.flip();
            }
            self.head = (self.head + 1) % cap;
            self.len -= 1;
            self.front_len -= 1;
        }
        let slot = (self.head + self.len) % cap;
        self.values[slot] = x;
        self.len += 1;
        self.back = Moments::merge(self.back, Moments::one(x));
    }

    /// Makes every sample of the back part the front, newest first.
    fn flip(&mut self) {
        let cap = self.values.len();
        let mut acc = Moments::default();
        for i in (0..self.len).rev() {
            let slot = (self.head + i) % cap;
            acc = Moments::merge(Moments::one(self.values[slot]), acc);
            self.suffix[slot] = acc;
        }
        self.front_len = self.len;
        self.back = Moments::default();
    }

    fn total(&self) -> Moments {
        if self.front_len == 0 {
            self.back
        } else {
            Moments::merge(self.suffix[self.head], self.back)
        }
    }

    /// The mean of the samples held (0 when empty).
    pub fn mean(&self) -> f64 {
        self.total().mean
    }

    /// The population standard deviation of the samples held (0 when empty).
    pub fn std_dev(&self) -> f64 {
        let t = self.total();
        if t.n == 0.0 {
            0.0
        } else {
            (t.m2 / t.n).max(0.0).sqrt()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn two_pass(xs: &[f64]) -> (f64, f64) {
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
        (mean, var.sqrt())
    }

    #[test]
    fn window_statistics_match_a_two_pass_computation_on_random_data() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
        for &cap in &[1usize, 2, 7, 100] {
            let mut w = WindowStats::new(cap);
            let mut all = Vec::new();
            for i in 0..1000 {
                // Values over many orders of magnitude, as V has.
                let scale = 10f64.powi(-(i % 40));
                let x = rng.random::<f64>() * scale + if i % 13 == 0 { 5.0 } else { 0.0 };
                w.push(x);
                all.push(x);
                let tail = &all[all.len().saturating_sub(cap)..];
                let (m, s) = two_pass(tail);
                assert_eq!(w.len(), tail.len());
                assert!(
                    (w.mean() - m).abs() <= 1e-12 * m.abs().max(1e-300),
                    "cap {cap} i {i}: {} vs {m}",
                    w.mean()
                );
                assert!(
                    (w.std_dev() - s).abs() <= 1e-9 * s.max(1e-300),
                    "cap {cap} i {i}: {} vs {s}",
                    w.std_dev()
                );
            }
        }
    }

    #[test]
    fn window_statistics_stay_exact_after_a_large_value_leaves_the_window() {
        let mut w = WindowStats::new(10);
        w.push(1e6);
        let small: Vec<f64> = (0..30).map(|i| 1e-20 * f64::from(i % 3)).collect();
        for &x in &small {
            w.push(x);
        }
        let (m, s) = two_pass(&small[20..]);
        assert!((w.mean() - m).abs() < 1e-32, "{} vs {m}", w.mean());
        assert!((w.std_dev() - s).abs() < 1e-32, "{} vs {s}", w.std_dev());
    }
}
