//! `launch --bag FILE --camera TOPIC [--control TOPIC]`: the scenario of a
//! run on a rosbag2 recording. The bag is read through once and every
//! message of its two topics checked before anything is written or
//! spawned (a broken bag: exit 2 naming the topic and the message); the
//! scenario's `[source]` then names it, its `[camera]` takes the images'
//! size and encoding (bgr8 is passed on as rgb8), and the run is as long
//! as the bag has frames. `launch --camera TOPIC [--control TOPIC]`
//! without a bag: a live camera on ROS 2 (real time only).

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
    let usage = |m: String| Failure::usage(anyhow!(m));
    if let Some(topic) = args.camera.as_ref().filter(|_| args.bag.is_none()) {
        scenario.source = Some(SourceConfig {
            bag: None,
            camera_topic: topic.clone(),
            control_topic: args.control.clone(),
        });
    }
    match &scenario.source {
        Some(s) if s.is_live() && args.lockstep => {
            return Err(usage(format!(
                "a live camera ({}) runs in real time only: its images come at the camera's pace, and lock-step would wait for a frame that is not ours to make (drop --lockstep; --bag FILE runs a recording in lock-step)",
                s.camera_topic
            )));
        }
        Some(s) if !s.is_live() && args.bag.is_none() => {
            return Err(usage(
                "a [source] with a bag runs from launch --lockstep --bag FILE --camera TOPIC (which checks the bag first)".into(),
            ));
        }
        _ => {}
    }
    let Some(file) = &args.bag else {
        return live(scenario).map(|()| None);
    };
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
        bag: Some(spec.file.clone()),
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

/// A live camera's scenario (`--camera` without `--bag`): checked, and
/// said; nothing to do without a `[source]`.
fn live(scenario: &Scenario) -> Result<(), Failure> {
    let Some(src) = &scenario.source else {
        return Ok(());
    };
    let Some(cam) = &scenario.camera else {
        return Err(Failure::usage(anyhow!(
            "a live camera ({}) needs a scenario with a [camera] (its size, encoding and metres a pixel, and its tracker), e.g. --scenario deploy/scenarios/camera.toml",
            src.camera_topic
        )));
    };
    scenario
        .validate("--camera")
        .map_err(|e| Failure::usage(anyhow!("{e}")))?;
    eprintln!(
        "anticipate: a live camera on ROS 2: {} x {} {:?} images on {} at {} Hz, {} (no ground truth)",
        cam.width,
        cam.height,
        cam.encoding,
        src.camera_topic,
        scenario.time.rate_hz,
        match &src.control_topic {
            Some(t) => format!("the control to the pan-tilt on {t}"),
            None => "no pan-tilt".to_owned(),
        }
    );
    Ok(())
}
