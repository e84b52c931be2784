//! The receiving side of a topic (sequence gaps counted, replays skipped)
//! and the listener on a bare event.

use super::{ConnectError, Ipc2, RunInfo, TransferError, pending_signal};
use crate::topics::Topic;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::cell::Cell;
use std::time::{Duration, Instant};

/// The receiving side of a topic.
pub struct Inbox<T: Topic + ZeroCopySend> {
    pub(super) service_name: String,
    pub(super) factory: PubSubFactory<Ipc2, T, ()>,
    pub(super) subscriber: Subscriber<Ipc2, T, ()>,
    /// None: a periodic reader (`ReaderWake::Periodic`), woken by no publisher.
    pub(super) listener: Option<Listener<Ipc2>>,
    pub(super) next_seq: Cell<Option<u64>>,
    pub(super) lost: Cell<u64>,
    pub(super) last_tick: Cell<Option<u64>>,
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

impl<T: Topic + ZeroCopySend> Inbox<T> {
    /// Hands every sample waiting to `f`, in order; returns how many.
    /// Sequence gaps are counted in `lost`. Stops at the first error of `f`.
    pub fn drain<E: From<TransferError>>(
        &self,
        mut f: impl FnMut(T) -> Result<(), E>,
    ) -> Result<usize, E> {
        // Clear the wake-ups first: one arriving after this point wakes us again.
        if let Some(l) = &self.listener {
            let _ = l.try_wait(|_| {});
        }
        let mut n = 0;
        loop {
            let s = self.subscriber.receive().map_err(|e| {
                E::from(TransferError::Receive {
                    service: self.service_name.clone(),
                    detail: format!("{e:?}"),
                })
            })?;
            let Some(sample) = s else { break };
            let v: T = *sample;
            drop(sample);
            let h = *v.header();
            // Ticks only grow on a topic: an old one is a replay after a
            // restart (or a restarted publisher sending again), already seen.
            if self.last_tick.get().is_some_and(|t| h.tick <= t) {
                continue;
            }
            self.last_tick.set(Some(h.tick));
            let seq = h.seq;
            if let Some(want) = self.next_seq.get() {
                // A restarted publisher starts again at 0: not a loss.
                if seq > want {
                    self.lost.set(self.lost.get() + (seq - want));
                }
            }
            self.next_seq.set(Some(seq + 1));
            n += 1;
            f(v)?;
        }
        Ok(n)
    }

    /// `drain` with a callback that cannot fail.
    pub fn take_all(&self, mut f: impl FnMut(T)) -> Result<usize, TransferError> {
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
        let until = Instant::now() + timeout;
        while self.publishers() == 0 {
            if Instant::now() >= until || pending_signal().is_some() {
                return Err(ConnectError::NotRunning {
                    service: self.service_name.clone(),
                });
            }
            // Start-up only: iceoryx2 has no event for "a publisher appeared".
            std::thread::sleep(Duration::from_millis(1));
        }
        self.connect()
    }

    /// Samples lost so far (gaps in the sequence numbers).
    pub fn lost(&self) -> u64 {
        self.lost.get()
    }

    /// Where this reader stands (for a checkpoint).
    pub fn position(&self) -> ReadPosition {
        ReadPosition {
            last_tick: self.last_tick.get(),
            next_seq: self.next_seq.get(),
        }
    }

    /// Continues from a checkpoint's position: ticks up to its `last_tick`
    /// are skipped, and sequence gaps after it count as losses.
    pub fn resume_at(&self, p: ReadPosition) {
        self.last_tick.set(p.last_tick);
        self.next_seq.set(p.next_seq);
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
