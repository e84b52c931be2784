//! `launch --bag FILE --camera TOPIC [--control TOPIC]`: the scenario of a
//! run on a rosbag2 recording. The bag is read through once and every
//! message of its two topics checked before anything is written or
//! spawned (a broken bag: exit 2 naming the topic and the message); the
//! scenario's `[source]` then names it, its `[camera]` takes the images'
//! size and encoding (bgr8 is passed on as rgb8), and the run is as long
//! as the bag has frames.

use super::LaunchArgs;
use anticipate_contract::failure::Failure;
use anticipate_model::Scenario;
use anticipate_model::camera::Encoding;
use anticipate_model::scenario::SourceConfig;
use anticipate_recording::bag::{self, BagSpec};
use anyhow::anyhow;

/// With `--bag`: `scenario` made the bag's run, and each frame's stamp
/// (for the events of summary.json); without, unchanged and none.
pub(super) fn apply(
    args: &LaunchArgs,
    scenario: &mut Scenario,
) -> Result<Option<Vec<u64>>, Failure> {
    let Some(file) = &args.bag else {
        return Ok(None);
    };
    let usage = |m: String| Failure::usage(anyhow!(m));
    if !args.lockstep {
        return Err(usage(
            "--bag runs in lock-step only (add --lockstep): the recording's camera is not ours to steer, so the run is open loop, paced by the pipeline".into(),
        ));
    }
    let Some(cam) = scenario.camera.as_mut() else {
        return Err(usage(
            "--bag needs a scenario with a [camera] (its metres a pixel and its tracker), e.g. --scenario deploy/scenarios/camera.toml".into(),
        ));
    };
    let file = std::path::absolute(file).map_err(|e| usage(format!("{}: {e}", file.display())))?;
    let spec = BagSpec {
        file,
        camera: args.camera.clone().unwrap_or_default(),
        control: args.control.clone(),
    };
    let checked = bag::check(&spec).map_err(|e| usage(e.to_string()))?;
    cam.width = checked.width;
    cam.height = checked.height;
    cam.encoding = match checked.encoding.as_str() {
        "mono8" => Encoding::Mono8,
        _ => Encoding::Rgb8,
    };
    scenario.time.duration_s = checked.frames() as f64 / scenario.time.rate_hz;
    scenario.source = Some(SourceConfig {
        bag: spec.file.clone(),
        camera_topic: spec.camera.clone(),
        control_topic: spec.control.clone(),
    });
    scenario
        .validate("--bag")
        .map_err(|e| usage(format!("{}: {e}", spec.file.display())))?;
    eprintln!(
        "anticipate: {}: {} frames {} x {} {} on {}{} (no ground truth)",
        spec.file.display(),
        checked.frames(),
        checked.width,
        checked.height,
        checked.encoding,
        spec.camera,
        match &spec.control {
            Some(t) => format!(", {} controls on {t}", checked.controls.len()),
            None => ", no control".to_owned(),
        }
    );
    Ok(Some(checked.frame_stamps))
}
