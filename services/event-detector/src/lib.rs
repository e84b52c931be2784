//! `event-detector`: a thin shell over `model::EventDetector`.

use anticipation::ipc::{Exit, Flow, wait_loop};
use anticipation::model::detectors::Detector;
use anticipation::samples::{
    AdaptiveSample, DetectionSample, EventSample, FLAG_INPUT_REJECTED, Header,
};
use anticipation::stage::STARTUP;
use anticipation::stage::{self, Stage, StageArgs, StageError};
use std::time::Duration;

/// Runs the detector until its last tick is published and read.
pub fn run(args: &StageArgs) -> Result<Exit, StageError> {
    let st = Stage::open(args, "event-detector")?;
    let s = &st.scenario;
    let input = st
        .ipc
        .subscribe::<AdaptiveSample>("event-detector", true, true)?;
    input.await_publisher(STARTUP)?;
    let mut detections = st.publish::<DetectionSample>()?;
    let mut events = st.publish::<EventSample>()?;
    let mut model = Detector::new(s.detector_params());
    let last = st.last_tick;
    let mut count = 0u64;
    let mut done = false;

    let exit = wait_loop::<StageError>(&[&input], |_| {
        input.drain::<StageError>(|a| {
            let received_ns = anticipation::clock::now_ns();
            let header = Header {
                received_ns,
                flags: 0,
                ..a.header
            };
            if a.v.is_finite() && !stage::rejected(&a) {
                let d = model.step(a.v);
                detections.send(DetectionSample {
                    header,
                    b: d.b,
                    event: u32::from(d.event),
                    reserved: 0,
                })?;
                if d.event {
                    count += 1;
                    events.send(EventSample {
                        header,
                        b: d.b,
                        v: a.v,
                        count,
                    })?;
                }
            } else {
                // A held (rejected) V is not a new observation of the error.
                let header = Header {
                    flags: FLAG_INPUT_REJECTED,
                    ..header
                };
                detections.send(DetectionSample {
                    header,
                    b: 0.0,
                    event: 0,
                    reserved: 0,
                })?;
            }
            done |= a.header.tick >= last;
            Ok(())
        })?;
        detections.flush()?;
        events.flush()?;
        Ok(if done { Flow::Stop } else { Flow::Wait(None) })
    })?;
    if !done {
        return Ok(exit);
    }
    drop(input);
    Ok(stage::linger(
        &[&detections, &events],
        Duration::from_secs(10),
    ))
}
