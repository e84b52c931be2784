//! The `frame` topic in a recording: each recorded frame is two messages
//! with the same log time (`anticipate_ipc::images`), so that Foxglove shows
//! the pictures and `replay` can publish them again as they were:
//! - on `<ns>/frame`, the pixels as Foxglove's `foxglove.RawImage`
//!   (protobuf, with the schema the Foxglove SDK publishes: `encoding` is
//!   `mono8` or `rgb8`, `step` the header's stride, `frame_id` "camera",
//!   `timestamp` the message's log time);
//! - on `<ns>/frame/header`, the frame's `anticipate::FrameHeader` as JSON
//!   (the tick, the stamps, the flags and the control the world applied,
//!   which a RawImage has no field for).
//!
//! `--frame-every N` keeps the frames whose tick is a multiple of N (every
//! frame is still read, so that a lossless recorder keeps a lock-step run
//! whole).

use super::{Channel, McapWriter, RecordError, Tally};
use crate::{Failure, fail1};
use anticipate_contract::samples::{FLAG_LAST_TICK, FrameHeader};
use anticipate_contract::topics::FRAME;
use anticipate_ipc::images::{self, HEADER_SUFFIX};
use anticipate_ipc::ipc::{self, FrameInbox, Ipc};
use anticipate_ipc::tool::{Stamps, not_running, schema_of};

pub(super) struct FrameChannel {
    inbox: FrameInbox,
    image: u16,
    header: u16,
    every: u64,
    tally: Tally,
}

/// Opens the frame topic's reader and its two channels in `w`.
pub(super) fn open(
    ipc: &Ipc,
    lossless: Option<std::time::Duration>,
    every: u64,
    w: &mut McapWriter,
) -> Result<Box<dyn Channel>, Failure> {
    let inbox = ipc
        .subscribe_frames(FRAME, "record", lossless.is_some(), false)
        .map_err(|e| not_running(e, ipc.namespace()))?;
    anticipate_ipc::tool::connect_reader(&inbox, lossless)?;
    let (name, encoding, schema) = images::schema();
    let image_schema = w.add_schema(&name, &encoding, &schema).map_err(fail1)?;
    let topic = ipc.namespace().service(FRAME);
    let image = w
        .add_channel(image_schema, &topic, &encoding, &Default::default())
        .map_err(fail1)?;
    let header_schema = w
        .add_schema(
            "anticipate::FrameHeader",
            "jsonschema",
            &schema_of::<FrameHeader>(),
        )
        .map_err(fail1)?;
    let header = w
        .add_channel(
            header_schema,
            &format!("{topic}{HEADER_SUFFIX}"),
            "json",
            &Default::default(),
        )
        .map_err(fail1)?;
    Ok(Box::new(FrameChannel {
        inbox,
        image,
        header,
        every: every.max(1),
        tally: Tally::default(),
    }))
}

fn write_error(e: impl std::error::Error + Send + Sync + 'static) -> RecordError {
    RecordError::Write(format!("{:#}", anyhow::Error::new(e)))
}

impl Channel for FrameChannel {
    fn name(&self) -> &'static str {
        FRAME
    }
    fn wakeable(&self) -> &dyn ipc::Wakeable {
        &self.inbox
    }
    fn drain_into(&self, w: &mut McapWriter, stamps: &Stamps) -> Result<usize, RecordError> {
        let mut buf = Vec::new();
        self.inbox.drain(|f| {
            let h = *f.header();
            if h.header.flags & FLAG_LAST_TICK != 0 {
                self.tally.ended.set(true);
            }
            if !h.header.tick.is_multiple_of(self.every) {
                return Ok::<_, RecordError>(());
            }
            let log_time = stamps.log_time(&h.header, anticipate_contract::clock::now_ns());
            let message = |channel_id| mcap::records::MessageHeader {
                channel_id,
                sequence: u32::try_from(h.header.seq).unwrap_or(u32::MAX),
                log_time,
                publish_time: stamps.unix(h.header.published_ns),
            };
            images::encode(&images::raw_image(&f, log_time), &mut buf);
            w.write_to_known_channel(&message(self.image), &buf)
                .map_err(write_error)?;
            buf.clear();
            serde_json::to_writer(&mut buf, &h).map_err(write_error)?;
            w.write_to_known_channel(&message(self.header), &buf)
                .map_err(write_error)?;
            self.tally.wrote(h.header.tick);
            Ok(())
        })
    }
    fn tally(&self) -> &Tally {
        &self.tally
    }
    fn first_tick(&self) -> Option<u64> {
        // Thinned, the first frame kept may come after the first one read.
        self.tally.first_tick.get().filter(|_| self.every == 1)
    }
    fn lost(&self) -> u64 {
        self.inbox.lost()
    }
    fn refused(&self) -> u64 {
        self.inbox.refused().iter().sum::<u64>() + self.inbox.malformed().0
    }
}
