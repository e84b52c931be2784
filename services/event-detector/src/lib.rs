//! `event-detector`: a thin shell over `model::EventDetector`.

use anticipate_ipc::ipc::{Exit, Flow, wait_loop};
use anticipate_ipc::samples::{
    AdaptiveSample, DetectionSample, EventSample, FLAG_INPUT_REJECTED, Header,
};
use anticipate_ipc::stage::STARTUP;
use anticipate_ipc::stage::{self, Checkpoints, Stage, StageArgs, StageError};
use anticipate_model::detectors::Detector;
use std::time::Duration;

/// Everything the detector carries from tick to tick (what a checkpoint saves).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Progress {
    model: Detector,
    /// Events reported so far.
    count: u64,
}

/// Runs the detector until its last tick is published and read.
pub fn run(args: &StageArgs) -> Result<Exit, StageError> {
    let st = Stage::open(args, "event-detector")?;
    let s = &st.scenario;
    let ckpt = Checkpoints::new(args, &st, "event-detector")?;
    let input = st
        .ipc
        .subscribe::<AdaptiveSample>("event-detector", true, true)?;
    input.await_publisher(STARTUP)?;
    let mut detections = st.publish::<DetectionSample>()?;
    let mut events = st.publish::<EventSample>()?;
    let mut p = Progress {
        model: Detector::new(s.detector_params()),
        count: 0,
    };
    if let Some(saved) = ckpt.resume(&mut [&mut detections, &mut events], &[&input])? {
        p = saved;
    }
    ckpt.await_resume(&st.ipc)?;
    let last = st.last_tick;
    let mut done = false;

    let wake = ckpt.wake_set(&[&input]);
    let exit = wait_loop::<StageError>(&wake, |_| {
        ckpt.serve(&st.ipc, &[&input], &mut [&mut detections, &mut events])?;
        input.drain::<StageError>(|a| {
            let received_ns = anticipate_ipc::clock::now_ns();
            let header = Header {
                received_ns,
                flags: 0,
                ..a.header
            };
            if a.v.is_finite() && !stage::rejected(&a) {
                let d = p.model.step(a.v);
                detections.send(DetectionSample {
                    header,
                    b: d.b,
                    event: u32::from(d.event),
                    reserved: 0,
                })?;
                if d.event {
                    p.count += 1;
                    events.send(EventSample {
                        header,
                        b: d.b,
                        v: a.v,
                        count: p.count,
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
            let tick = a.header.tick;
            ckpt.save_if_due(tick, &[&detections, &events], &[&input], &p)?;
            done |= tick >= last;
            Ok(())
        })?;
        if done {
            events.finished();
        }
        detections.flush()?;
        events.flush()?;
        Ok(if done { Flow::Stop } else { Flow::Wait(None) })
    })?;
    if !done {
        return Ok(exit);
    }
    drop(input);
    ckpt.linger(
        &st.ipc,
        &mut [&mut detections, &mut events],
        Duration::from_secs(10),
    )
}
