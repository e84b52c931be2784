//! The ports of the bridge's `in` thread: what it checks of each sample
//! from the link (its type tag and layout, a frame's camera, its tick, its
//! numbers, its sequence) before it publishes it here, one port a topic
//! whatever its payload.

use crate::{Failure, fail1};
use anticipate_contract::samples::{FrameHeader, Header};
use anticipate_contract::topics;
use anticipate_contract::trust::{TickGate, Verdict};
use anticipate_ipc::ipc::{
    self, FrameOutbox, Ipc, Outbox, Payload, Pixels, TransferError, Wire, raw,
};
use anticipate_model::camera::CameraConfig;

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
pub(super) trait InPort {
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

pub(super) fn in_port<T: Wire>(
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

pub(super) fn frame_port(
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
