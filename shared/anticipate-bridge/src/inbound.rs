//! The bridge's `in` thread: takes the topics written on the other host
//! from the link, checks their type tags and publishes them here.

use super::arrive::{InPort, Refused, frame_port, in_port};
use super::key;
use super::out::{ACK_EVERY, Ack};
use super::status::{Shared, lock};
use crate::Failure;
use anticipate_contract::samples::{FLAG_LAST_TICK, FrameHeader};
use anticipate_contract::topics::{self, Namespace};
use anticipate_contract::trust::TickGate;
use anticipate_ipc::ipc::{self, Ipc, Mode, raw};
use anticipate_ipc::stage;
use anticipate_model::camera::CameraConfig;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{RecvTimeoutError, SyncSender, sync_channel};
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::qos::Priority;

enum Msg {
    Sample(usize, Vec<u8>, Vec<u8>),
    /// A message longer than any sample of its topic (its length, its
    /// tag): its bytes are not kept.
    TooLong(usize, usize, Vec<u8>),
    Start,
}

/// Most frames queued between zenoh and the `in` thread: the queue of
/// messages is bounded in number (`InThread::run`), which for frames of
/// up to 64 MiB would not bound its memory. In lock-step a frame waits for
/// room (the sender over there waits for our acknowledgements anyway); in
/// real time it is dropped and counted (`dropped`).
const FRAME_QUEUE: usize = 4;

/// See `InThread::run`'s acknowledgements.
const ACK_AFTER: Duration = Duration::from_millis(50);

/// The frames queued now, and a condition to wait on for room.
#[derive(Default)]
struct FrameRoom {
    queued: std::sync::Mutex<usize>,
    freed: std::sync::Condvar,
}

impl FrameRoom {
    /// Takes a place in the queue: when it is full, waits for one if
    /// `wait` says so (asked only then), or says there is none.
    fn take(&self, wait: impl FnOnce() -> bool, stop: &AtomicBool) -> bool {
        let mut q = self
            .queued
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let mut wait = Some(wait);
        let mut waits = false;
        while *q >= FRAME_QUEUE {
            waits |= wait.take().is_some_and(|w| w());
            if !waits || stop.load(Ordering::Relaxed) {
                return false;
            }
            q = self
                .freed
                .wait_timeout(q, Duration::from_millis(100))
                .map(|(g, _)| g)
                .unwrap_or_else(|e| e.into_inner().0);
        }
        *q += 1;
        true
    }

    fn release(&self) {
        let mut q = self
            .queued
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        *q = q.saturating_sub(1);
        self.freed.notify_all();
    }
}

pub(super) struct InThread {
    pub(super) ns: Namespace,
    pub(super) mode: Mode,
    pub(super) buffer: usize,
    pub(super) topics: Vec<&'static str>,
    pub(super) run: ipc::RunInfo,
    /// The run's camera (the scenario's), whose frames alone are taken.
    pub(super) camera: Option<CameraConfig>,
    /// Fire the start event here when the launcher starts (serve).
    pub(super) start: bool,
    /// Close the ports here when the launcher is gone (a tool's copy, which
    /// also sends no acknowledgements: it never holds the sender up).
    pub(super) follow: bool,
    pub(super) session: zenoh::Session,
    pub(super) status: Shared,
    pub(super) stop: Arc<AtomicBool>,
}

type Subs = Vec<zenoh::pubsub::Subscriber<()>>;

/// The thread's node, its ports (one per topic), its zenoh subscribers
/// and the frames' room in the queue.
type Opened = (Ipc, Vec<Box<dyn InPort>>, Subs, Arc<FrameRoom>);

impl InThread {
    fn open(&self, tx: &SyncSender<Msg>) -> Result<Opened, String> {
        let mut node =
            Ipc::new(&self.ns, "bridge-in", self.mode, self.buffer).map_err(|e| e.to_string())?;
        node.describe_run(self.run.clone());
        // The link brings the other host's topics from the run's start:
        // in lock-step exactly one tick after another, in real time with
        // the gaps a congested link drops (a tool's copy: from anywhere).
        let lockstep = self.mode == Mode::LockStep;
        let gate = TickGate::new(
            Some(self.run.ticks.saturating_sub(1)),
            Some(self.buffer as u64),
            (!self.follow).then_some(0),
        )
        .exact(lockstep);
        let pace = (!lockstep).then_some(self.run.rate_hz);
        let mut ports: Vec<Box<dyn InPort>> = Vec::new();
        let mut subs = Vec::new();
        let room = Arc::new(FrameRoom::default());
        for (i, &topic) in self.topics.iter().enumerate() {
            let (port, longest): (Result<Box<dyn InPort>, Failure>, usize) =
                match (topic, &self.camera) {
                    (topics::FRAME, Some(cam)) => (
                        frame_port(&node, cam, gate, !lockstep, pace),
                        size_of::<FrameHeader>() + cam.frame_bytes(),
                    ),
                    _ => anticipate_contract::with_topic!(topic, T => (
                        in_port::<T>(&node, gate, !lockstep, pace),
                        size_of::<T>()
                    ), other => (Err(anticipate_contract::failure::unknown_topic(other)), 0)),
                };
            ports.push(port.map_err(|f| format!("{:#}", f.error))?);
            let tx = tx.clone();
            let frames = (topic == topics::FRAME).then(|| room.clone());
            let (stop, status) = (self.stop.clone(), self.status.clone());
            let sub = self
                .session
                .declare_subscriber(key(&self.ns, topic))
                .callback(move |s| {
                    let tag = s
                        .attachment()
                        .map(|a| a.to_bytes().into_owned())
                        .unwrap_or_default();
                    // Nothing longer than the topic's samples is kept: the
                    // queue is bounded in bytes as well as in messages.
                    let len = s.payload().len();
                    if len > longest {
                        let _ = tx.send(Msg::TooLong(i, len, tag));
                        return;
                    }
                    // The last tick always goes: it ends the run here.
                    // (Its header alone is read: a frame is not copied to
                    // be looked at.)
                    let last = || {
                        let mut h = [0u8; size_of::<FrameHeader>()];
                        std::io::Read::read_exact(&mut s.payload().reader(), &mut h).is_ok()
                            && raw::frame_from_bytes(&h)
                                .is_some_and(|(h, _)| h.header.flags & FLAG_LAST_TICK != 0)
                    };
                    if let Some(room) = &frames
                        && !room.take(|| lockstep || last(), &stop)
                    {
                        lock(&status).counts.dropped += 1;
                        return;
                    }
                    let bytes = s.payload().to_bytes().into_owned();
                    // Full (a lock-step reader here is behind): wait, as
                    // the publisher over there waits for us.
                    let _ = tx.send(Msg::Sample(i, bytes, tag));
                })
                .wait()
                .map_err(|e| {
                    format!(
                        "bridge: cannot subscribe to {topic}: {}",
                        super::session::said(&e)
                    )
                })?;
            subs.push(sub);
        }
        if self.start {
            let tx = tx.clone();
            let sub = self
                .session
                .declare_subscriber(key(&self.ns, "meta/start"))
                .callback(move |_| {
                    let _ = tx.send(Msg::Start);
                })
                .wait()
                .map_err(|e| {
                    format!(
                        "bridge: cannot subscribe to the start: {}",
                        super::session::said(&e)
                    )
                })?;
            subs.push(sub);
        }
        Ok((node, ports, subs, room))
    }

    /// Counts a refused sample; the first of each reason is said once.
    fn refused(&self, topic: &str, why: &Refused) {
        let mut st = lock(&self.status);
        let n = st.refused.entry(why.name()).or_default();
        *n += 1;
        if *n == 1 {
            let what = match why {
                Refused::Type(what) => what.clone(),
                Refused::Tick(_) => {
                    format!("a sample on {} ({})", key(&self.ns, topic), why.name())
                }
                Refused::Value => format!(
                    "a sample on {} with a non-finite number",
                    key(&self.ns, topic)
                ),
            };
            eprintln!(
                "anticipate: bridge: refused {what}; such samples are counted and the run goes on"
            );
        }
    }

    pub(super) fn run(self, ready: SyncSender<Result<(), String>>) {
        let (tx, rx) = sync_channel::<Msg>(self.buffer * 4);
        let (node, mut ports, subs, room) = match self.open(&tx) {
            Ok(p) => p,
            Err(e) => {
                let _ = ready.send(Err(e));
                return;
            }
        };
        drop(tx);
        let _ = ready.send(Ok(()));
        let fail = |e: String| {
            lock(&self.status).fatal.get_or_insert(e);
        };
        let mut received = 0u64;
        let mut acks = Acks::new(&self.session, &self.ns, &ports, self.follow);
        'run: while !self.stop.load(Ordering::Relaxed) {
            let first = match rx.recv_timeout(Duration::from_millis(100)) {
                Ok(m) => m,
                Err(RecvTimeoutError::Timeout) => {
                    if self.follow && lock(&self.status).launcher_gone {
                        break;
                    }
                    acks.stale(&ports);
                    continue;
                }
                Err(RecvTimeoutError::Disconnected) => break,
            };
            let mut next = Some(first);
            let mut batch = 0;
            while let Some(m) = next {
                match self.take(m, &node, &mut ports, &room, &mut acks) {
                    Ok(taken) => received += u64::from(taken),
                    Err(e) => {
                        fail(format!("bridge: {e}"));
                        break 'run;
                    }
                }
                batch += 1;
                if batch % 64 == 0 {
                    break;
                }
                next = rx.try_recv().ok();
            }
            {
                let mut st = lock(&self.status);
                st.counts.received = received;
                st.counts.lost = ports.iter().map(|p| p.lost()).sum();
            }
            if let Err(e) = ports.iter_mut().try_for_each(|p| p.flush()) {
                fail(format!("bridge: {e}"));
                break;
            }
            acks.stale(&ports);
        }
        drop(subs);
        // The ports here close with the node; a tool reading them sees the
        // publishers go.
        drop(ports);
        drop(node);
    }

    /// One message from the link: a sample published here (true) or
    /// refused, said and counted (false), the launcher's start passed on;
    /// an error ends the link.
    fn take(
        &self,
        m: Msg,
        node: &Ipc,
        ports: &mut [Box<dyn InPort>],
        room: &FrameRoom,
        acks: &mut Acks<'_>,
    ) -> Result<bool, String> {
        match m {
            Msg::TooLong(i, len, tag) => {
                let why = Refused::Type(format!(
                    "a message of {len} bytes on {} tagged {:?}, longer than any of its samples",
                    key(&self.ns, ports[i].topic()),
                    String::from_utf8_lossy(&tag)
                ));
                self.refused(ports[i].topic(), &why);
            }
            Msg::Sample(i, bytes, tag) => {
                let pushed = ports[i].push(&bytes, &tag);
                if ports[i].topic() == topics::FRAME {
                    room.release();
                }
                match pushed? {
                    Ok(()) => {
                        acks.taken(i, ports[i].next_seq());
                        return Ok(true);
                    }
                    Err(why) => self.refused(ports[i].topic(), &why),
                }
            }
            Msg::Start => node.signal(stage::START_EVENT).map_err(|e| e.to_string())?,
        }
        Ok(false)
    }
}

/// The acknowledgements this side sends the sender over there, per topic
/// (none when it follows a run as a tool's copy): every `ACK_EVERY` samples
/// taken, and a topic's newest count also when it is older than
/// `ACK_AFTER`: on a lossy link fewer than `ACK_EVERY` of the sender's
/// window may arrive, and without a word from here its window would stay
/// shut.
struct Acks<'s> {
    session: &'s zenoh::Session,
    keys: Vec<String>,
    /// Samples taken per topic.
    counts: Vec<u64>,
    /// The count last acknowledged per topic, and when.
    acked: Vec<(u64, Instant)>,
    off: bool,
}

impl<'s> Acks<'s> {
    fn new(
        session: &'s zenoh::Session,
        ns: &Namespace,
        ports: &[Box<dyn InPort>],
        follow: bool,
    ) -> Self {
        let me = session.zid().to_string();
        Self {
            session,
            keys: ports
                .iter()
                .map(|p| key(ns, &format!("meta/ack/{}/{me}", p.topic())))
                .collect(),
            counts: vec![0; ports.len()],
            acked: vec![(0, Instant::now()); ports.len()],
            off: follow,
        }
    }

    /// Says that topic `i` has `counts[i]` samples taken, the next
    /// expected `next_seq`.
    fn send(&mut self, i: usize, next_seq: u64) {
        let a = Ack {
            count: self.counts[i],
            next_seq,
        };
        // Ahead of the samples in zenoh's queues; one lost under
        // congestion is made good by the next.
        let _ = self
            .session
            .put(&self.keys[i], a.to_bytes())
            .priority(Priority::InteractiveHigh)
            .wait();
        self.acked[i] = (self.counts[i], Instant::now());
    }

    /// One more sample of topic `i` taken.
    fn taken(&mut self, i: usize, next_seq: u64) {
        self.counts[i] += 1;
        if !self.off && self.counts[i].is_multiple_of(ACK_EVERY) {
            self.send(i, next_seq);
        }
    }

    /// Acknowledges every topic whose newest count is older than `ACK_AFTER`.
    fn stale(&mut self, ports: &[Box<dyn InPort>]) {
        for (i, p) in ports.iter().enumerate() {
            if !self.off
                && self.counts[i] > self.acked[i].0
                && self.acked[i].1.elapsed() >= ACK_AFTER
            {
                self.send(i, p.next_seq());
            }
        }
    }
}
