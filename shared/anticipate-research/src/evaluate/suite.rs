//! The suite's scenarios: drawn from a seed, in the report's neighbourhood
//! or from the harder ranges of the stress regime.

use anticipate_model::Scenario;
use anticipate_model::scenario::SegmentConfig;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// The longest perception delay of the stress regime, s: within the
/// anticipating loop's bound.
pub const MAX_DELAY_S: f64 = 0.9;

/// The ranges the suite's scenarios are drawn from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Regime {
    /// The report's neighbourhood (EVALUATION.md's suite): slopes 5 to 40
    /// degrees, consecutive planes at least 5 apart, perception noise 0 to
    /// 0.05, delays 10 to 100 ticks at 100 Hz, learning rate 1.
    #[default]
    Report,
    /// Harder: consecutive planes only 3 degrees apart, perception noise to
    /// 0.1, learning rates 0.5 to 2, delays 10 to 130 ticks (at most
    /// `MAX_DELAY_S`), rates 50 to 200 Hz.
    Stress,
}

impl Regime {
    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Regime::Report => "report",
            Regime::Stress => "stress",
        }
    }
}

impl std::str::FromStr for Regime {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "report" => Ok(Regime::Report),
            "stress" => Ok(Regime::Stress),
            _ => Err(format!("{s:?} is not a regime: report or stress")),
        }
    }
}

/// A random scenario of the suite (or a change-free one, with one plane),
/// seen through the camera with `camera_noise`, if given.
pub(super) fn random_scenario(
    rng: &mut ChaCha8Rng,
    change_free_s: Option<f64>,
    camera_noise: Option<f64>,
    regime: Regime,
) -> Scenario {
    let mut s = Scenario::paper();
    let stress = regime == Regime::Stress;
    let apart = if stress { 3.0 } else { 5.0 };
    let planes = if change_free_s.is_some() {
        1
    } else {
        rng.random_range(2..=6)
    };
    let mut slopes: Vec<f64> = Vec::with_capacity(planes);
    while slopes.len() < planes {
        let x: f64 = rng.random_range(5.0..=40.0);
        if slopes.last().is_none_or(|p: &f64| (x - p).abs() >= apart) {
            slopes.push(x);
        }
    }
    let mut total = 0.0;
    s.world.segments = slopes
        .iter()
        .enumerate()
        .map(|(i, slope)| {
            // The first plane leaves the responses 40 s to learn from rest.
            let d: f64 = if i == 0 {
                rng.random_range(40.0..=60.0)
            } else {
                rng.random_range(15.0..=40.0)
            };
            total += d;
            SegmentConfig {
                slope_deg: *slope,
                duration_s: (i + 1 < planes).then_some(d.round()),
                length_m: None,
            }
        })
        .collect();
    s.time.duration_s = change_free_s.unwrap_or(total.round());
    s.perception.noise_std = rng.random_range(0.0..=0.05);
    s.perception.delay_ticks = rng.random_range(10..=100);
    s.perception.seed = rng.random();
    if stress {
        // Drawn after the report's own, which then stay as they were.
        s.perception.noise_std = rng.random_range(0.0..=0.1);
        s.perception.delay_ticks = rng.random_range(10..=130);
        s.response.learning_rate = rng.random_range(0.5..=2.0);
        s.time.rate_hz = rng.random_range(50.0..=200.0f64).round();
        // Within the loop's delay bound (0.97 s at the report's gains,
        // EVALUATION.md's delay sweep): beyond it the anticipating loop
        // diverges (the ball 10^39 m off at 112 ticks of 64 Hz, 1.75 s) and
        // no detector has anything to find.
        let bound = (MAX_DELAY_S * s.time.rate_hz).floor() as u64;
        s.perception.delay_ticks = s.perception.delay_ticks.min(bound);
    }
    if let Some(noise) = camera_noise {
        // No draw of its own: the same scenarios as in the state mode.
        s.camera = Some(anticipate_model::camera::CameraConfig {
            noise,
            seed: s.perception.seed,
            ..Default::default()
        });
        s.perception.noise_std = 0.0;
    }
    s
}
