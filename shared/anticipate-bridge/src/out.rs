//! The bridge's `out` thread: reads the topics written on this host and
//! puts them on the link, holding a lock-step topic to the receivers' pace.

use super::key;
use super::status::{Shared, lock};
use crate::{Failure, fail1};
use anticipate_contract::graph;
use anticipate_contract::samples::{FLAG_LAST_TICK, Header};
use anticipate_contract::topics::{self, Namespace};
use anticipate_ipc::ipc::{
    self, Flow, Inbox, Ipc, Mode, Payload, TransferError, Wakeable, Wire, raw, wait_loop,
};
use std::cell::{Cell, RefCell};
use std::collections::{BTreeMap, VecDeque};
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

/// What an `Out` reads here: a topic's samples, or the camera's frames.
trait Source {
    fn name(&self) -> &'static str;
    fn wakeable(&self) -> &dyn Wakeable;
    fn connect(&self);
    /// Hands each sample waiting to `f`: its header, and the bytes to put
    /// on the link.
    fn take(&self, f: &mut dyn FnMut(Header, Vec<u8>)) -> Result<usize, TransferError>;
}

/// A sample goes as its layout's bytes, a frame as its header's bytes and
/// then its pixels (`Payload::to_bytes`).
impl<P: Payload> Source for Inbox<P> {
    fn name(&self) -> &'static str {
        P::TOPIC
    }
    fn wakeable(&self) -> &dyn Wakeable {
        self
    }
    fn connect(&self) {
        let _ = Inbox::connect(self);
    }
    fn take(&self, f: &mut dyn FnMut(Header, Vec<u8>)) -> Result<usize, TransferError> {
        self.take_all(|s| f(*P::header(&s), P::to_bytes(&s)))
    }
}

struct Out<S: Source> {
    inbox: S,
    publisher: zenoh::pubsub::Publisher<'static>,
    /// For the last tick's put (`pump`).
    session: zenoh::Session,
    /// The type tag, built once (a clone shares its bytes).
    tag: zenoh::bytes::ZBytes,
    last: Cell<bool>,
    /// The receivers' acknowledgements (topics that a stage or the
    /// collector over there reads: all but the copies for tools).
    credit: Option<Arc<Credit>>,
    /// Lock-step: wait for the receivers; real time: drop what the link
    /// cannot take (counted), never wait.
    lossless: bool,
    /// Real time: the `seq` of the samples put and not yet taken by the
    /// slowest receiver, as far as its acknowledgements say (at most
    /// `RT_WINDOW`; a sample the link lost goes when a later one is taken).
    on_way: RefCell<VecDeque<u64>>,
    _acks: Option<zenoh::pubsub::Subscriber<()>>,
    sent: Cell<u64>,
    /// See `OutPort::for_tools`.
    for_tools: bool,
    /// A lock-step topic that neither a stage nor the collector over there
    /// reads (not lossless): tools' copies, which the window drops by
    /// design rather than hold up the run (`tools_dropped`). In real time
    /// a drop here is of a topic a stage over there reads: the link was
    /// behind.
    tools_copy: bool,
    /// For tools: whether one is attached, and when that was last asked.
    attached: Cell<(bool, Option<Instant>)>,
}

/// How often a copy for tools asks zenoh whether a tool is attached, and
/// how long the out thread sleeps when none is and nothing else is read.
const TOOLS_CHECK: Duration = Duration::from_millis(250);

/// How many samples of a lock-step topic may be on the way (sent, not yet
/// published by the receiving bridge; real time: `RT_WINDOW`, beyond which
/// a sample is dropped here and counted, since a slow link's buffers, the
/// kernel's, zenoh's or QUIC's, would otherwise hold minutes of old
/// samples and deliver them late rather than drop any: tests/netns.rs,
/// docs/benchmarks-history.md). Zenoh's blocking congestion control
/// holds a publisher only when the link's buffers are full, which on a
/// fast link is thousands of samples; this keeps the lock-step pipeline as
/// tight across the link as at home, where a reader's buffer holds it: a
/// row's slowest topic stays within a reader's buffer here, the window and
/// a buffer there (plus the same on the way back) of the newest.
/// Lossless topics are also batched (not express): in lock-step a link's
/// cost is per message, not its latency (10,000 ticks with a remote
/// adaptive-response took 0.82 s express, 0.21 s batched, on loopback).
const WINDOW: u64 = 64;

/// The same in real time, smaller: a sample that waited behind 32 others
/// is stale, and on a slow link what is on the way delays zenoh's own
/// messages too (its keep-alives, which hold the 1 s lease).
const RT_WINDOW: u64 = 2 * ACK_EVERY;

/// Every how many samples the receiving bridge acknowledges a topic.
pub(super) const ACK_EVERY: u64 = 16;

/// One receiver's acknowledgement: how many samples of the topic it took,
/// and the sequence number after the newest of them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct Ack {
    pub(super) count: u64,
    pub(super) next_seq: u64,
}

impl Ack {
    pub(super) fn to_bytes(self) -> Vec<u8> {
        [self.count.to_le_bytes(), self.next_seq.to_le_bytes()].concat()
    }

    fn from_bytes(b: &[u8]) -> Option<Self> {
        let (c, n) = b.split_at_checked(8)?;
        Some(Self {
            count: u64::from_le_bytes(c.try_into().ok()?),
            next_seq: u64::from_le_bytes(n.try_into().ok()?),
        })
    }
}

/// The receivers' acknowledgements of one topic (by zenoh id), and a
/// condition to wait on for more.
#[derive(Default)]
struct Credit {
    acked: Mutex<BTreeMap<String, Ack>>,
    more: std::sync::Condvar,
}

impl Credit {
    /// Lock-step: whether fewer than `WINDOW` samples after `sent` (a
    /// count) are unacknowledged by the slowest receiver (none heard from
    /// yet: go).
    fn room(acked: &BTreeMap<String, Ack>, sent: u64) -> bool {
        // (Saturating: a count is a peer's word.)
        acked
            .values()
            .all(|a| sent < a.count.saturating_add(WINDOW))
    }

    /// Waits until `room`, or `stop`.
    fn wait(&self, sent: u64, stop: &AtomicBool) {
        let mut acked = self
            .acked
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        loop {
            if Self::room(&acked, sent) || stop.load(Ordering::Relaxed) {
                return;
            }
            acked = self
                .more
                .wait_timeout(acked, Duration::from_millis(100))
                .map(|(g, _)| g)
                .unwrap_or_else(|e| e.into_inner().0);
        }
    }

    /// Real time: the `seq` after the newest sample the slowest receiver
    /// has taken (None: none heard from yet).
    fn slowest_next_seq(&self) -> Option<u64> {
        let acked = self
            .acked
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        acked.values().map(|a| a.next_seq).min()
    }

    fn ack(&self, from: &str, a: Ack) {
        let mut acked = self
            .acked
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let e = acked.entry(from.to_owned()).or_default();
        // A publisher restarted from a checkpoint sends lower numbers
        // again: its samples then count as on the way (none), not ahead.
        e.count = e.count.max(a.count);
        e.next_seq = e.next_seq.max(a.next_seq);
        self.more.notify_all();
    }
}

impl<S: Source> OutPort for Out<S> {
    fn wakeable(&self) -> &dyn Wakeable {
        self.inbox.wakeable()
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
        let (mut sent, mut failed, mut dropped) = (0, 0, 0);
        let n = self.inbox.take(&mut |h, bytes| {
            let (seq, last) = (h.seq, h.flags & FLAG_LAST_TICK != 0);
            if let Some(c) = &self.credit {
                if self.lossless {
                    c.wait(self.sent.get(), stop);
                } else if !last && !self.room(c) {
                    // (The last tick always goes: it ends the run over there.)
                    dropped += 1;
                    return;
                }
            }
            self.sent.set(self.sent.get() + 1);
            let put = match last && !self.lossless {
                // A real-time publisher's puts are dropped by zenoh when its
                // queue is full (a slow link with frames of 300 KiB, always);
                // the last tick must arrive: it ends the run over there.
                true => self
                    .session
                    .put(self.publisher.key_expr().clone(), bytes)
                    .congestion_control(CongestionControl::Block)
                    .attachment(self.tag.clone())
                    .wait(),
                false => self
                    .publisher
                    .put(bytes)
                    .attachment(self.tag.clone())
                    .wait(),
            };
            match put {
                Ok(()) => sent += 1,
                Err(_) => failed += 1,
            }
            if self.credit.is_some() && !self.lossless {
                self.on_way.borrow_mut().push_back(seq);
            }
            if last {
                self.last.set(true);
            }
        })?;
        if n > 0 {
            let mut st = lock(st);
            st.counts.sent += sent;
            st.counts.failed += failed;
            // A copy only tools read that found no room is not the
            // pipeline's loss (`Out::tools_copy`).
            match self.tools_copy {
                true => st.counts.tools_dropped += dropped,
                false => st.counts.dropped += dropped,
            }
            if self.last.get() {
                st.last_ticks.insert(self.inbox.name());
            }
        }
        Ok(n)
    }
    fn connect(&self) {
        self.inbox.connect();
    }
}

impl<S: Source> Out<S> {
    /// Real time: whether fewer than `RT_WINDOW` samples are on the way
    /// to the slowest receiver (those before the `seq` it takes next have
    /// arrived or are lost).
    fn room(&self, c: &Credit) -> bool {
        rt_room(&mut self.on_way.borrow_mut(), c.slowest_next_seq())
    }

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

/// Real time: forgets the samples of `on_way` before `next` (the `seq`
/// the slowest receiver takes next: they arrived or the link lost them)
/// and says whether fewer than `RT_WINDOW` are left.
fn rt_room(on_way: &mut VecDeque<u64>, next: Option<u64>) -> bool {
    if let Some(next) = next {
        on_way.retain(|s| *s >= next);
    }
    on_way.len() < RT_WINDOW as usize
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
            let port: Result<Box<dyn OutPort>, Failure> = match topic {
                topics::FRAME => self.frame_port(&node, lossless),
                _ => anticipate_contract::with_topic!(topic, T => self.port::<T>(&node, lossless)),
            };
            ports.push(port.map_err(|f| format!("{:#}", f.error))?);
        }
        Ok((node, ports))
    }

    fn port<T: Wire>(&self, node: &Ipc, lossless: bool) -> Result<Box<dyn OutPort>, Failure> {
        // Woken per batch where a stage over there waits for the samples
        // (and in lock-step, where every reader paces the pipeline); a copy
        // for tools and the collector is looked at every 20 ms while a tool
        // reads it, and not at all otherwise.
        let wake = match self.for_tools(T::NAME) {
            false => ipc::ReaderWake::PerBatch,
            true => ipc::ReaderWake::Periodic,
        };
        let inbox = node
            .subscribe_with_wake::<T>(graph::BRIDGE, lossless, true, wake)
            .map_err(fail1)?;
        self.out(inbox, raw::type_tag::<T>(), lossless)
    }

    /// The frames: read as every frame reader is, woken at each.
    fn frame_port(&self, node: &Ipc, lossless: bool) -> Result<Box<dyn OutPort>, Failure> {
        let inbox = node
            .subscribe_frames(topics::FRAME, graph::BRIDGE, lossless, true)
            .map_err(fail1)?;
        self.out(inbox, raw::frame_tag(), lossless)
    }

    /// A real-time copy that no stage over there reads (`OutPort::for_tools`).
    fn for_tools(&self, topic: &str) -> bool {
        self.mode == Mode::RealTime && !self.stages_away.contains(&topic)
    }

    fn out<S: Source + 'static>(
        &self,
        inbox: S,
        tag: String,
        lossless: bool,
    ) -> Result<Box<dyn OutPort>, Failure> {
        let name = inbox.name();
        let for_tools = self.for_tools(name);
        let publisher = self
            .session
            .declare_publisher(key(&self.ns, name))
            .congestion_control(match lossless {
                true => CongestionControl::Block,
                false => CongestionControl::Drop,
            })
            .express(!lossless)
            .wait()
            .map_err(|e| super::session::cannot_declare(&name, &e))?;
        let credit = match lossless || !for_tools {
            true => {
                let c = Arc::new(Credit::default());
                let mine = c.clone();
                let k = key(&self.ns, &format!("meta/ack/{name}/*"));
                let sub = self
                    .session
                    .declare_subscriber(&k)
                    .callback(move |s| {
                        let from = s.key_expr().as_str().rsplit('/').next().unwrap_or("");
                        if let Some(a) = Ack::from_bytes(&s.payload().to_bytes()) {
                            mine.ack(from, a);
                        }
                    })
                    .wait()
                    .map_err(|e| super::session::cannot_declare(&k, &e))?;
                Some((c, sub))
            }
            false => None,
        };
        let (credit, acks) = credit.unzip();
        Ok(Box::new(Out {
            inbox,
            publisher,
            session: self.session.clone(),
            tag: tag.into(),
            last: Cell::new(false),
            credit,
            lossless,
            on_way: RefCell::new(VecDeque::new()),
            _acks: acks,
            sent: Cell::new(0),
            for_tools,
            tools_copy: !lossless && self.mode == Mode::LockStep,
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Real time: 32 on the way and no word from the receiver: no room;
    /// it has taken up to 9 (one of those, 5, the link lost): room for 10
    /// more; a restarted publisher's lower numbers count as arrived.
    #[test]
    fn real_time_keeps_at_most_rt_window_on_the_way() {
        let mut on_way: VecDeque<u64> = (0..RT_WINDOW).collect();
        assert!(!rt_room(&mut on_way, None));
        assert!(rt_room(&mut on_way, Some(10)));
        assert_eq!(on_way.len() as u64, RT_WINDOW - 10);
        on_way.extend([RT_WINDOW, 3]);
        assert!(rt_room(&mut on_way, Some(12)));
        assert_eq!(on_way.front(), Some(&12));
        assert!(!on_way.contains(&3));
    }

    #[test]
    fn an_acknowledgement_is_two_numbers_and_nothing_else() {
        let a = Ack {
            count: 7,
            next_seq: 9,
        };
        assert_eq!(Ack::from_bytes(&a.to_bytes()), Some(a));
        assert_eq!(Ack::from_bytes(&[0; 8]), None);
        assert_eq!(Ack::from_bytes(&[0; 17]), None);
    }

    /// A peer's count near u64::MAX does not wrap the lock-step window.
    #[test]
    fn a_huge_count_leaves_room() {
        let mut acked = BTreeMap::new();
        let count = u64::MAX - 1;
        acked.insert("peer".to_owned(), Ack { count, next_seq: 0 });
        assert!(Credit::room(&acked, 5));
    }
}
