//! A lock-step publisher's memory for restarts (`Outbox::with_replay`):
//! its last samples (of a frame: what it was made of), and which of the
//! pipeline's readers it had, to notice one that left and came back.
//! The sending itself is the publisher's: a topic's samples are sent as
//! they were, a frame is rendered again from what it was made of.

use super::outbox::EachSubscriber;
use super::{LOSSLESS_PREFIX, TransferError, orphaned, pending_signal};
use iceoryx2::prelude::CallbackProgression;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Longest a lock-step publisher waits for a pipeline reader to come back
/// (a restarted stage) before it gives up.
const READER_RETURN: Duration = Duration::from_secs(30);

/// The last samples a publisher sent, and the pipeline readers it had at
/// the start.
pub struct Replay<T> {
    pub(super) ring: VecDeque<T>,
    capacity: usize,
    /// The file the launcher keeps while it restarts a stage.
    marker: PathBuf,
    /// Port names of the pipeline's lossless readers at the first flush.
    readers: Option<Vec<String>>,
    /// Their port ids last seen.
    ids: Vec<u128>,
    /// Restored from a checkpoint (`restore`) and not sent yet: the first
    /// send or flush sends the ring to every reader, before anything new (a
    /// lock-step reader takes only the next tick), since a reader restarted
    /// from an older checkpoint than this publisher's needs it.
    pub(super) restored: bool,
    /// The ids seen now (kept, so that a flush allocates nothing).
    scratch: Vec<u128>,
}

/// A topic's subscribers, as its `list_subscribers` gives them.
pub(super) type List<'a> = &'a dyn Fn(EachSubscriber<'_>);

/// What a payload's publisher does its own way: send what it kept again, in
/// order, and wake its readers (a topic's samples as they were, a frame
/// rendered again: `Outbox::check_readers` and `replay_restored` call it),
/// and end a batch (`Output::flush`). Public in name only: this module is
/// the adapter's, so nothing outside implements it.
pub trait Resend<K> {
    /// Sends `r`'s samples again.
    fn resend(&mut self, r: &Replay<K>) -> Result<(), TransferError>;
    /// Ends a batch: wakes the readers of what was sent (unless each send
    /// did) and, in lock-step, looks for a restarted reader.
    fn end_batch(&mut self) -> Result<(), TransferError>;
}

impl<T: bytemuck::Pod> Replay<T> {
    /// Keeps the last `capacity` samples; `marker` holds the name of the
    /// stage being restarted while the launcher restarts one.
    pub(super) fn new(capacity: usize, marker: PathBuf) -> Self {
        Self {
            ring: VecDeque::with_capacity(capacity),
            capacity: capacity.max(1),
            marker,
            readers: None,
            ids: Vec::new(),
            restored: false,
            scratch: Vec::new(),
        }
    }

    /// Keeps one more sample, forgetting the oldest beyond the capacity.
    pub(super) fn keep(&mut self, sample: T) {
        if self.ring.len() == self.capacity {
            self.ring.pop_front();
        }
        self.ring.push_back(sample);
    }

    /// The kept samples, oldest first, as their bytes (for a checkpoint).
    pub(super) fn bytes(&self) -> Vec<u8> {
        let (a, b) = self.ring.as_slices();
        [bytemuck::cast_slice(a), bytemuck::cast_slice(b)].concat()
    }

    /// Takes back what `bytes` returned in a previous life (at most the
    /// capacity, the newest), to be sent before anything new.
    pub(super) fn restore(&mut self, bytes: &[u8], service: &str) -> Result<(), String> {
        let size = std::mem::size_of::<T>();
        if !bytes.len().is_multiple_of(size) {
            return Err(format!(
                "the samples kept for {service} are {} bytes, not a multiple of {size}",
                bytes.len()
            ));
        }
        let skip = (bytes.len() / size).saturating_sub(self.capacity);
        self.ring.clear();
        let kept = bytes.chunks_exact(size).skip(skip);
        self.ring
            .extend(kept.map(bytemuck::pod_read_unaligned::<T>));
        self.restored = !self.ring.is_empty();
        Ok(())
    }

    /// Whether the kept samples are to be sent again now: a pipeline reader
    /// came back (a restarted stage). While the one being restarted is
    /// missing it waits (at most `READER_RETURN`), unless `finished` (the
    /// publisher sent its last tick). Runs at every flush; cheap when the
    /// readers are those of the last one.
    pub(super) fn reader_returned(
        &mut self,
        list: List<'_>,
        finished: bool,
        service: &str,
    ) -> Result<bool, TransferError> {
        let mut scratch = std::mem::take(&mut self.scratch);
        scratch.clear();
        each_pipeline_reader(list, |_, id| scratch.push(id));
        let unchanged = self.readers.is_some() && scratch == self.ids;
        self.scratch = scratch;
        if unchanged {
            return Ok(false);
        }
        let mut now = pipeline_readers(list);
        let Some(wanted) = self.readers.clone() else {
            // The first flush: these are the pipeline's readers.
            self.readers = Some(now.iter().map(|(n, _)| n.clone()).collect());
            self.ids = now.iter().map(|(_, i)| *i).collect();
            return Ok(false);
        };
        let until = Instant::now() + READER_RETURN;
        // Readers leave when they have all they need (the perception needs
        // no drive sample of the last d ticks, and after the last tick all
        // leave): wait only while the one being restarted (the marker holds
        // its name) is missing.
        let restarting = |marker: &Path| {
            let name = std::fs::read_to_string(marker).unwrap_or_default();
            format!("{LOSSLESS_PREFIX}{}", name.trim())
        };
        while let Some(gone) = wanted.iter().find(|w| {
            !finished && !now.iter().any(|(n, _)| n == *w) && **w == restarting(&self.marker)
        }) {
            if pending_signal().is_some() || orphaned() {
                return Ok(false);
            }
            if Instant::now() >= until {
                return Err(TransferError::Send {
                    service: service.to_owned(),
                    detail: format!(
                        "reader {gone} left and did not come back within {} s",
                        READER_RETURN.as_secs()
                    ),
                });
            }
            // Only while a stage is being restarted: iceoryx2 has no event
            // for "a subscriber appeared".
            std::thread::sleep(Duration::from_millis(1));
            now = pipeline_readers(list);
        }
        let returned = now.iter().any(|(_, id)| !self.ids.contains(id));
        self.ids = now.iter().map(|(_, i)| *i).collect();
        Ok(returned)
    }
}

/// Calls `f` with the port name and id of each of the pipeline's own
/// lossless readers now.
fn each_pipeline_reader(list: List<'_>, mut f: impl FnMut(&str, u128)) {
    list(&mut |d| {
        let name = d.subscriber_name.as_str();
        let role = name.strip_prefix(LOSSLESS_PREFIX).unwrap_or("");
        if crate::graph::SERVICES.contains(&role) || role == crate::graph::COLLECTOR {
            f(name, d.subscriber_id.value());
        }
        CallbackProgression::Continue
    });
}

/// The pipeline's own lossless readers now: (port name, port id).
fn pipeline_readers(list: List<'_>) -> Vec<(String, u128)> {
    let mut out = Vec::new();
    each_pipeline_reader(list, |n, id| out.push((n.to_owned(), id)));
    out
}
