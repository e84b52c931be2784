//! The tools on the `frame` topic, whose samples are pixels: `tap frame`
//! prints each frame's header and statistics of its pixels (never the
//! pixels), and `topics` counts its rate and size.

use crate::tools::{Counted, TopicRow};
use anticipate_contract::failure::{Failure, fail1};
use anticipate_contract::samples::FLAG_LAST_TICK;
use anticipate_contract::topics::FRAME;
use anticipate_ipc::ipc::{Frame, FrameInbox, Ipc, TransferError, Wakeable};
use std::cell::Cell;
use std::io::Write;
use std::time::{Duration, Instant};

/// What `tap frame` prints of one frame (one JSON line): the header's
/// fields, the payload's length, and the smallest, largest and mean byte.
pub fn line(f: &Frame) -> serde_json::Value {
    let h = f.header();
    let p = f.pixels();
    let (mut min, mut max, mut sum) = (u8::MAX, u8::MIN, 0u64);
    for &b in p {
        min = min.min(b);
        max = max.max(b);
        sum += u64::from(b);
    }
    serde_json::json!({
        "tick": h.header.tick,
        "seq": h.header.seq,
        "origin_ns": h.header.origin_ns,
        "published_ns": h.header.published_ns,
        "flags": h.header.flags,
        "width": h.width,
        "height": h.height,
        "stride": h.stride,
        "encoding": f.encoding().name(),
        "u_applied": h.u_applied,
        "bytes": p.len(),
        "min": if p.is_empty() { 0 } else { min },
        "max": max,
        "mean": sum as f64 / p.len().max(1) as f64,
    })
}

fn open(ipc: &Ipc, role: &str) -> Result<FrameInbox, Failure> {
    let inbox = ipc
        .subscribe_frames(FRAME, role, false, false)
        .map_err(|e| anticipate_ipc::tool::not_running(e, ipc.namespace()))?;
    inbox.connect().map_err(fail1)?;
    Ok(inbox)
}

/// `anticipate tap frame`: a JSON line per frame (every `every`-th, at most
/// `count`), until the run's last frame, a closed pipe, or its publisher
/// has been gone half a second.
pub fn tap(ipc: &Ipc, every: u64, count: Option<u64>) -> Result<(), Failure> {
    let inbox = open(ipc, "tap")?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let (mut seen, mut printed, mut closed, mut ended) = (0u64, 0u64, false, false);
    let mut idle_since = Instant::now();
    loop {
        let got = inbox
            .drain(|f| {
                ended |= f.header().header.flags & FLAG_LAST_TICK != 0;
                if seen.is_multiple_of(every) && count.is_none_or(|c| printed < c) && !closed {
                    let ok = serde_json::to_writer(&mut out, &line(&f)).is_ok()
                        && out.write_all(b"\n").is_ok();
                    closed |= !ok;
                    printed += 1;
                }
                seen += 1;
                Ok::<_, TransferError>(())
            })
            .map_err(fail1)?;
        closed |= out.flush().is_err();
        if got > 0 {
            idle_since = Instant::now();
        }
        let gone = publishers(&inbox) == 0 && idle_since.elapsed() > Duration::from_millis(500);
        if closed || ended || gone || count.is_some_and(|c| printed >= c) {
            break;
        }
        if anticipate_ipc::ipc::pending_signal().is_some() {
            break;
        }
        inbox.wait(Duration::from_millis(100)).map_err(fail1)?;
    }
    let (bad, why) = inbox.malformed();
    if bad > 0 {
        eprintln!(
            "anticipate tap: {bad} frames refused: their header did not describe their payload (the last: {})",
            why.map(|w| w.to_string()).unwrap_or_default()
        );
    }
    if inbox.lost() > 0 {
        eprintln!(
            "anticipate tap: {} frames of {} never reached this reader (it fell behind)",
            inbox.lost(),
            inbox.service_name()
        );
    }
    Ok(())
}

fn publishers(inbox: &FrameInbox) -> usize {
    anticipate_ipc::ipc::Input::publishers(inbox)
}

/// `topics`'s reader of `frame`, None when the run has no camera.
pub(crate) fn counted(ipc: &Ipc) -> Result<Option<Box<dyn Counted>>, Failure> {
    let inbox = match ipc.subscribe_frames(FRAME, "topics", false, false) {
        Ok(i) => i,
        Err(anticipate_ipc::ipc::ConnectError::NotRunning { .. }) => return Ok(None),
        Err(e) => return Err(fail1(e)),
    };
    inbox.connect().map_err(fail1)?;
    Ok(Some(Box::new(Frames {
        inbox,
        bytes: Cell::new(0),
    })))
}

/// The frames `topics` counts, and the size of the last one's pixels.
struct Frames {
    inbox: FrameInbox,
    bytes: Cell<usize>,
}

impl Counted for Frames {
    fn wakeable(&self) -> &dyn Wakeable {
        &self.inbox
    }
    fn take(&self) -> Result<u64, TransferError> {
        let n = self.inbox.drain(|f| {
            self.bytes.set(f.pixels().len());
            Ok::<_, TransferError>(())
        })?;
        Ok(n as u64)
    }
    fn row(&self, count: u64) -> TopicRow {
        TopicRow {
            name: FRAME,
            type_name: "[u8] + anticipate::FrameHeader".to_owned(),
            publishers: publishers(&self.inbox),
            subscribers: anticipate_ipc::ipc::Input::subscribers(&self.inbox).saturating_sub(1),
            count,
            bytes: self.bytes.get(),
        }
    }
}
