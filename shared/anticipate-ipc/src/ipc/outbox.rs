//! The sending side of a topic, for every payload: sequence numbers, the
//! last tick's flag, lock-step backpressure and the replay to a restarted
//! reader; and how a fixed-size sample goes out (copied into a loan, its
//! readers woken once a batch).

use super::payload::{Factory, Payload};
use super::replay::{Replay, Resend};
use super::{Ipc2, LOSSLESS_PREFIX, TransferError};
use crate::topics::Topic;
use iceoryx2::port::BackpressureAction;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use iceoryx2::service::dynamic_config::publish_subscribe::SubscriberDetails;
use std::sync::{Arc, Mutex};

/// The backpressure handler of a lock-step publisher (real-time ones
/// overflow and never get here): it waits for a lossless reader to make
/// room, drops the sample for the others (`lossy`: their port ids), and
/// for a reader that `listed` no longer finds among the topic's
/// subscribers (its process died and was cleaned up, which the launcher
/// does at once: it would never make room).
pub(super) fn backpressure(
    lossy: Arc<Mutex<Vec<u128>>>,
    listed: impl Fn(u128) -> bool + Send + 'static,
) -> impl Fn(&iceoryx2::port::BackpressureInfo) -> BackpressureAction + Send + 'static {
    move |info| {
        let drop = lossy
            .lock()
            .map(|l| l.contains(&info.receiver_port_id))
            .unwrap_or(false);
        if drop || (info.retries % 16 == 15 && !listed(info.receiver_port_id)) {
            return BackpressureAction::DiscardData;
        }
        BackpressureAction::Retry
    }
}

/// What a topic's `list_subscribers` calls on each subscriber.
pub(super) type EachSubscriber<'a> = &'a mut dyn FnMut(&SubscriberDetails) -> CallbackProgression;

/// Whether the subscriber with port id `id` is among those `list` lists
/// (a topic's `list_subscribers`).
pub(super) fn listed(list: impl FnOnce(EachSubscriber<'_>), id: u128) -> bool {
    let mut found = false;
    list(&mut |d| {
        found |= d.subscriber_id.value() == id;
        CallbackProgression::Continue
    });
    found
}

/// Sets `lossy` to the port ids of the subscribers `list` lists that may
/// be dropped from under lock-step backpressure (all but the lossless).
pub(super) fn refresh_lossy(lossy: &Mutex<Vec<u128>>, list: impl FnOnce(EachSubscriber<'_>)) {
    if let Ok(mut l) = lossy.lock() {
        l.clear();
        list(&mut |d| {
            if !d.subscriber_name.as_str().starts_with(LOSSLESS_PREFIX) {
                l.push(d.subscriber_id.value());
            }
            CallbackProgression::Continue
        });
    }
}

/// The sending side of a topic, whatever its payload (`Payload`: a
/// fixed-size sample, or the camera's frames, `FrameOutbox`): the state and
/// the policy they share (sequence numbers, the last tick's flag,
/// lock-step backpressure, the replay for a restarted reader) are here;
/// how a sample goes out is its payload's impl (below for a fixed-size
/// sample, frame_out.rs for a frame).
pub struct Outbox<P: Payload> {
    pub(super) service_name: String,
    pub(super) factory: Factory<P>,
    pub(super) publisher: Publisher<Ipc2, P::Data, P::User>,
    pub(super) notifier: Notifier<Ipc2>,
    pub(super) seq: u64,
    /// Something was sent since the last flush.
    pub(super) pending: bool,
    pub(super) lossy: Arc<Mutex<Vec<u128>>>,
    /// Only lock-step services apply backpressure, so only they need `lossy`.
    pub(super) lock_step: bool,
    pub(super) last_tick: Option<u64>,
    pub(super) last_sent: bool,
    /// Lock-step with `--restart`: what the last samples were (`with_replay`).
    pub(super) replay: Option<Replay<P::Kept>>,
    /// What this payload's publisher keeps besides (`Payload::Sending`).
    pub(super) own: P::Sending,
}

/// A fixed-size sample's publisher's own state: its readers are woken once
/// a batch (`flush`), and within a long batch every `notify_every` samples.
#[derive(Debug)]
pub struct Batching {
    /// Samples sent since readers were last woken.
    pub(super) unnotified: usize,
    /// A long batch wakes its readers every this many samples, before their
    /// buffers (at least twice as long) can fill: a publisher waiting on a
    /// full reader that was never woken would wait forever.
    pub(super) notify_every: usize,
}

impl<P: Payload> Outbox<P> {
    /// Marks the sample of `tick` with `FLAG_LAST_TICK` when it is sent.
    pub fn with_last_tick(mut self, tick: u64) -> Self {
        self.last_tick = Some(tick);
        self
    }

    /// Keeps the last `capacity` samples sent (of a frame: what it was made
    /// of), for a restarted reader (lock-step only; real time needs no
    /// replay). A flush then also waits while one of the pipeline's readers
    /// is missing (a crashed stage being restarted) and, when it is back,
    /// sends the kept samples again: readers skip the ticks they have, the
    /// restarted one takes up from its checkpoint. `marker` is the file that
    /// exists while the launcher restarts a stage: a reader that is missing
    /// without it has simply finished.
    pub fn with_replay(mut self, capacity: usize, marker: std::path::PathBuf) -> Self {
        if self.lock_step {
            self.replay = Some(Replay::new(capacity, marker));
        }
        self
    }

    /// Sets the sequence number, the last tick's flag and the publishing
    /// time of a sample about to be sent as new.
    pub(super) fn stamp_header(&mut self, h: &mut crate::samples::Header) {
        h.seq = self.seq;
        if self.last_tick == Some(h.tick) {
            h.flags |= crate::samples::FLAG_LAST_TICK;
            self.last_sent = true;
        }
        h.published_ns = crate::clock::now_ns();
    }

    /// Says that this publisher has sent all it will (a topic without a
    /// sample at every tick, like `events`): its readers may now leave.
    pub fn finished(&mut self) {
        self.last_sent = true;
    }

    /// The sequence number the next sample gets (for a checkpoint).
    pub fn seq(&self) -> u64 {
        self.seq
    }

    /// Continues the sequence of a previous life of this publisher (from a
    /// checkpoint), so that readers see no gap and no restart.
    pub fn resume_seq(&mut self, seq: u64) {
        self.seq = seq;
    }

    /// The samples kept for a restarted reader, oldest first, as their
    /// bytes (for a checkpoint: a publisher restarted from it must still
    /// replay what its previous life sent, to a reader restarted from an
    /// older one). Empty without `with_replay`.
    pub fn kept(&self) -> Vec<u8> {
        self.replay.as_ref().map(Replay::bytes).unwrap_or_default()
    }

    /// Takes back the samples `kept` returned in a previous life (at most
    /// the ring's capacity, the newest), to replay them at the first flush.
    pub fn restore_kept(&mut self, bytes: &[u8]) -> Result<(), String> {
        let size = std::mem::size_of::<P::Kept>();
        match &mut self.replay {
            Some(r) => r.restore(bytes, &self.service_name),
            // Checked all the same: bytes that are no samples are a bad checkpoint.
            None if !bytes.len().is_multiple_of(size) => Err(format!(
                "the samples kept for {} are {} bytes, not a multiple of {size}",
                self.service_name,
                bytes.len()
            )),
            None => Ok(()),
        }
    }

    /// Re-reads which subscribers may be dropped from under backpressure.
    /// Called once per batch: a new subscriber cannot fill its buffer within
    /// one batch, which is shorter than any buffer (`buffer_for_delay`).
    pub(super) fn refresh_lossy(&mut self) {
        refresh_lossy(&self.lossy, |f| {
            self.factory.dynamic_config().list_subscribers(f)
        });
    }

    /// How many lossless subscribers (the pipeline's own, the collector) read this topic now.
    pub fn lossless_subscribers(&self) -> usize {
        let mut n = 0;
        self.factory.dynamic_config().list_subscribers(|d| {
            n += usize::from(d.subscriber_name.as_str().starts_with(LOSSLESS_PREFIX));
            CallbackProgression::Continue
        });
        n
    }

    /// Readers of the topic now.
    pub fn subscribers(&self) -> usize {
        self.factory.dynamic_config().number_of_subscribers()
    }

    /// Wakes every reader now.
    pub(super) fn notify(&self) -> Result<(), TransferError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| self.error(format!("{e:?}")))
    }

    /// A failure to send on this topic.
    pub(super) fn error(&self, detail: String) -> TransferError {
        TransferError::Send {
            service: self.service_name.clone(),
            detail,
        }
    }

    /// The service name.
    pub fn service_name(&self) -> &str {
        &self.service_name
    }
}

impl<P: Payload> Outbox<P>
where
    Self: Resend<P::Kept>,
{
    /// With `with_replay`: waits while a pipeline reader is missing and
    /// sends the kept samples again when one has come back
    /// (`Replay::reader_returned`). Runs at every flush; a stage also calls
    /// it when the launcher announces a restart (an idle publisher has
    /// nothing to flush).
    pub fn check_readers(&mut self) -> Result<(), TransferError> {
        self.replay_restored()?;
        let Some(mut r) = self.replay.take() else {
            return Ok(());
        };
        let list = |f: EachSubscriber<'_>| self.factory.dynamic_config().list_subscribers(f);
        let result = r
            .reader_returned(&list, self.last_sent, &self.service_name)
            .and_then(|back| if back { self.resend(&r) } else { Ok(()) });
        self.replay = Some(r);
        result
    }

    /// Sends what `Replay::restore` took back, once, before anything new.
    pub(super) fn replay_restored(&mut self) -> Result<(), TransferError> {
        let Some(mut r) = self.replay.take_if(|r| r.restored) else {
            return Ok(());
        };
        r.restored = false;
        let sent = self.resend(&r);
        self.replay = Some(r);
        sent
    }
}

impl<T: Topic> Outbox<T> {
    /// Publishes one sample; the header's `seq` and `published_ns` are set
    /// here. Readers are woken by `flush`, once per batch.
    pub fn send(&mut self, mut sample: T) -> Result<(), TransferError> {
        self.replay_restored()?;
        self.stamp_header(sample.header_mut());
        self.send_as_is(sample)?;
        if let Some(r) = &mut self.replay {
            r.keep(sample);
        }
        self.seq += 1;
        self.pending = true;
        Ok(())
    }

    /// Publishes a sample that another publisher made, header and all (a
    /// bridge's copy of a sample from another host): its `seq` goes on, so
    /// that the readers here count what the link lost.
    pub fn forward(&mut self, sample: T) -> Result<(), TransferError> {
        self.send_as_is(sample)?;
        self.pending = true;
        Ok(())
    }

    fn send_as_is(&mut self, sample: T) -> Result<(), TransferError> {
        if self.own.unnotified >= self.own.notify_every {
            self.own.unnotified = 0;
            self.notify()?;
        }
        self.own.unnotified += 1;
        let slot = self
            .publisher
            .loan_uninit()
            .map_err(|e| self.error(format!("{e:?}")))?;
        slot.write_payload(sample)
            .send()
            .map_err(|e| self.error(format!("{e:?}")))?;
        Ok(())
    }

    /// Wakes every reader if anything was sent since the last flush.
    pub fn flush(&mut self) -> Result<(), TransferError> {
        if self.pending {
            self.pending = false;
            self.own.unnotified = 0;
            self.notify()?;
            if self.lock_step {
                self.refresh_lossy();
                self.check_readers()?;
            }
        }
        Ok(())
    }
}

impl<T: Topic> Resend<T> for Outbox<T> {
    fn resend(&mut self, r: &Replay<T>) -> Result<(), TransferError> {
        for s in &r.ring {
            self.send_as_is(*s)?;
        }
        self.notify()
    }
    fn end_batch(&mut self) -> Result<(), TransferError> {
        self.flush()
    }
}

#[cfg(test)]
mod tests {
    use crate::ipc::{Ipc, Mode, ReadPosition};
    use crate::samples::{DriveSample, Header};
    use crate::topics::Namespace;

    fn sample(tick: u64) -> DriveSample {
        DriveSample {
            header: Header {
                tick,
                ..Header::default()
            },
            ..DriveSample::default()
        }
    }

    /// A publisher sends ticks 0 to 9 and dies; restarted from its
    /// checkpoint of tick 9 (what it kept then, restored) it sends tick 10.
    /// A reader restarted from an older checkpoint (tick 3) gets every tick
    /// from 4 on, none lost or refused, although the publisher's previous
    /// life, which sent them, is gone.
    #[test]
    fn a_restarted_publisher_replays_what_its_previous_life_sent() {
        let ns = Namespace::new(&format!("ut-kept-{}", std::process::id()));
        let ns = ns.unwrap_or_else(|e| panic!("{e}"));
        let ipc = Ipc::new(&ns, "test", Mode::LockStep, 64).unwrap_or_else(|e| panic!("{e}"));
        let marker = std::env::temp_dir().join(format!("ut-kept-{}", std::process::id()));
        let open = || {
            ipc.publish::<DriveSample>()
                .unwrap_or_else(|e| panic!("{e}"))
                .with_replay(16, marker.clone())
        };
        let mut first = open();
        for t in 0..=9 {
            first.send(sample(t)).unwrap_or_else(|e| panic!("{e}"));
        }
        first.flush().unwrap_or_else(|e| panic!("{e}"));
        let (kept, seq) = (first.kept(), first.seq());
        drop(first);

        let mut again = open();
        again.resume_seq(seq);
        again.restore_kept(&kept).unwrap_or_else(|e| panic!("{e}"));
        let reader = ipc
            .subscribe::<DriveSample>("collector", true, true)
            .unwrap_or_else(|e| panic!("{e}"));
        reader.connect().unwrap_or_else(|e| panic!("{e}"));
        reader.resume_at(ReadPosition {
            last_tick: Some(3),
            next_seq: Some(4),
        });
        let mut got = Vec::new();
        again.send(sample(10)).unwrap_or_else(|e| panic!("{e}"));
        // A reader in another process may take before the flush wakes it.
        reader
            .take_all(|s| got.push(s.header.tick))
            .unwrap_or_else(|e| panic!("{e}"));
        again.flush().unwrap_or_else(|e| panic!("{e}"));
        reader
            .take_all(|s| got.push(s.header.tick))
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(got, (4..=10).collect::<Vec<_>>());
        assert_eq!((reader.lost(), reader.refused()), (0, [0; 3]));
    }

    #[test]
    fn kept_bytes_of_the_wrong_size_are_refused() {
        let ns = Namespace::new(&format!("ut-kept-bad-{}", std::process::id()));
        let ns = ns.unwrap_or_else(|e| panic!("{e}"));
        let ipc = Ipc::new(&ns, "test", Mode::LockStep, 64).unwrap_or_else(|e| panic!("{e}"));
        let mut out = ipc
            .publish::<DriveSample>()
            .unwrap_or_else(|e| panic!("{e}"))
            .with_replay(16, std::env::temp_dir().join("ut-kept-bad"));
        let err = out.restore_kept(&[0; 7]).err().unwrap_or_default();
        assert!(err.contains("not a multiple"), "{err}");
        assert!(out.kept().is_empty());
    }
}
