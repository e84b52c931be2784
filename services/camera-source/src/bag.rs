//! The frames of a `[source]` with a bag (anticipate-recording's bag.rs),
//! in lock-step.

use anticipate_contract::samples::{FrameHeader, Header};
use anticipate_ipc::ipc::FrameOutbox;
use anticipate_ipc::stage::{Context, Sent};
use anticipate_recording::bag;

/// The bag's reader, opened (and the bag checked) at the first frame; after
/// a restart opened again past what was sent.
#[derive(Default)]
pub struct Bag(Option<bag::Frames>);

impl std::fmt::Debug for Bag {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.is_some() {
            "a bag, open"
        } else {
            "no bag open"
        })
    }
}

impl Bag {
    /// Sends the bag's frame `*next` as tick `*next` and moves on.
    pub fn send(&mut self, cx: &Context, next: &mut u64, out: &mut FrameOutbox) -> Sent {
        let frames = match self.0.take() {
            Some(f) => f,
            None => bag::Frames::for_source(cx.scenario.source.as_ref(), *next)
                .map_err(bag::BagError::in_stage)?,
        };
        let f = self.0.insert(frames).frame(*next);
        let f = f.map_err(bag::BagError::in_stage)?;
        let header = FrameHeader {
            header: Header::originating(*next, cx.now_ns, 0),
            ..f.header
        };
        *next += 1;
        out.send_copy(header, &f.pixels)
    }
}
