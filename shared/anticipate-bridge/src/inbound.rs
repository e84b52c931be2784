//! The bridge's `in` thread: takes the topics written on the other host
//! from the link, checks their type tags and publishes them here.

use super::key;
use super::out::{ACK_EVERY, Ack};
use super::status::{Shared, lock};
use crate::{Failure, fail1};
use anticipate_contract::samples::{FLAG_LAST_TICK, FrameHeader, Header};
use anticipate_contract::topics::{self, Namespace};
use anticipate_contract::trust::{TickGate, Verdict};
use anticipate_ipc::ipc::{
    self, FrameOutbox, Ipc, Mode, Outbox, Payload, Pixels, TransferError, Wire, raw,
};
use anticipate_ipc::stage;
use anticipate_model::camera::CameraConfig;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{RecvTimeoutError, SyncSender, sync_channel};
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::qos::Priority;

/// Why a sample from the link did not enter the domain.
#[derive(Debug)]
pub(super) enum Refused {
    /// Its type tag or size is not this build's sample's.
    Type(String),
    /// Its tick (`trust::TickGate`), or it is at or behind the newest taken.
    Tick(&'static str),
    /// A number the stage reading it checks is not finite (real time).
    Value,
}

impl Refused {
    /// The reason as summary.json names it.
    pub(super) fn name(&self) -> &'static str {
        match self {
            Self::Type(_) => "type",
            Self::Tick(why) => why,
            Self::Value => "value",
        }
    }
}

/// A topic taken from the link and published here.
trait InPort {
    fn topic(&self) -> &'static str;
    /// Checks a sample from the link and publishes it here. `Ok(false)`:
    /// refused (and why), nothing published.
    fn push(&mut self, bytes: &[u8], tag: &[u8]) -> Result<Result<(), Refused>, String>;
    /// Samples the link lost so far (gaps in the sequence numbers of
    /// those taken: in real time zenoh drops under congestion).
    fn lost(&self) -> u64;
    /// The sequence number after the newest sample taken (0: none yet).
    fn next_seq(&self) -> u64;
    fn flush(&mut self) -> Result<(), TransferError>;
}

/// What every port checks of a sample's header before it enters the
/// domain, and what it counts of the sequence.
struct Admit {
    gate: TickGate,
    last: Option<u64>,
    /// The sequence number the next sample should have, and the gaps so far.
    next_seq: Option<u64>,
    lost: u64,
    /// Real time: non-finite numbers are refused here (in lock-step the
    /// stage holds its output on them, so that the run goes on).
    check_values: bool,
    /// Real time: the stream's pace (`Pace`).
    pace: Option<Pace>,
}

/// In real time a stream over a link can jump further than a reader's
/// buffer (a congested link drops whole seconds), but not further than the
/// time since its newest sample allows: the gate's window grows by twice
/// the run's rate for every second since the last sample taken. Without
/// it a slow link that lost more than a window's worth locked the topic
/// out for good (every later sample too far ahead of the stale newest),
/// the last tick with it, and the run never ended.
struct Pace {
    rate_hz: f64,
    /// The gate's window at rest.
    window: u64,
    since: std::time::Instant,
}

impl Admit {
    /// `rate_hz`: the run's, in real time (None in lock-step).
    fn new(gate: TickGate, every_tick: bool, check_values: bool, rate_hz: Option<f64>) -> Self {
        let gate = gate.for_topic(every_tick);
        let pace = rate_hz.zip(gate.window).map(|(rate_hz, window)| Pace {
            rate_hz,
            window,
            since: std::time::Instant::now(),
        });
        Self {
            gate,
            last: None,
            next_seq: None,
            lost: 0,
            check_values,
            pace,
        }
    }

    /// Whether a sample with header `h` (and finite numbers or not) may
    /// be published here; if so, it counts as taken.
    fn admit(&mut self, h: &Header, finite: bool) -> Result<(), Refused> {
        if let Some(p) = &self.pace {
            let moved = p.since.elapsed().as_secs_f64() * p.rate_hz * 2.0;
            self.gate.window = Some(p.window.saturating_add(moved.min(1e15) as u64));
        }
        match self.gate.check(self.last, h.tick, h.seq) {
            Verdict::Take => {}
            Verdict::Behind => return Err(Refused::Tick("behind")),
            Verdict::Refused(r) => return Err(Refused::Tick(r.name())),
        }
        if self.check_values && !finite {
            return Err(Refused::Value);
        }
        self.last = Some(h.tick);
        if let Some(p) = &mut self.pace {
            p.since = std::time::Instant::now();
        }
        // A restarted publisher starts again (lower): not a loss.
        if let Some(want) = self.next_seq.filter(|w| h.seq > *w) {
            self.lost += h.seq - want;
        }
        self.next_seq = Some(h.seq + 1);
        Ok(())
    }
}

/// One topic's port from the link, whatever its payload `P` (`K` says how
/// its bytes are taken: `Samples` or `Frames`).
struct In<P: Payload, K: Arrive<P>> {
    out: Outbox<P>,
    tag: String,
    admit: Admit,
    /// What every sample of the topic must be besides (`Arrive::Expected`).
    expected: K::Expected,
}

/// Fixed-size samples from the link: their layout's bytes.
struct Samples;
/// The camera's frames from the link: a header and pixels, which must be
/// one of the run's camera's (its sides, stride and encoding, and exactly
/// its bytes).
struct Frames;

/// How the bytes of a payload `P` from the link are taken.
trait Arrive<P: Payload> {
    /// What a sample must match beyond its type tag (a frame: the camera's
    /// header, tick, stamps and control aside).
    type Expected;
    /// What `take` found in the bytes.
    type Arrival<'b>;
    /// "sample" or "frame", for a refusal.
    const NOUN: &'static str;
    /// The sample `bytes` hold, if they are one this port takes.
    fn take<'b>(bytes: &'b [u8], expected: &Self::Expected) -> Option<Self::Arrival<'b>>;
    /// Its common header, and whether the numbers a stage checks are finite.
    fn checked<'a>(a: &'a Self::Arrival<'_>) -> (&'a Header, bool);
    /// What this port takes, for a refusal (`tag`: this build's type tag).
    fn wanted(tag: &str, expected: &Self::Expected) -> String;
    /// Publishes it here, header and all.
    fn forward(out: &mut Outbox<P>, a: Self::Arrival<'_>) -> Result<(), TransferError>;
}

impl<T: Wire> Arrive<T> for Samples {
    type Expected = ();
    type Arrival<'b> = T;
    const NOUN: &'static str = "sample";
    fn take(bytes: &[u8], _expected: &()) -> Option<T> {
        raw::from_bytes::<T>(bytes)
    }
    fn checked(s: &T) -> (&Header, bool) {
        (s.header(), s.values_finite())
    }
    fn wanted(tag: &str, _expected: &()) -> String {
        format!("this build's are {tag}")
    }
    fn forward(out: &mut Outbox<T>, s: T) -> Result<(), TransferError> {
        out.forward(s)
    }
}

impl Arrive<Pixels> for Frames {
    type Expected = FrameHeader;
    type Arrival<'b> = (FrameHeader, &'b [u8]);
    const NOUN: &'static str = "frame";
    fn take<'b>(bytes: &'b [u8], e: &FrameHeader) -> Option<(FrameHeader, &'b [u8])> {
        raw::frame_from_bytes(bytes).filter(|(h, px)| {
            (h.width, h.height, h.stride, h.encoding) == (e.width, e.height, e.stride, e.encoding)
                && h.check(px.len()).is_ok()
        })
    }
    fn checked<'a>(a: &'a (FrameHeader, &[u8])) -> (&'a Header, bool) {
        (&a.0.header, a.0.u_applied.iter().all(|u| u.is_finite()))
    }
    fn wanted(tag: &str, e: &FrameHeader) -> String {
        format!(
            "this run's camera's are {tag} ({} bytes)",
            frame_message_bytes(e)
        )
    }
    fn forward(
        out: &mut FrameOutbox,
        (h, pixels): (FrameHeader, &[u8]),
    ) -> Result<(), TransferError> {
        out.forward(h, pixels)
    }
}

impl<P: Payload, K: Arrive<P>> InPort for In<P, K>
where
    Outbox<P>: ipc::Output,
{
    fn topic(&self) -> &'static str {
        P::TOPIC
    }
    fn push(&mut self, bytes: &[u8], tag: &[u8]) -> Result<Result<(), Refused>, String> {
        let arrival = (tag == self.tag.as_bytes())
            .then(|| K::take(bytes, &self.expected))
            .flatten();
        let Some(a) = arrival else {
            return Ok(Err(Refused::Type(format!(
                "a {} on {} tagged {:?} ({} bytes), where {}",
                K::NOUN,
                self.out.service_name(),
                String::from_utf8_lossy(tag),
                bytes.len(),
                K::wanted(&self.tag, &self.expected)
            ))));
        };
        let (h, finite) = K::checked(&a);
        if let Err(why) = self.admit.admit(h, finite) {
            return Ok(Err(why));
        }
        K::forward(&mut self.out, a).map_err(|e| e.to_string())?;
        Ok(Ok(()))
    }
    fn lost(&self) -> u64 {
        self.admit.lost
    }
    fn next_seq(&self) -> u64 {
        self.admit.next_seq.unwrap_or(0)
    }
    fn flush(&mut self) -> Result<(), TransferError> {
        ipc::Output::flush(&mut self.out)
    }
}

fn in_port<T: Wire>(
    node: &Ipc,
    gate: TickGate,
    check_values: bool,
    rate_hz: Option<f64>,
) -> Result<Box<dyn InPort>, Failure> {
    Ok(Box::new(In::<T, Samples> {
        out: node.publish::<T>().map_err(fail1)?,
        tag: raw::type_tag::<T>(),
        admit: Admit::new(gate, T::EVERY_TICK, check_values, rate_hz),
        expected: (),
    }))
}

/// The bytes of one frame of the camera whose header is `e` as the link
/// carries it (`raw::frame_to_bytes`).
fn frame_message_bytes(e: &FrameHeader) -> usize {
    size_of::<FrameHeader>() + usize::try_from(e.bytes()).unwrap_or(usize::MAX)
}

fn frame_port(
    node: &Ipc,
    cam: &CameraConfig,
    gate: TickGate,
    check_values: bool,
    rate_hz: Option<f64>,
) -> Result<Box<dyn InPort>, Failure> {
    Ok(Box::new(In::<Pixels, Frames> {
        out: node
            .publish_frames(topics::FRAME, cam.frame_bytes())
            .map_err(fail1)?,
        tag: raw::frame_tag(),
        admit: Admit::new(gate, true, check_values, rate_hz),
        expected: FrameHeader::for_camera(cam, Header::default(), [0.0; 2]),
    }))
}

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
        let me = self.session.zid().to_string();
        let mut counts = vec![0u64; ports.len()];
        let ack_keys: Vec<String> = ports
            .iter()
            .map(|p| key(&self.ns, &format!("meta/ack/{}/{me}", p.topic())))
            .collect();
        let ack = |i: usize, a: Ack| {
            // Ahead of the samples in zenoh's queues; one lost under
            // congestion is made good by the next.
            let _ = self
                .session
                .put(&ack_keys[i], a.to_bytes())
                .priority(Priority::InteractiveHigh)
                .wait();
        };
        // A topic's newest count is also acknowledged when it is older
        // than `ACK_AFTER` (not only every `ACK_EVERY` samples): on a
        // lossy link fewer than `ACK_EVERY` of the sender's window may
        // arrive, and without a word from here its window would stay shut.
        let mut acked = vec![(0u64, Instant::now()); ports.len()];
        let stale = |acked: &mut [(u64, Instant)], counts: &[u64], ports: &[Box<dyn InPort>]| {
            for (i, p) in ports.iter().enumerate() {
                if !self.follow && counts[i] > acked[i].0 && acked[i].1.elapsed() >= ACK_AFTER {
                    let next_seq = p.next_seq();
                    ack(
                        i,
                        Ack {
                            count: counts[i],
                            next_seq,
                        },
                    );
                    acked[i] = (counts[i], Instant::now());
                }
            }
        };
        'run: while !self.stop.load(Ordering::Relaxed) {
            let first = match rx.recv_timeout(Duration::from_millis(100)) {
                Ok(m) => m,
                Err(RecvTimeoutError::Timeout) => {
                    if self.follow && lock(&self.status).launcher_gone {
                        break;
                    }
                    stale(&mut acked, &counts, &ports);
                    continue;
                }
                Err(RecvTimeoutError::Disconnected) => break,
            };
            let mut next = Some(first);
            let mut batch = 0;
            while let Some(m) = next {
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
                        match pushed {
                            Ok(Ok(())) => {
                                received += 1;
                                counts[i] += 1;
                                if !self.follow && counts[i] % ACK_EVERY == 0 {
                                    let next_seq = ports[i].next_seq();
                                    ack(
                                        i,
                                        Ack {
                                            count: counts[i],
                                            next_seq,
                                        },
                                    );
                                    acked[i] = (counts[i], Instant::now());
                                }
                            }
                            Ok(Err(why)) => self.refused(ports[i].topic(), &why),
                            Err(e) => {
                                fail(format!("bridge: {e}"));
                                break 'run;
                            }
                        }
                    }
                    Msg::Start => {
                        if let Err(e) = node.signal(stage::START_EVENT) {
                            fail(format!("bridge: {e}"));
                            break 'run;
                        }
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
            stale(&mut acked, &counts, &ports);
        }
        drop(subs);
        // The ports here close with the node; a tool reading them sees the
        // publishers go.
        drop(ports);
        drop(node);
    }
}
