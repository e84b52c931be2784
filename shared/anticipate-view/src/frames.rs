//! The camera's frames in the live view, thinned to `--frame-hz`: each
//! forwarded frame is two messages at the same log time, as in a recording
//! (docs/camera.md): its `anticipate::FrameHeader` (JSON) on
//! `<ns>/frame/header`, then its pixels as Foxglove's `foxglove.RawImage`
//! (protobuf, the Foxglove SDK's schema) on `<ns>/frame`, which Foxglove's
//! Image panel shows and our page draws. Nothing is encoded while no client
//! subscribes to either.

use super::Feed;
use super::protocol::{Channel, Hub};
use anticipate_contract::failure::{Failure, fail1};
use anticipate_contract::samples::{FLAG_LAST_TICK, FrameHeader};
use anticipate_contract::topics::FRAME;
use anticipate_ipc::images::{self, HEADER_SUFFIX};
use anticipate_ipc::ipc::{self, FrameInbox, Ipc, TransferError};
use anticipate_ipc::tool::{self as tools, Stamps};
use base64::Engine;
use std::cell::Cell;

pub(super) struct FrameFeed {
    inbox: FrameInbox,
    header: u32,
    image: u32,
    /// Ticks from one forwarded frame to the next.
    every: u64,
    next: Cell<u64>,
}

/// The frame topic's reader and its two channels (ids `header`, `header + 1`),
/// forwarding one frame in `every` ticks.
pub(super) fn feed(
    ipc: &Ipc,
    header: u32,
    every: u64,
) -> Result<(Box<dyn Feed>, [Channel; 2]), Failure> {
    let inbox = ipc
        .subscribe_frames(FRAME, "view", false, false)
        .map_err(|e| tools::not_running(e, ipc.namespace()))?;
    inbox.connect().map_err(fail1)?;
    let topic = ipc.namespace().service(FRAME);
    let (name, _, schema) = images::schema();
    let channels = [
        Channel {
            id: header,
            topic: format!("{topic}{HEADER_SUFFIX}"),
            encoding: "json",
            schema_name: "anticipate::FrameHeader".to_owned(),
            schema: String::from_utf8(tools::schema_of::<FrameHeader>()).unwrap_or_default(),
            schema_encoding: "jsonschema",
        },
        Channel {
            id: header + 1,
            topic,
            encoding: "protobuf",
            schema_name: name,
            // The protocol carries a protobuf schema as base64 text.
            schema: base64::engine::general_purpose::STANDARD.encode(&schema),
            schema_encoding: "protobuf",
        },
    ];
    let feed = FrameFeed {
        inbox,
        header,
        image: header + 1,
        every: every.max(1),
        next: Cell::new(0),
    };
    Ok((Box::new(feed), channels))
}

impl Feed for FrameFeed {
    fn wakeable(&self) -> &dyn ipc::Wakeable {
        &self.inbox
    }
    fn forward(&self, hub: &Hub, stamps: &Stamps) -> Result<bool, TransferError> {
        let mut last = false;
        let mut buf = Vec::new();
        self.inbox.drain(|f| {
            let h = *f.header();
            last |= h.header.flags & FLAG_LAST_TICK != 0;
            if h.header.tick < self.next.get() {
                return Ok::<_, TransferError>(());
            }
            self.next.set(h.header.tick.saturating_add(self.every));
            if !hub.subscribed(self.header) && !hub.subscribed(self.image) {
                return Ok(());
            }
            let log_time = stamps.log_time(&h.header, anticipate_contract::clock::now_ns());
            if let Ok(json) = serde_json::to_vec(&h) {
                hub.publish(self.header, log_time, &json);
            }
            images::encode(&images::raw_image(&f, log_time), &mut buf);
            hub.publish(self.image, log_time, &buf);
            Ok(())
        })?;
        Ok(last)
    }
}
