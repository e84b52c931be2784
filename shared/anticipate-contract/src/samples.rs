//! Every sample that crosses a process boundary: fixed-size `#[repr(C)]`
//! structs with stable iceoryx2 type names, so that other language bindings
//! and iceoryx2's `iox2` tool can open our services. The topic each travels
//! on is in `topics`; docs/topics.md is the user-facing description.
//!
//! Units: positions m, velocities m/s, accelerations m/s^2, times ns of
//! CLOCK_MONOTONIC. States are `[vel1, vel2, pos1, pos2]` (velocities first).

use anticipate_model::{
    AdaptiveOutput, Control, DetectorOutput, Params, Percept, ScheduledWorld, State, World,
};
// With the `iceoryx2` feature the samples derive its `ZeroCopySend` (the
// derive needs the trait in scope): a type-level promise only, no code here
// talks to iceoryx2 (that is `anticipate-ipc`).
#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

mod camera;
pub use camera::{
    ENCODING_MONO8, ENCODING_RGB8, FLAG_BALL_NOT_FOUND, FrameError, FrameHeader, MeasuredSample,
};

/// Header flag: this stage rejected its input for tick k (a non-finite
/// number) and repeats its last good output.
pub const FLAG_INPUT_REJECTED: u32 = 1;
/// Header flag (drive samples): u(k - 1) had not arrived by tick k's
/// deadline, and the world held the previous control.
pub const FLAG_DEADLINE_MISSED: u32 = 2;

/// Header flag: this is the last tick of the run (every topic but `events`
/// publishes one such sample); tools stop when they have seen it.
pub const FLAG_LAST_TICK: u32 = 4;

/// Header flag (percept and adaptive samples): x_tau(k) is not a
/// measurement: the tracker had not found the ball in the frame it comes
/// from, or had found it again too recently to be settled. The adaptive
/// response learns nothing from it (it holds its output), the detector
/// neither fires on it nor counts it, and the controller searches
/// (docs/camera.md, "Losing the ball").
pub const FLAG_NOT_MEASURED: u32 = 16;

/// Header flag (percept and adaptive samples, real time only): the input
/// of tick k had not come when the next one did (a source's tick missed),
/// so the sample repeats the last good one; `FLAG_INPUT_REJECTED` is set as
/// well, and a reader that knows only that holds as for a rejected input.
/// Not a fault of the numbers: summary.json counts these ticks apart
/// (`inputs_missing`).
pub const FLAG_INPUT_MISSING: u32 = 32;

/// The common first field of every sample.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    Eq,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("anticipate::Header")
)]
pub struct Header {
    /// The tick k this sample belongs to (t = k / rate_hz).
    pub tick: u64,
    /// Per-publisher sequence number, 0, 1, 2, ... without gaps: a subscriber
    /// that sees a gap has lost samples.
    pub seq: u64,
    /// When the drive state x(k) of this tick was published by the world (ns).
    pub origin_ns: u64,
    /// When this stage received the last input it needed for this tick (ns);
    /// for the world's drive sample of tick k: when u(k - 1) arrived.
    pub received_ns: u64,
    /// When this stage published this sample (ns).
    pub published_ns: u64,
    /// `FLAG_*` bits.
    pub flags: u32,
    /// Always 0; keeps the layout free of implicit padding.
    pub reserved: u32,
}

/// The transport's layout promise, which every sample type keeps: with the
/// `iceoryx2` feature, iceoryx2's `ZeroCopySend` (derived with each type's
/// stable name, which a process in another language gives its payload);
/// without it, nothing. `topics::Topic` has it as a supertrait, so that the
/// adapter needs no bound of its own.
#[cfg(feature = "iceoryx2")]
pub trait ZeroCopy: ZeroCopySend {}
#[cfg(feature = "iceoryx2")]
impl<T: ZeroCopySend> ZeroCopy for T {}
/// The transport's layout promise (see the `iceoryx2` feature): nothing
/// without a transport.
#[cfg(not(feature = "iceoryx2"))]
pub trait ZeroCopy {}
#[cfg(not(feature = "iceoryx2"))]
impl<T> ZeroCopy for T {}

/// Access to the common header, for the IPC adapter and the tools.
pub trait HasHeader {
    /// The header.
    fn header(&self) -> &Header;
    /// The header, mutably.
    fn header_mut(&mut self) -> &mut Header;
}

macro_rules! has_header {
    ($($t:ty),*) => {$(
        impl HasHeader for $t {
            fn header(&self) -> &Header { &self.header }
            fn header_mut(&mut self) -> &mut Header { &mut self.header }
        }
    )*};
}

/// x(k), the drive state in the image plane, with the control that produced it.
/// Published by `world-simulator` once per tick.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("anticipate::DriveState")
)]
// The schema keeps the name recordings have always carried.
#[schemars(rename = "DriveState")]
pub struct DriveSample {
    /// Common header.
    pub header: Header,
    /// x(k) = v(k) - c(k), `[vel1, vel2, pos1, pos2]`.
    pub x: [f64; 4],
    /// The control u(k - 1)[0..2] = -cddot the world applied to reach x(k)
    /// (zero at k = 0): the perception's u_tau is made of these.
    pub u_applied: [f64; 2],
}

/// The ground truth of tick k, for tools and scoring only (no stage of the
/// architecture may read it). Published by `world-simulator`.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("anticipate::GroundTruth")
)]
#[schemars(rename = "GroundTruth")]
pub struct TruthSample {
    /// Common header.
    pub header: Header,
    /// theta(k), the true drive parameters.
    pub theta: [f64; 2],
    /// Ball state v(k).
    pub ball: [f64; 4],
    /// Camera state c(k).
    pub camera: [f64; 4],
    /// Index of the plane the ball is on (0-based).
    pub segment: u32,
    /// Always 0.
    pub reserved: u32,
}

/// What is perceived at tick k. Published by `delayed-perception`.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("anticipate::Percept")
)]
pub struct PerceptSample {
    /// Common header.
    pub header: Header,
    /// x_tau(k) = x(k - d) plus sensor noise (x(0) while k < d).
    pub x_tau: [f64; 4],
    /// u_tau(k)[0..2] = u(k - d)[0..2] (zero while k < d).
    pub u_tau: [f64; 2],
}

/// The adaptive response at tick k. Published by `adaptive-response`.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("anticipate::Adaptive")
)]
pub struct AdaptiveSample {
    /// Common header.
    pub header: Header,
    /// y*(k).
    pub ystar: [f64; 4],
    /// alpha(k), the learnt drive parameters.
    pub alpha: [f64; 2],
    /// V(k) = 1/2 |y*(k) - x_tau(k)|^2, the prediction error.
    pub v: f64,
}

/// The anticipating response and the control of tick k. Published by
/// `anticipating-response`; the world applies `u` from tick k to k + 1.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("anticipate::Control")
)]
pub struct ControlSample {
    /// Common header.
    pub header: Header,
    /// y(k), the anticipated drive state (synchronised: y(k) = x(k)).
    pub y: [f64; 4],
    /// u(k)[0..2] = -cddot(k), the camera command.
    pub u: [f64; 2],
}

/// The detector's statistic at tick k. Published by `event-detector` every tick.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("anticipate::Detection")
)]
pub struct DetectionSample {
    /// Common header.
    pub header: Header,
    /// b(k) (dimensionless); 0 until the window is full or when sigma = 0.
    pub b: f64,
    /// 1 at an event boundary, else 0.
    pub event: u32,
    /// Always 0.
    pub reserved: u32,
}

/// An event boundary. Published by `event-detector` only when one is found.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("anticipate::Event")
)]
pub struct EventSample {
    /// Common header; `tick` is the tick of the detection.
    pub header: Header,
    /// b at the detection.
    pub b: f64,
    /// V at the detection.
    pub v: f64,
    /// 1 for the first event of the run, 2 for the second, ...
    pub count: u64,
}

/// The token of the baseline ring (`anticipate latency --baseline`): a
/// header and nothing else, passed from process to process.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("anticipate::RingToken")
)]
pub struct RingToken {
    /// Common header; `origin_ns` is when the driver sent the token.
    pub header: Header,
}

has_header!(
    RingToken,
    DriveSample,
    TruthSample,
    PerceptSample,
    AdaptiveSample,
    ControlSample,
    DetectionSample,
    EventSample
);

/// Whether every float of a sample's payload is finite.
pub fn all_finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite())
}

/// A sample's `[f64; 4]` as a model state.
pub fn state(v: [f64; 4]) -> State {
    State::from(v)
}

/// A model state as a sample's `[f64; 4]`.
pub fn array4(s: &State) -> [f64; 4] {
    [s[0], s[1], s[2], s[3]]
}

/// A sample's `[u0, u1]` as the model's control `[u0, u1, 0, 0]`.
pub fn control(u: [f64; 2]) -> Control {
    Control::new(u[0], u[1], 0.0, 0.0)
}

impl Header {
    /// The header of a sample of `tick` (`seq` and `published_ns` are set
    /// when it is sent).
    pub fn new(tick: u64, origin_ns: u64, received_ns: u64, flags: u32) -> Self {
        Self {
            tick,
            origin_ns,
            received_ns,
            flags,
            ..Self::default()
        }
    }

    /// The header of a sample that originates now (the world's x(k)):
    /// `origin_ns` is the current time.
    pub fn originating(tick: u64, received_ns: u64, flags: u32) -> Self {
        Self::new(tick, crate::clock::now_ns(), received_ns, flags)
    }
}

impl DriveSample {
    /// x(k) of the world, reached with the control it applied last.
    pub fn new(header: Header, w: &ScheduledWorld) -> Self {
        Self {
            header,
            x: array4(&w.world.x()),
            u_applied: [w.applied[0], w.applied[1]],
        }
    }
}

impl TruthSample {
    /// The ground truth of `world` now.
    pub fn new(header: Header, world: &World) -> Self {
        Self {
            header,
            theta: [world.theta()[0], world.theta()[1]],
            ball: array4(&world.ball()),
            camera: array4(&world.camera()),
            segment: u32::try_from(world.segment()).unwrap_or(u32::MAX),
            reserved: 0,
        }
    }
}

impl ControlSample {
    /// y(k) and u(k).
    pub fn new(header: Header, y: &State, u: &Control) -> Self {
        Self {
            header,
            y: array4(y),
            u: [u[0], u[1]],
        }
    }
}

impl DetectionSample {
    /// b(k) and whether tick k is an event boundary.
    pub fn new(header: Header, d: &DetectorOutput) -> Self {
        Self {
            header,
            b: d.b,
            event: u32::from(d.event),
            reserved: 0,
        }
    }

    /// The sample of a tick whose V was rejected: b = 0, no event, flagged
    /// `FLAG_INPUT_REJECTED` (a held V is not a new observation of the error).
    pub fn rejected(header: Header) -> Self {
        Self {
            header: Header {
                flags: FLAG_INPUT_REJECTED,
                ..header
            },
            ..Self::default()
        }
    }
}

impl EventSample {
    /// The `count`-th event boundary, found at V = `v`.
    pub fn new(header: Header, d: &DetectorOutput, v: f64, count: u64) -> Self {
        Self {
            header,
            b: d.b,
            v,
            count,
        }
    }
}

impl PerceptSample {
    /// The percept of tick `header.tick`.
    pub fn new(header: Header, p: &Percept) -> Self {
        Self {
            header,
            x_tau: array4(&p.x_tau),
            u_tau: [p.u_tau[0], p.u_tau[1]],
        }
    }

    /// The header flags of a percept of this quality: `FLAG_INPUT_REJECTED`,
    /// `FLAG_NOT_MEASURED`, `FLAG_INPUT_MISSING`.
    pub fn flags_of(q: anticipate_model::perception::Quality) -> u32 {
        let rejected = if q.rejected { FLAG_INPUT_REJECTED } else { 0 };
        let missing = if q.missing { FLAG_INPUT_MISSING } else { 0 };
        rejected | missing | if q.measured { 0 } else { FLAG_NOT_MEASURED }
    }

    /// The model's percept, if every number is finite.
    pub fn percept(&self) -> Option<Percept> {
        (all_finite(&self.x_tau) && all_finite(&self.u_tau)).then(|| Percept {
            x_tau: state(self.x_tau),
            u_tau: control(self.u_tau),
        })
    }
}

impl AdaptiveSample {
    /// The adaptive response's output of tick `header.tick`.
    pub fn new(header: Header, a: &AdaptiveOutput) -> Self {
        Self {
            header,
            ystar: array4(&a.ystar),
            alpha: [a.alpha[0], a.alpha[1]],
            v: a.v,
        }
    }

    /// The model's output, if every number is finite.
    pub fn output(&self) -> Option<AdaptiveOutput> {
        (all_finite(&self.ystar) && all_finite(&self.alpha) && self.v.is_finite()).then(|| {
            AdaptiveOutput {
                ystar: state(self.ystar),
                alpha: Params::from(self.alpha),
                v: self.v,
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::size_of;

    #[test]
    fn sample_sizes_are_the_documented_ones_in_docs_topics_md() {
        assert_eq!(size_of::<Header>(), 48);
        assert_eq!(size_of::<DriveSample>(), 96);
        assert_eq!(size_of::<TruthSample>(), 136);
        assert_eq!(size_of::<PerceptSample>(), 96);
        assert_eq!(size_of::<AdaptiveSample>(), 104);
        assert_eq!(size_of::<ControlSample>(), 96);
        assert_eq!(size_of::<DetectionSample>(), 64);
        assert_eq!(size_of::<EventSample>(), 72);
        assert_eq!(size_of::<FrameHeader>(), 80);
    }

    #[test]
    fn a_percept_whose_sources_never_came_is_flagged_missing_as_well_as_rejected() {
        use anticipate_model::perception::Quality;
        let missing = PerceptSample::flags_of(Quality::MISSING);
        assert_eq!(missing, FLAG_INPUT_REJECTED | FLAG_INPUT_MISSING);
        let lost = Quality {
            rejected: false,
            measured: false,
            missing: false,
        };
        assert_eq!(PerceptSample::flags_of(lost), FLAG_NOT_MEASURED);
        // Every flag its own bit.
        let all = [
            FLAG_INPUT_REJECTED,
            FLAG_DEADLINE_MISSED,
            FLAG_LAST_TICK,
            FLAG_BALL_NOT_FOUND,
            FLAG_NOT_MEASURED,
            FLAG_INPUT_MISSING,
        ];
        assert_eq!(all.iter().fold(0, |a, f| a | f).count_ones(), 6);
    }
}
