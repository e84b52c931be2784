//! The live camera of a `[source]` without a bag (anticipate-ros2's
//! camera.rs, with the feature `ros2`; without it the source fails at its
//! start naming how to build it).

use anticipate_contract::samples::ControlSample;
use anticipate_ipc::ipc::{Flow, FrameOutbox, TransferError};
use anticipate_ipc::stage::Context;

/// How often a source waiting for an image looks for it (the DDS reader
/// wakes no iceoryx2 wait): at most this much is added to a frame's hop;
/// and the least time between two frames it sends.
#[cfg(feature = "ros2")]
const LOOK_NS: u64 = 500_000;

fn failed(detail: String) -> TransferError {
    TransferError::Source { detail }
}

/// The camera, once opened.
#[derive(Default)]
pub struct Live {
    #[cfg(feature = "ros2")]
    cam: Option<anticipate_ros2::camera::LiveCamera>,
}

impl std::fmt::Debug for Live {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.report().unwrap_or_else(|| "no live camera".into()))
    }
}

#[cfg(feature = "ros2")]
impl Live {
    /// Subscribes to the scenario's camera on ROS 2 (domain ROS_DOMAIN_ID),
    /// its first image tick `first` (a source that restarts goes on from
    /// the tick after the last it checkpointed).
    fn open(&mut self, cx: &Context, first: u64) -> Result<(), TransferError> {
        let domain = std::env::var("ROS_DOMAIN_ID").unwrap_or_else(|_| "0".into());
        let domain = anticipate_ros2::domain_id(&domain)
            .map_err(|e| failed(format!("ROS_DOMAIN_ID: {e}")))?;
        let now = anticipate_contract::clock::now_ns();
        let cam = anticipate_ros2::camera::LiveCamera::open(&cx.scenario, domain, first, now);
        self.cam = Some(cam.map_err(|e| failed(format!("{e:#}")))?);
        Ok(())
    }

    /// Sends the next frame due, if any (`next` the tick after the last
    /// sent, until the run's last), then says when to look again.
    pub fn poll(
        &mut self,
        cx: &Context,
        next: &mut u64,
        out: &mut FrameOutbox,
    ) -> Result<Flow, TransferError> {
        use anticipate_ros2::camera::Step;
        if self.cam.is_none() {
            self.open(cx, *next)?;
        }
        let Some(cam) = self.cam.as_mut() else {
            return Ok(Flow::Wait(None));
        };
        if *next > cx.last_tick {
            return Ok(Flow::Wait(None));
        }
        let now = anticipate_contract::clock::now_ns();
        match cam.next(now).map_err(|e| failed(format!("{e:#}")))? {
            // One frame a look: after a stall the images queued go out
            // `LOOK_NS` apart, not at once, so that the tracker (whose
            // reader holds two frames) reads every one.
            Step::Frame(h, px) => {
                let (tick, blank) = (h.header.tick, h.header.flags != 0);
                *next = tick + 1;
                out.send_copy(h, px)?;
                if !blank {
                    cam.sent(tick);
                }
                Ok(Flow::until(now + LOOK_NS))
            }
            Step::Wait(t) => Ok(Flow::until(t.min(now + LOOK_NS))),
        }
    }

    /// u(k) to the pan-tilt (a control with a number that is not finite is
    /// never sent).
    pub fn steer(&mut self, c: &ControlSample) {
        if let Some(cam) = self.cam.as_mut()
            && c.u.iter().all(|v| v.is_finite())
        {
            cam.steer(c.header.tick, c.u);
        }
    }

    /// The camera's counts, once opened.
    pub fn report(&self) -> Option<String> {
        self.cam.as_ref().map(|c| c.report())
    }
}

#[cfg(not(feature = "ros2"))]
impl Live {
    pub fn poll(
        &mut self,
        _: &Context,
        _: &mut u64,
        _: &mut FrameOutbox,
    ) -> Result<Flow, TransferError> {
        Err(failed("this build of camera-source has no ROS 2 (DDS) for a live camera: deploy/launch.sh builds it when given --camera without --bag, or cargo build --release -p camera-source".into()))
    }
    pub fn steer(&mut self, _: &ControlSample) {}
    pub fn report(&self) -> Option<String> {
        None
    }
}
