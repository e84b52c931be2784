//! `camera-source`: the pipeline's source when the frames come from
//! outside (`[source]`; no process simulates or renders a world). From a
//! rosbag2 recording (anticipate-recording's bag.rs), in lock-step and open
//! loop: frame k + 1 goes out when u(k) comes (u paces the run and steers
//! nothing), carrying the recorded control stamped before it as its
//! `u_applied`. From a live ROS 2 camera (anticipate-ros2's camera.rs), in
//! real time: each image is a tick (a tick without one within 1.5 periods
//! goes out blank, flagged a miss), and each u(k) goes to the pan-tilt.

use anticipate_contract::samples::ControlSample;
use anticipate_ipc::ipc::{Flow, TransferError};
use anticipate_ipc::stage::{Context, Frames, Out, Sent, Stage};

mod bag;
mod live;

/// Where the source is (after a restart a bag is opened again and skips
/// what was sent; a live camera goes on from its next image).
#[derive(Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct Source {
    /// The next frame (tick) to send.
    next: u64,
    /// The newest control's tick.
    control: Option<u64>,
    #[serde(skip)]
    bag: bag::Bag,
    #[serde(skip)]
    live: live::Live,
}

impl Stage for Source {
    const NAME: &'static str = "camera-source";
    const ABOUT: &'static str = "The camera's frames from outside (a rosbag2 recording, or a live ROS 2 camera and pan-tilt: [source]): no world is simulated or rendered, and the run has no ground truth.";
    type Inputs = (ControlSample,);
    type Outputs = (Frames,);

    fn new(_: &Context) -> Self {
        Self::default()
    }

    fn tick(&self) -> Option<u64> {
        self.next.checked_sub(1)
    }

    fn start(&mut self, cx: &Context, out: &mut Out<Self>) -> Sent {
        // A live camera opens at its first poll (a restarted source is not
        // started again).
        match cx.realtime {
            true => Ok(()),
            false => self.bag.send(cx, &mut self.next, &mut out.0),
        }
    }

    fn input(&mut self, _: &Context, c: ControlSample, _: &mut Out<Self>) -> Sent {
        self.control = Some(self.control.map_or(c.header.tick, |t| t.max(c.header.tick)));
        self.live.steer(&c);
        Ok(())
    }

    fn poll(&mut self, cx: &Context, out: &mut Out<Self>) -> Result<Flow, TransferError> {
        if cx.realtime {
            return self.live.poll(cx, &mut self.next, &mut out.0);
        }
        // Frame k + 1 once u(k) is here (open loop: u paces, it steers nothing).
        while let Some(k) = self.control
            && self.next <= k + 1
            && self.next <= cx.last_tick
        {
            self.bag.send(cx, &mut self.next, &mut out.0)?;
        }
        Ok(Flow::Wait(None))
    }

    fn report(&self, _: &Context) -> Option<String> {
        Some(match self.live.report() {
            Some(live) => live,
            None => format!("{} frames sent from the bag", self.next),
        })
    }
}

#[cfg(test)]
anticipate_ipc::graph_row_test!(Source);
