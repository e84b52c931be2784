//! The world's frame port (`View`): what the camera sees, when the
//! scenario has one.

use super::Sent;
use crate::ipc::FrameOutbox;
use crate::samples::Header;
use anticipate_model::ScheduledWorld;

/// The world's frame port, which renders only when the scenario has a
/// camera (`FrameOutbox::send_view`).
pub trait View {
    /// What the camera sees of `world` now, under `header`; nothing
    /// without a camera.
    fn send_view(&mut self, header: Header, world: &ScheduledWorld) -> Sent;
    /// Sleeps until `deadline_ns` (CLOCK_MONOTONIC), having rendered ahead
    /// the frame of `world` that `send_view` then sends, under the header
    /// of its tick without flags (`FrameOutbox::prepare_view`; nothing
    /// without a camera).
    fn wait_ahead(&mut self, world: &ScheduledWorld, deadline_ns: u64) -> Sent;
}

impl View for Option<FrameOutbox> {
    fn send_view(&mut self, header: Header, world: &ScheduledWorld) -> Sent {
        self.as_mut().map_or(Ok(()), |f| f.send_view(header, world))
    }
    fn wait_ahead(&mut self, world: &ScheduledWorld, deadline_ns: u64) -> Sent {
        if let Some(f) = self {
            let header = Header::originating(world.world.tick(), world.received_ns, 0);
            f.prepare_view(header, world)?;
        }
        crate::clock::sleep_until_ns(deadline_ns);
        Ok(())
    }
}
