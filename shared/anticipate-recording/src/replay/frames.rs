//! The camera's frames of a recording, as `record` wrote them
//! (record/frames.rs): each a `foxglove.RawImage` on `<ns>/frame` followed
//! by its `FrameHeader` on `<ns>/frame/header` at the same log time. Every
//! pair is checked before anything is published (the picture decodes with
//! Foxglove's schema, agrees with its header, the header describes the
//! pixels as a reader checks it, its ticks grow within the run); then the
//! file is read a second time while publishing, one frame at a time: a
//! replay holds the file and one frame, never the frames decoded.

use super::Track;
use crate::Failure;
use anticipate_contract::samples::FrameHeader;
use anticipate_contract::topics::FRAME;
use anticipate_ipc::images::{HEADER_SUFFIX, RawImage};
use anticipate_ipc::ipc::{self, FrameOutbox, Ipc, TransferError};
use anyhow::anyhow;
use foxglove::Decode;
use std::path::Path;

/// One frame of the file: the index of its header's message, its header
/// and its pixels.
type Pair = (usize, FrameHeader, RawImage);

/// The frames of `bytes` in file order, paired; an error names the message.
fn pairs(bytes: &[u8]) -> impl Iterator<Item = Result<Pair, String>> + '_ {
    let mut picture: Option<(usize, u64, RawImage)> = None;
    let mut failed = false;
    let messages = crate::mcap_read::messages(bytes)
        .enumerate()
        .map(|(i, m)| (i, m.map_err(|e| crate::rundata::unreadable(&e))));
    messages.filter_map(move |(i, m)| {
        if failed {
            return None;
        }
        let step = (|| {
            let m = m.map_err(|e| format!("not a readable MCAP file ({e})"))?;
            let topic = &m.channel.topic;
            let at = |what: String| format!("topic {topic}, message {i} of the file (from 0) {what}");
            if topic.ends_with(&format!("/{FRAME}{HEADER_SUFFIX}")) {
                let h: FrameHeader = serde_json::from_slice(&m.data)
                    .map_err(|e| at(format!("is not an anticipate::FrameHeader: {e}")))?;
                return match picture.take() {
                    Some((_, t, img)) if t == m.log_time => Ok(Some((i, h, img))),
                    _ => Err(at("is a frame header with no picture before it".to_owned())),
                };
            }
            if topic.rsplit('/').next() != Some(FRAME) {
                return Ok(None);
            }
            if let Some((j, ..)) = &picture {
                return Err(format!("message {j} of the file (from 0), a picture, has no frame header after it"));
            }
            if m.channel.schema.as_ref().map(|s| s.name.as_str()) != Some("foxglove.RawImage") {
                return Err(at("is not a foxglove.RawImage (a recording of `anticipate record` with the camera)".to_owned()));
            }
            let img = RawImage::decode(m.data.as_ref())
                .map_err(|e| at(format!("does not decode as a foxglove.RawImage: {e}")))?;
            picture = Some((i, m.log_time, img));
            Ok(None)
        })();
        match step {
            Ok(p) => p.map(Ok),
            Err(e) => {
                failed = true;
                Some(Err(e))
            }
        }
    })
}

/// Whether a frame's picture and header agree and may be published.
fn check(h: &FrameHeader, img: &RawImage) -> Result<(), String> {
    let enc = h.check(img.data.len()).map_err(|e| e.to_string())?;
    if (img.width, img.height, img.step, img.encoding.as_str())
        != (h.width, h.height, h.stride, enc.name())
    {
        return Err(format!(
            "its picture ({} x {}, step {}, {}) is not what its header says ({} x {}, stride {}, {})",
            img.width,
            img.height,
            img.step,
            img.encoding,
            h.width,
            h.height,
            h.stride,
            enc.name()
        ));
    }
    if !h.u_applied.iter().all(|u| u.is_finite()) {
        return Err("its u_applied is not finite".to_owned());
    }
    Ok(())
}

/// The frame topic of a recording, checked, and its publisher.
pub(super) struct RecordedFrames<'a> {
    bytes: &'a [u8],
    ticks: Vec<u64>,
    largest: u64,
    frames: Option<Box<dyn Iterator<Item = Result<Pair, String>> + 'a>>,
    next: Option<(FrameHeader, RawImage)>,
    out: Option<FrameOutbox>,
}

/// Checks every frame of `bytes` (ticks grow, up to `last_tick`); the
/// error names the message.
pub(super) fn decode<'a>(
    file: &Path,
    bytes: &'a [u8],
    last_tick: u64,
) -> Result<RecordedFrames<'a>, Failure> {
    let bad = |e: String| Failure::usage(anyhow!("{}: {e}", file.display()));
    let (mut ticks, mut largest) = (Vec::new(), 0);
    for p in pairs(bytes) {
        let (i, h, img) = p.map_err(bad)?;
        let at = |what: String| {
            bad(format!(
                "frame header at message {i} of the file (from 0): {what}; the recording is refused"
            ))
        };
        check(&h, &img).map_err(at)?;
        let tick = h.header.tick;
        if tick > last_tick {
            return Err(at(format!(
                "tick {tick} is beyond the recorded run's last tick {last_tick}"
            )));
        }
        if let Some(p) = ticks.last().filter(|p| tick <= **p) {
            return Err(at(format!(
                "tick {tick} after tick {p}: ticks only grow on a topic"
            )));
        }
        ticks.push(tick);
        largest = largest.max(h.bytes());
    }
    if ticks.is_empty() {
        return Err(bad(
            "the recording has no frames (record a run with the camera, with a build that has its camera feature)".to_owned(),
        ));
    }
    Ok(RecordedFrames {
        bytes,
        ticks,
        largest,
        frames: None,
        next: None,
        out: None,
    })
}

impl Track for RecordedFrames<'_> {
    fn ticks(&self) -> Vec<u64> {
        self.ticks.clone()
    }
    fn send(&mut self, k: u64) -> Result<(), TransferError> {
        let Some(out) = self.out.as_mut() else {
            return Ok(());
        };
        let frames = self
            .frames
            .get_or_insert_with(|| Box::new(pairs(self.bytes)));
        loop {
            if self.next.is_none() {
                // The bytes in memory are those `decode` checked: a
                // second reading fails as the first did, which was not.
                self.next = match frames.next() {
                    Some(Ok((_, h, img))) => Some((h, img)),
                    Some(Err(e)) => {
                        return Err(TransferError::Send {
                            service: out.service_name().to_owned(),
                            detail: format!("a second reading of the recording's frames: {e}"),
                        });
                    }
                    None => return Ok(()),
                };
            }
            match self.next.take() {
                Some((mut h, img)) if h.header.tick <= k => {
                    let now = anticipate_contract::clock::now_ns();
                    (h.header.origin_ns, h.header.received_ns) = (now, now);
                    out.send_copy(h, &img.data)?;
                }
                later => {
                    self.next = later;
                    return Ok(());
                }
            }
        }
    }
    fn flush(&mut self) -> Result<(), TransferError> {
        Ok(())
    }
    fn open(&mut self, node: &Ipc, last: u64) -> Result<(), ipc::ConnectError> {
        let max = usize::try_from(self.largest).unwrap_or(usize::MAX);
        self.out = Some(node.publish_frames(FRAME, max)?.with_last_tick(last));
        Ok(())
    }
    fn output(&mut self) -> Option<&mut dyn ipc::Output> {
        self.out.as_mut().map(|o| o as &mut dyn ipc::Output)
    }
}
