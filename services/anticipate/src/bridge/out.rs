//! The bridge's `out` thread: reads the topics written on this host and
//! puts them on the link, holding a lock-step topic to the receivers' pace.

use super::key;
use super::link::{Shared, lock};
use crate::{Failure, fail1};
use anticipate_ipc::graph;
use anticipate_ipc::ipc::{
    self, Flow, Inbox, Ipc, Mode, TransferError, Wakeable, Wire, raw, wait_loop,
};
use anticipate_ipc::samples::FLAG_LAST_TICK;
use anticipate_ipc::topics::Namespace;
use anyhow::anyhow;
use std::cell::Cell;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::SyncSender;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::qos::CongestionControl;

/// A topic read here and put on the link.
trait OutPort {
    fn wakeable(&self) -> &dyn Wakeable;
    /// A real-time copy that no stage over there reads (tools, the
    /// collector): looked at periodically, and only while something over
    /// there subscribes to it (`pump`).
    fn for_tools(&self) -> bool;
    /// For tools: whether one was attached when last asked.
    fn attached(&self) -> bool;
    fn pump(&self, st: &Shared, stop: &AtomicBool) -> Result<usize, TransferError>;
    fn connect(&self);
}

struct Out<T: Wire> {
    inbox: Inbox<T>,
    publisher: zenoh::pubsub::Publisher<'static>,
    /// The type tag, built once (a clone shares its bytes).
    tag: zenoh::bytes::ZBytes,
    last: Cell<bool>,
    /// Lossless topics: the receivers' acknowledgements.
    credit: Option<Arc<Credit>>,
    _acks: Option<zenoh::pubsub::Subscriber<()>>,
    sent: Cell<u64>,
    /// See `OutPort::for_tools`.
    for_tools: bool,
    /// For tools: whether one is attached, and when that was last asked.
    attached: Cell<(bool, Option<Instant>)>,
}

/// How often a copy for tools asks zenoh whether a tool is attached, and
/// how long the out thread sleeps when none is and nothing else is read.
const TOOLS_CHECK: Duration = Duration::from_millis(250);

/// How many samples of a lossless topic may be on the way (sent, not yet
/// published by the receiving bridge). Zenoh's blocking congestion control
/// holds a publisher only when the link's buffers are full, which on a
/// fast link is thousands of samples; this keeps the lock-step pipeline as
/// tight across the link as at home, where a reader's buffer holds it: a
/// row's slowest topic stays within a reader's buffer here, the window and
/// a buffer there (plus the same on the way back) of the newest.
/// Lossless topics are also batched (not express): in lock-step a link's
/// cost is per message, not its latency (10,000 ticks with a remote
/// adaptive-response took 0.82 s express, 0.21 s batched, on loopback).
const WINDOW: u64 = 64;

/// Every how many samples the receiving bridge acknowledges a topic.
pub(super) const ACK_EVERY: u64 = 16;

/// The receivers' counts of one lossless topic (by zenoh id), and a
/// condition to wait on for more.
#[derive(Default)]
struct Credit {
    acked: Mutex<BTreeMap<String, u64>>,
    more: std::sync::Condvar,
}

impl Credit {
    /// Waits until fewer than `WINDOW` samples after `sent` are unacknowledged
    /// by the slowest receiver (none yet: go), or `stop`.
    fn wait(&self, sent: u64, stop: &AtomicBool) {
        let mut acked = self
            .acked
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        loop {
            let slowest = acked.values().copied().min().unwrap_or(sent);
            if sent < slowest + WINDOW || stop.load(Ordering::Relaxed) {
                return;
            }
            acked = self
                .more
                .wait_timeout(acked, Duration::from_millis(100))
                .map(|(g, _)| g)
                .unwrap_or_else(|e| e.into_inner().0);
        }
    }

    fn ack(&self, from: &str, count: u64) {
        let mut acked = self
            .acked
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let e = acked.entry(from.to_owned()).or_default();
        *e = (*e).max(count);
        self.more.notify_all();
    }
}

impl<T: Wire> OutPort for Out<T> {
    fn wakeable(&self) -> &dyn Wakeable {
        &self.inbox
    }
    fn for_tools(&self) -> bool {
        self.for_tools
    }
    fn attached(&self) -> bool {
        self.attached.get().0
    }
    fn pump(&self, st: &Shared, stop: &AtomicBool) -> Result<usize, TransferError> {
        if self.for_tools && !self.tool_attached() {
            return Ok(0);
        }
        let (mut sent, mut failed) = (0, 0);
        let n = self.inbox.take_all(|s| {
            if let Some(c) = &self.credit {
                c.wait(self.sent.get(), stop);
            }
            self.sent.set(self.sent.get() + 1);
            let put = self
                .publisher
                .put(raw::to_bytes(&s).to_vec())
                .attachment(self.tag.clone())
                .wait();
            match put {
                Ok(()) => sent += 1,
                Err(_) => failed += 1,
            }
            if s.header().flags & FLAG_LAST_TICK != 0 {
                self.last.set(true);
            }
        })?;
        if n > 0 {
            let mut st = lock(st);
            st.forwarded += sent;
            st.failed += failed;
            if self.last.get() {
                st.last_ticks.insert(T::NAME);
            }
        }
        Ok(n)
    }
    fn connect(&self) {
        let _ = self.inbox.connect();
    }
}

impl<T: Wire> Out<T> {
    /// Whether anything over there (a tool, or the launcher's collector for
    /// a served stage's output) subscribes to this copy, asked every
    /// `TOOLS_CHECK`. Until then samples wait in the reader's buffer (in
    /// real time the oldest are overwritten), and go when one comes.
    fn tool_attached(&self) -> bool {
        let (was, asked) = self.attached.get();
        if asked.is_some_and(|t| t.elapsed() < TOOLS_CHECK) {
            return was;
        }
        let now = self
            .publisher
            .matching_status()
            .wait()
            .is_ok_and(|m| m.matching());
        self.attached.set((now, Some(Instant::now())));
        now
    }
}

pub(super) struct OutThread {
    pub(super) ns: Namespace,
    pub(super) mode: Mode,
    pub(super) buffer: usize,
    pub(super) topics: Vec<(&'static str, bool)>,
    /// Topics that a stage on the other host reads.
    pub(super) stages_away: Vec<&'static str>,
    pub(super) session: zenoh::Session,
    pub(super) status: Shared,
    pub(super) stop: Arc<AtomicBool>,
}

impl OutThread {
    fn open(&self) -> Result<(Ipc, Vec<Box<dyn OutPort>>), String> {
        let node =
            Ipc::new(&self.ns, "bridge-out", self.mode, self.buffer).map_err(|e| e.to_string())?;
        let mut ports: Vec<Box<dyn OutPort>> = Vec::new();
        for &(topic, lossless) in &self.topics {
            let port: Result<Box<dyn OutPort>, Failure> =
                with_topic!(topic, T => self.port::<T>(&node, lossless));
            ports.push(port.map_err(|f| format!("{:#}", f.error))?);
        }
        Ok((node, ports))
    }

    fn port<T: Wire>(&self, node: &Ipc, lossless: bool) -> Result<Box<dyn OutPort>, Failure> {
        // Woken per batch where a stage over there waits for the samples
        // (and in lock-step, where every reader paces the pipeline); a copy
        // for tools and the collector is looked at every 20 ms while a tool
        // reads it, and not at all otherwise.
        let for_tools = self.mode == Mode::RealTime && !self.stages_away.contains(&T::NAME);
        let wake = match for_tools {
            false => ipc::ReaderWake::PerBatch,
            true => ipc::ReaderWake::Periodic,
        };
        let inbox = node
            .subscribe_with_wake::<T>(graph::BRIDGE, lossless, true, wake)
            .map_err(fail1)?;
        let publisher = self
            .session
            .declare_publisher(key(&self.ns, T::NAME))
            .congestion_control(match lossless {
                true => CongestionControl::Block,
                false => CongestionControl::Drop,
            })
            .express(!lossless)
            .wait()
            .map_err(|e| {
                fail1(anyhow!(
                    "bridge: cannot declare {}: {}",
                    T::NAME,
                    super::said(&e)
                ))
            })?;
        let credit = match lossless {
            true => {
                let c = Arc::new(Credit::default());
                let mine = c.clone();
                let k = key(&self.ns, &format!("meta/ack/{}/*", T::NAME));
                let sub = self
                    .session
                    .declare_subscriber(&k)
                    .callback(move |s| {
                        let from = s.key_expr().as_str().rsplit('/').next().unwrap_or("");
                        let b = s.payload().to_bytes();
                        if let Ok(n) = <[u8; 8]>::try_from(&b[..]) {
                            mine.ack(from, u64::from_le_bytes(n));
                        }
                    })
                    .wait()
                    .map_err(|e| {
                        fail1(anyhow!("bridge: cannot declare {k}: {}", super::said(&e)))
                    })?;
                Some((c, sub))
            }
            false => None,
        };
        let (credit, acks) = credit.unzip();
        Ok(Box::new(Out {
            inbox,
            publisher,
            tag: raw::type_tag::<T>().into(),
            last: Cell::new(false),
            credit,
            _acks: acks,
            sent: Cell::new(0),
            for_tools,
            attached: Cell::new((false, None)),
        }))
    }

    pub(super) fn run(self, ready: SyncSender<Result<(), String>>) {
        let (_node, ports) = match self.open() {
            Ok(p) => p,
            Err(e) => {
                let _ = ready.send(Err(e));
                return;
            }
        };
        let _ = ready.send(Ok(()));
        // The copies for tools have no listener: the loop looks at them
        // itself (every POLL_PERIOD while a tool reads one).
        let wake: Vec<&dyn Wakeable> = ports
            .iter()
            .filter(|p| !p.for_tools())
            .map(|p| p.wakeable())
            .collect();
        // iceoryx2 connects a subscriber on its next receive; until the run
        // is under way, connect every 20 ms so that no early sample waits.
        let t0 = Instant::now();
        let res = wait_loop::<TransferError>(&wake, |_| {
            for p in &ports {
                p.pump(&self.status, &self.stop)?;
            }
            if self.stop.load(Ordering::Relaxed) {
                return Ok(Flow::Stop);
            }
            if !wake.is_empty() && t0.elapsed() < Duration::from_secs(120) {
                ports.iter().for_each(|p| p.connect());
                return Ok(Flow::Wait(Some(ipc::POLL_PERIOD)));
            }
            let tool = ports.iter().any(|p| p.for_tools() && p.attached());
            Ok(Flow::Wait(Some(match tool {
                true => ipc::POLL_PERIOD,
                false => TOOLS_CHECK,
            })))
        });
        if let Err(e) = res {
            lock(&self.status)
                .fatal
                .get_or_insert(format!("bridge: {e}"));
        }
    }
}
