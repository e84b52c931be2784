//! The receiving side of a topic (sequence gaps counted, replays skipped)
//! and the listener on a bare event.

use super::payload::{Factory, Payload};
use super::{ConnectError, Ipc2, LOSSLESS_PREFIX, RunInfo, TransferError, pending_signal};
use crate::samples::FrameError;
use crate::trust::{TickGate, Verdict};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use std::cell::Cell;
use std::time::{Duration, Instant};

/// The port name of a reader as `role`: prefixed `LOSSLESS_PREFIX` for
/// one that lock-step never drops from.
pub(super) fn reader_port(role: &str, lossless: bool) -> Result<PortName, SemanticStringError> {
    match lossless {
        true => PortName::new(&format!("{LOSSLESS_PREFIX}{role}")),
        false => PortName::new(role),
    }
}

/// The receiving side of a topic, whatever its payload (`Payload`: a
/// fixed-size sample, or the camera's frames, `FrameInbox`).
pub struct Inbox<P: Payload> {
    pub(super) service_name: String,
    pub(super) factory: Factory<P>,
    pub(super) subscriber: Subscriber<Ipc2, P::Data, P::User>,
    /// None: a periodic reader (`ReaderWake::Periodic`), woken by no publisher.
    pub(super) listener: Option<Listener<Ipc2>>,
    /// Where the reader stands in the topic's stream.
    pub(super) stream: Stream,
    /// Samples whose header did not describe their payload (frames only),
    /// and the last reason.
    pub(super) malformed: Cell<u64>,
    pub(super) last_malformed: Cell<Option<FrameError>>,
}

/// The receiving side of the camera's frames.
pub type FrameInbox = Inbox<super::payload::Pixels>;

/// What a reader keeps of a topic's stream to judge each sample's header:
/// the ticks and sequence numbers it has taken, what it lost, and what it
/// believes of a tick.
pub(super) struct Stream {
    /// A lossless reader in lock-step: nothing is lost, and if it is a
    /// restarted stage's, its publisher replays its last samples to it.
    pub(super) lock_step_lossless: bool,
    /// Set by `resume_at` on such a reader: a sample ahead of the expected
    /// sequence number is not taken (see `admit`).
    pub(super) in_order: Cell<bool>,
    pub(super) next_seq: Cell<Option<u64>>,
    pub(super) lost: Cell<u64>,
    pub(super) last_tick: Cell<Option<u64>>,
    /// What this reader believes of a tick (`Ipc::limit_ticks`).
    pub(super) gate: Cell<TickGate>,
}

/// Waits until `publishers` says the topic `service` has one, at most
/// `timeout` (or until a signal).
pub(super) fn await_publisher(
    service: &str,
    publishers: impl Fn() -> usize,
    timeout: Duration,
) -> Result<(), ConnectError> {
    let until = Instant::now() + timeout;
    while publishers() == 0 {
        if Instant::now() >= until || pending_signal().is_some() {
            return Err(ConnectError::NotRunning {
                service: service.to_owned(),
            });
        }
        // Start-up only: iceoryx2 has no event for "a publisher appeared".
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(())
}

impl Stream {
    /// A stream read from its start, judged by `gate`.
    pub(super) fn new(lock_step_lossless: bool, gate: TickGate) -> Self {
        Self {
            lock_step_lossless,
            in_order: Cell::new(false),
            next_seq: Cell::new(None),
            lost: Cell::new(0),
            last_tick: Cell::new(None),
            gate: Cell::new(gate),
        }
    }

    /// Whether the sample with header `h` is taken, counting a gap before
    /// it as lost; the stream then stands at it.
    pub(super) fn admit(&self, h: &crate::samples::Header) -> bool {
        let (last, seq) = (self.last_tick.get(), h.seq);
        // Ticks only grow on a topic: an old one is a replay after a
        // restart (or a restarted publisher sending again), already seen.
        if last.is_some_and(|t| h.tick <= t) {
            return false;
        }
        // A restarted publisher starts again at 0: not a loss.
        let gap = self.next_seq.get().filter(|want| seq > *want);
        if gap.is_some() && self.in_order.get() {
            // Lock-step loses nothing: a restarted reader got new samples
            // before its publisher noticed it back and replayed; the
            // replay that follows brings these again, after the ones
            // missing.
            return false;
        }
        // A tick beyond the run, or further ahead than the stream can be,
        // is not believed (counted in `refused`): taken, it would make
        // every true sample after it look old.
        let mut gate = self.gate.get();
        let verdict = gate.check(last, h.tick, seq);
        self.gate.set(gate);
        if verdict != Verdict::Take {
            return false;
        }
        if let Some(want) = gap {
            self.lost.set(self.lost.get() + (seq - want));
        }
        self.last_tick.set(Some(h.tick));
        self.next_seq.set(Some(seq + 1));
        true
    }

    /// Where the reader stands (for a checkpoint).
    pub(super) fn position(&self) -> ReadPosition {
        ReadPosition {
            last_tick: self.last_tick.get(),
            next_seq: self.next_seq.get(),
        }
    }

    /// Continues from a checkpoint's position (`Inbox::resume_at`).
    pub(super) fn resume_at(&self, p: ReadPosition) {
        self.in_order.set(self.lock_step_lossless);
        self.last_tick.set(p.last_tick);
        self.next_seq.set(p.next_seq);
    }
}

/// Where a reader stands in a topic's stream: what a checkpoint keeps of an
/// `Inbox`, so that a restarted stage skips what it had already read.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ReadPosition {
    /// The last tick handed to the stage.
    pub last_tick: Option<u64>,
    /// The sequence number expected next.
    pub next_seq: Option<u64>,
}

impl<P: Payload> Inbox<P> {
    /// Hands every sample waiting to `f`, in order; returns how many.
    /// Sequence gaps are counted in `lost`. A sample whose tick is not
    /// believed (`trust::TickGate`) or whose header does not describe its
    /// payload (a frame's, `FrameHeader::check`: counted in `malformed`) is
    /// not handed on. Stops at the first error of `f`.
    pub fn drain<E: From<TransferError>>(
        &self,
        mut f: impl FnMut(P::Item) -> Result<(), E>,
    ) -> Result<usize, E> {
        // Clear the wake-ups first: one arriving after this point wakes us again.
        if let Some(l) = &self.listener {
            let _ = l.try_wait(|_| {});
        }
        let mut n = 0;
        loop {
            let s = P::receive(&self.subscriber).map_err(|e| {
                E::from(TransferError::Receive {
                    service: self.service_name.clone(),
                    detail: format!("{e:?}"),
                })
            })?;
            let Some(sample) = s else { break };
            let item = match P::item(sample) {
                Ok(item) => item,
                Err(e) => {
                    self.malformed.set(self.malformed.get() + 1);
                    self.last_malformed.set(Some(e));
                    continue;
                }
            };
            if !self.stream.admit(P::header(&item)) {
                continue;
            }
            n += 1;
            f(item)?;
        }
        Ok(n)
    }

    /// `drain` with a callback that cannot fail.
    pub fn take_all(&self, mut f: impl FnMut(P::Item)) -> Result<usize, TransferError> {
        self.drain(|s| {
            f(s);
            Ok::<_, TransferError>(())
        })
    }

    /// Connects to every publisher of the topic now. iceoryx2 connects a
    /// subscriber lazily, on its next receive; a publisher that fills the
    /// buffer of a subscriber that has not connected yet drops samples
    /// (it cannot wait for it without risking a deadlock). Sinks call this
    /// before the run starts, so that lock-step loses nothing.
    pub fn connect(&self) -> Result<(), ConnectError> {
        self.subscriber
            .update_connections()
            .map_err(|e| ConnectError::Port {
                service: self.service_name.clone(),
                detail: format!("{e:?}"),
            })
    }

    /// Waits until the topic has a publisher (at most `timeout`), then
    /// connects to it (`connect`). Stages whose input is outside the
    /// control loop call this before they create their own publishers, so
    /// that "all publishers exist" implies "all such readers are connected".
    pub fn await_publisher(&self, timeout: Duration) -> Result<(), ConnectError> {
        await_publisher(&self.service_name, || self.publishers(), timeout)?;
        self.connect()
    }

    /// Samples lost so far (gaps in the sequence numbers).
    pub fn lost(&self) -> u64 {
        self.stream.lost.get()
    }

    /// Samples refused so far for their tick (`trust::TickGate`), per
    /// reason (`trust::Refusal::ALL`'s order).
    pub fn refused(&self) -> [u64; 3] {
        self.stream.gate.get().refused()
    }

    /// Samples refused so far because their header did not describe their
    /// payload, and the last reason (frames only: a fixed-size sample is
    /// its own description).
    pub fn malformed(&self) -> (u64, Option<FrameError>) {
        let last = self.last_malformed.take();
        self.last_malformed.set(last.clone());
        (self.malformed.get(), last)
    }

    /// Sleeps until a publisher wakes this reader, at most `timeout` (a
    /// periodic reader, woken by nobody, sleeps `timeout`).
    pub fn wait(&self, timeout: Duration) -> Result<(), TransferError> {
        match &self.listener {
            Some(l) => l
                .timed_wait(|_| {}, timeout)
                .map(|_| ())
                .map_err(|e| TransferError::Wait {
                    detail: format!("{e:?}"),
                }),
            None => {
                std::thread::sleep(timeout);
                Ok(())
            }
        }
    }

    /// Where this reader stands (for a checkpoint).
    pub fn position(&self) -> ReadPosition {
        self.stream.position()
    }

    /// Continues from a checkpoint's position: ticks up to its `last_tick`
    /// are skipped, and sequence gaps after it count as losses.
    pub fn resume_at(&self, p: ReadPosition) {
        self.stream.resume_at(p);
    }

    /// Publishers connected to the topic now.
    pub fn publishers(&self) -> usize {
        self.factory.dynamic_config().number_of_publishers()
    }

    /// Subscribers connected to the topic now (this one included).
    pub fn subscribers(&self) -> usize {
        self.factory.dynamic_config().number_of_subscribers()
    }

    /// The port names of the topic's subscribers now.
    pub fn subscriber_names(&self) -> Vec<String> {
        let mut names = Vec::new();
        self.factory.dynamic_config().list_subscribers(|d| {
            names.push(d.subscriber_name.as_str().to_owned());
            CallbackProgression::Continue
        });
        names
    }

    /// The service name.
    pub fn service_name(&self) -> &str {
        &self.service_name
    }

    /// The run's description, if the launcher attached one to this topic.
    pub fn run_info(&self) -> Option<RunInfo> {
        super::facts::from_attributes(self.factory.attributes())
    }

    /// The payload type name the topic was created with.
    pub fn type_name(&self) -> String {
        self.factory
            .static_config()
            .message_type_details()
            .payload
            .type_name()
            .to_string()
    }
}

/// A listener on a bare event.
pub struct SignalInbox {
    pub(super) listener: Listener<Ipc2>,
}

impl SignalInbox {
    /// Whether the event fired since the last call.
    pub fn fired(&self) -> bool {
        let mut fired = false;
        let _ = self.listener.try_wait(|_| fired = true);
        fired
    }

    /// The event ids notified since the last call (see `Ipc::signal_id`).
    pub fn fired_ids(&self) -> Vec<usize> {
        let mut ids = Vec::new();
        let _ = self.listener.try_wait(|id| ids.push(id.id.as_value()));
        ids
    }
}

#[cfg(test)]
mod tests {
    use crate::ipc::{Ipc, Mode, ReadPosition};
    use crate::samples::{DriveSample, Header};
    use crate::topics::Namespace;

    /// A restarted reader, resumed at tick 2, gets ticks 5 and 6 before its
    /// publisher notices it back, then the replay of ticks 0 to 6 (what
    /// happens when the reader comes back in the middle of a batch). Returns
    /// the ticks it takes and what it counts as lost. Without `resumed` the
    /// reader is not a restarted one: it has seen tick 2 and takes the rest
    /// as they come (a tool's copy from another host may have gaps).
    fn reader_back_mid_batch(mode: Mode, tag: &str, resumed: bool) -> (Vec<u64>, u64) {
        let ns = Namespace::new(&format!("ut-{tag}-{}", std::process::id()));
        let ns = ns.unwrap_or_else(|e| panic!("{e}"));
        let ipc = Ipc::new(&ns, "test", mode, 64).unwrap_or_else(|e| panic!("{e}"));
        let mut out = ipc
            .publish::<DriveSample>()
            .unwrap_or_else(|e| panic!("{e}"));
        let inbox = ipc
            .subscribe::<DriveSample>("collector", true, true)
            .unwrap_or_else(|e| panic!("{e}"));
        inbox.connect().unwrap_or_else(|e| panic!("{e}"));
        let first = match resumed {
            true => {
                inbox.resume_at(ReadPosition {
                    last_tick: Some(2),
                    next_seq: Some(3),
                });
                vec![]
            }
            false => vec![2],
        };
        for t in first.into_iter().chain([5, 6]).chain(0..=6) {
            let header = Header {
                tick: t,
                seq: t,
                ..Header::default()
            };
            let s = DriveSample {
                header,
                ..DriveSample::default()
            };
            out.forward(s).unwrap_or_else(|e| panic!("{e}"));
        }
        let mut got = Vec::new();
        inbox
            .take_all(|s| got.push(s.header.tick))
            .unwrap_or_else(|e| panic!("{e}"));
        (got, inbox.lost())
    }

    #[test]
    fn in_lock_step_a_restarted_reader_takes_every_tick_in_order_from_the_replay() {
        assert_eq!(
            reader_back_mid_batch(Mode::LockStep, "inorder", true),
            (vec![3, 4, 5, 6], 0)
        );
    }

    /// Lock-step loses nothing, so a lossless reader takes only the tick
    /// after its newest: 5 and 6 are refused, not taken as after a loss,
    /// and the ticks after 2 are taken when they come, in order.
    #[test]
    fn in_lock_step_a_reader_that_was_not_restarted_takes_only_the_next_tick() {
        assert_eq!(
            reader_back_mid_batch(Mode::LockStep, "copy", false),
            (vec![2, 3, 4, 5, 6], 0)
        );
    }

    #[test]
    fn in_real_time_a_sequence_gap_is_a_loss() {
        assert_eq!(
            reader_back_mid_batch(Mode::RealTime, "gap", true),
            (vec![5, 6], 2)
        );
    }
}
