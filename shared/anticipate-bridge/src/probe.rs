//! A bare hop over the link, for `anticipate frames-bench`: messages of
//! bytes on one key, put as the bridge puts a real-time frame (express,
//! dropped under congestion, the message handed to zenoh whole, as the
//! bridge hands it the header and pixels it copied out of shared memory),
//! between a router and a client session opened as the link opens
//! them (the endpoint explicit, no scouting). The bench measures the
//! transport the bridge uses without the iceoryx2 ends the bridge adds
//! (`deploy/camera-bench.sh`'s `remote` leg measures those).

use super::{Endpoint, SessionOpts, key, session};
use crate::Failure;
use anticipate_contract::topics::Namespace;
use std::time::Duration;
use zenoh::Wait;
use zenoh::handlers::{FifoChannel, FifoChannelHandler};
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;

/// The sending end: a router listening on the endpoint.
pub struct ProbeSender {
    publisher: zenoh::pubsub::Publisher<'static>,
    _session: zenoh::Session,
}

impl ProbeSender {
    /// Listens on `ep` and declares the publisher of `anticipate/<ns>/<topic>`.
    pub fn listen(ep: &Endpoint, ns: &Namespace, topic: &str) -> Result<Self, Failure> {
        let session = session::open_session(Some(ep), None, &SessionOpts::default(), TIMEOUT)?;
        let publisher = session
            .declare_publisher(key(ns, topic))
            .congestion_control(CongestionControl::Drop)
            .express(true)
            .wait()
            .map_err(|e| session::cannot_declare(&topic, &e))?;
        Ok(Self {
            publisher,
            _session: session,
        })
    }

    /// Whether a receiver has subscribed.
    pub fn has_receiver(&self) -> bool {
        self.publisher
            .matching_status()
            .wait()
            .is_ok_and(|m| m.matching())
    }

    /// Puts one message (handed to zenoh whole; dropped by zenoh
    /// under congestion).
    pub fn put(&self, bytes: Vec<u8>) -> Result<(), Failure> {
        self.publisher
            .put(bytes)
            .wait()
            .map_err(|e| crate::fail1(anyhow::anyhow!("cannot put: {}", session::said(&e))))
    }
}

/// The receiving end: a client of the sender's endpoint.
pub struct ProbeReceiver {
    subscriber: zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>,
    _session: zenoh::Session,
}

impl ProbeReceiver {
    /// Connects to `ep` and subscribes to `anticipate/<ns>/<topic>`.
    pub fn connect(ep: &Endpoint, ns: &Namespace, topic: &str) -> Result<Self, Failure> {
        let session = session::open_session(None, Some(ep), &SessionOpts::default(), TIMEOUT)?;
        // A few messages wait, whatever is put on the key: the bench takes
        // each at once; a full queue holds zenoh's reader, and the sender's
        // puts are then dropped under congestion, counted as lost.
        let subscriber = session
            .declare_subscriber(key(ns, topic))
            .with(FifoChannel::new(QUEUE))
            .wait()
            .map_err(|e| session::cannot_declare(&topic, &e))?;
        Ok(Self {
            subscriber,
            _session: session,
        })
    }

    /// The next message, its bytes handed to `f` in place (a message that
    /// came in one piece is not copied), or `None` after `timeout`.
    pub fn recv<T>(&self, timeout: Duration, f: impl FnOnce(&[u8]) -> T) -> Option<T> {
        let s = self.subscriber.recv_timeout(timeout).ok()??;
        Some(f(&s.payload().to_bytes()))
    }
}

/// Messages that may wait for the receiver.
const QUEUE: usize = 4;

/// How long a session waits for its peer.
const TIMEOUT: Duration = Duration::from_secs(10);
