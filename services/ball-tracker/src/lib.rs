//! `ball-tracker`: the `Stage` over `model::camera::Tracker`. Finds the
//! ball in each frame of `frame` (the centroid of the bright pixels) and
//! publishes the image-plane state its alpha-beta filter estimates on
//! `measured`, which the delay line reads (docs/camera.md). A frame not of
//! the scenario's camera, or one its source refused, is not tracked: the
//! last measurement is repeated, flagged `FLAG_INPUT_REJECTED`; a source's
//! miss (`FLAG_DEADLINE_MISSED`) stays flagged. In real time it sleeps until shortly
//! before the next frame is due and looks for it from then on without
//! sleeping (`Flow::Poll`): its wake-up is then off the control loop's path.

use anticipate_contract::samples::{
    FLAG_BALL_NOT_FOUND, FLAG_DEADLINE_MISSED, FLAG_INPUT_REJECTED,
};
use anticipate_contract::samples::{FrameHeader, Header, MeasuredSample, array4};
use anticipate_ipc::ipc::{Flow, Frame, TransferError};
use anticipate_ipc::stage::{self, Context, Frames, Out, Sent, Stage};
use anticipate_model::camera::Tracker;

/// Everything the tracker carries from frame to frame.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Tracking {
    tracker: Tracker,
    /// The header every frame must have (tick and times aside).
    expected: FrameHeader,
    /// The last measurement published.
    last: Option<MeasuredSample>,
    rejected: u64,
}

impl Stage for Tracking {
    const NAME: &'static str = "ball-tracker";
    const ABOUT: &'static str = "The tracker: finds the ball in each camera frame and publishes the image-plane state it measured (with a [camera] only).";
    type Inputs = (Frames,);
    type Outputs = (MeasuredSample,);

    fn new(cx: &Context) -> Self {
        let cam = cx.scenario.camera.clone().unwrap_or_default();
        Self {
            tracker: Tracker::new(&cam, cx.scenario.dt()),
            expected: FrameHeader::for_camera(&cam, Default::default(), [0.0; 2]),
            last: None,
            rejected: 0,
        }
    }

    fn input(&mut self, cx: &Context, f: Frame, out: &mut Out<Self>) -> Sent {
        let h = *f.header();
        self.tracker.clock().saw(h.header.origin_ns, cx.now_ns);
        // A live source's miss (a blank frame) stays one on `measured`.
        let header = stage::received_keeping(h.header, FLAG_DEADLINE_MISSED);
        let sample = if self.expected.same_layout(&h) && h.header.flags & FLAG_INPUT_REJECTED == 0 {
            let track = self.tracker.step(f.pixels());
            let flags = header.flags | if track.found { 0 } else { FLAG_BALL_NOT_FOUND };
            *self.last.insert(MeasuredSample {
                header: Header { flags, ..header },
                x: array4(&track.x),
                u_applied: h.u_applied,
            })
        } else {
            self.rejected += 1;
            stage::held(self.last, header)
        };
        drop(f);
        out.0.send(sample)
    }

    fn poll(&mut self, cx: &Context, _: &mut Out<Self>) -> Result<Flow, TransferError> {
        let look = self.tracker.clock().look().filter(|_| cx.realtime);
        Ok(Flow::looking(look))
    }

    fn report(&self, _: &Context) -> Option<String> {
        let (lost, bad) = (self.tracker.lost(), self.rejected);
        Some(format!(
            "ball not found in {lost} frames; {bad} frames not of the scenario's camera"
        ))
    }
}

#[cfg(test)]
anticipate_ipc::graph_row_test!(Tracking);
