//! What each scenario of the suite was and what each detector setting made
//! of it (evaluation.json's `scenarios`): which changes a method missed, on
//! which planes, and whether the ball was in the camera's frame.

use anticipate_model::Scenario;
use anticipate_model::output::{CameraCounts, TraceRow};
use serde::Serialize;
use std::collections::BTreeMap;

/// A scenario as it ran, besides its V stream.
#[derive(Debug, Clone, Serialize)]
pub struct Scene {
    /// The planes' slopes, degrees, in order.
    pub slopes_deg: Vec<f64>,
    /// The perception delay tau, ticks.
    pub delay_ticks: u64,
    /// The rate, Hz.
    pub rate_hz: f64,
    /// The perception's noise (0 through the camera) and its seed (the
    /// camera's too): with the slopes, tau and the changes the whole
    /// scenario, to run again with `anticipate simulate`.
    pub noise_std: f64,
    /// The seed.
    pub seed: u64,
    /// The learning rate gamma.
    pub learning_rate: f64,
    /// The changes of plane, s.
    pub changes_s: Vec<f64>,
    /// How far the ball got from the image centre, m: the largest |pos1|
    /// and |pos2| of x.
    pub max_image_offset_m: [f64; 2],
    /// Through the camera: ticks at which the ball's centre lay outside
    /// the frame (`null` in the state mode).
    pub ticks_out_of_frame: Option<u64>,
    /// Through the camera: how often the tracker lost the ball and found it
    /// again, and the frames without it (`null` in the state mode).
    pub camera: Option<CameraCounts>,
}

/// The scene of a scenario's run.
pub(super) fn scene(s: &Scenario, rows: &[TraceRow], camera: Option<CameraCounts>) -> Scene {
    let max = |i: usize| rows.iter().map(|r| r.x[i].abs()).fold(0.0, f64::max);
    let rate = s.time.rate_hz;
    Scene {
        slopes_deg: s.world.segments.iter().map(|g| g.slope_deg).collect(),
        delay_ticks: s.perception.delay_ticks,
        rate_hz: rate,
        noise_std: s.perception.noise_std,
        seed: s.perception.seed,
        learning_rate: s.response.learning_rate,
        changes_s: rows
            .windows(2)
            .filter(|w| w[1].segment != w[0].segment)
            .map(|w| w[1].tick as f64 / rate)
            .collect(),
        max_image_offset_m: [max(2), max(3)],
        ticks_out_of_frame: s.camera.as_ref().map(|c| {
            let half = |px: u32| f64::from(px) / 2.0 * c.metres_per_pixel;
            let (w, h) = (half(c.width), half(c.height));
            rows.iter()
                .filter(|r| r.x[2].abs() > w || r.x[3].abs() > h)
                .count() as u64
        }),
        camera,
    }
}

/// One scenario of the suite and each detector setting's result on it.
#[derive(Debug, Clone, Serialize)]
pub struct ScenarioDetail {
    /// The scenario.
    #[serde(flatten)]
    pub scene: Scene,
    /// Per detector setting (the names of `results`): each change's
    /// detection delay beyond tau, s, `null` where it was missed.
    pub delays_beyond_tau_s: BTreeMap<String, Vec<Option<f64>>>,
    /// Per detector setting: false alarms in the scenario.
    pub false_alarms: BTreeMap<String, usize>,
}

/// The details of the suite's scenarios from their scenes and, per
/// setting (`names`), what it scored on each (`scored[setting][scenario]`).
pub(super) fn details(
    scenes: &[&Scene],
    names: &[&str],
    scored: &[Vec<super::PerScenario>],
) -> Vec<ScenarioDetail> {
    scenes
        .iter()
        .enumerate()
        .map(|(i, scene)| {
            let settings = || {
                names
                    .iter()
                    .zip(scored)
                    .map(|(n, per)| ((*n).to_owned(), &per[i]))
            };
            ScenarioDetail {
                scene: (*scene).clone(),
                delays_beyond_tau_s: settings().map(|(n, p)| (n, p.delays.clone())).collect(),
                false_alarms: settings().map(|(n, p)| (n, p.false_alarms)).collect(),
            }
        })
        .collect()
}
