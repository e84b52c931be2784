//! The pipeline's topics: one name and one sample type each, under a
//! namespace prefix (`<namespace>/<topic>`, default namespace `anticipate`).
//! The user-facing description of each is docs/topics.md.

use crate::samples::{
    AdaptiveSample, ControlSample, DetectionSample, DriveSample, EventSample, MeasuredSample,
    PerceptSample, TruthSample,
};
use anticipate_model::output::TraceRow;
use anticipate_model::{Params, State};
use std::fmt;

/// What a reader checks of a sample type beyond its tick (`Topic`'s
/// supertrait: every topic's sample type implements it, usually empty).
pub trait Checks {
    /// Whether the topic has a sample at every tick (all but `events`):
    /// its readers then hold its ticks to their buffer's worth of jump
    /// (`trust::TickGate`).
    const EVERY_TICK: bool = true;
    /// Whether the numbers a stage reading this topic checks are finite
    /// (a stage holds its output on a non-finite input): what the bridge
    /// checks before a sample enters a domain in real time.
    fn values_finite(&self) -> bool {
        true
    }
}

/// What a topic's sample gives the row of its tick in trace.csv
/// (`Topic`'s supertrait, beside `Checks`): the launcher's collector, `score`
/// and `plot` assemble rows through it, whatever the topics are. A row waits
/// for every topic of the run's pipeline with a sample at every tick
/// (`Checks::EVERY_TICK`); one that fills no column (`measured`) is awaited
/// all the same.
pub trait InTrace {
    /// Writes this sample's columns into `row` (the row of its tick).
    fn fill(&self, _row: &mut TraceRow) {}
    /// What the tracker found at this tick, for the camera's counts: the
    /// state it measured and whether it found the ball (`measured` only).
    fn tracked(&self) -> Option<(State, bool)> {
        None
    }
}

/// A sample type bound to the topic it travels on (the pipeline's topics:
/// implemented by `registry!` below, nowhere else).
pub trait Topic:
    Copy
    + Default
    + fmt::Debug
    + serde::Serialize
    + serde::de::DeserializeOwned
    + schemars::JsonSchema
    + crate::samples::HasHeader
    + crate::samples::ZeroCopy
    + bytemuck::Pod
    + Checks
    + InTrace
    + 'static
{
    /// The topic's name inside a namespace.
    const NAME: &'static str;
    /// Its place in the registry (`ALL[INDEX] == NAME`): per-topic tables
    /// are arrays indexed by it.
    const INDEX: usize = index(Self::NAME);
}

/// The place of `name` in `ALL` (`ALL.len()` for a name that is none).
pub const fn index(name: &str) -> usize {
    let mut i = 0;
    while i < ALL.len() && !same(ALL[i], name) {
        i += 1;
    }
    i
}

/// Whether two names are the same (in a `const` context).
pub const fn same(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// Called by `visit` once per topic, in the registry's order.
pub trait Visit {
    /// One topic: its sample type `T` and the name of that type in Rust
    /// (`"DriveSample"`).
    fn topic<T: Topic>(&mut self, rust_name: &'static str);
}

/// The one list of the pipeline's topics, each `CONST = "name" => Type`,
/// in the order the graph writes them. From it come the `Topic` impls, the
/// name constants the graph is written with, `ALL`, `visit` and the
/// `with_topic!` dispatch from a name to its type. Adding a topic is one
/// line here and its sample type in `samples.rs` (with `impl Checks`).
macro_rules! registry {
    ($d:tt $( $(#[$doc:meta])* $konst:ident = $name:literal => $T:ident ),* $(,)?) => {
        $(
            $(#[$doc])*
            pub const $konst: &str = $name;
            impl Topic for $T {
                const NAME: &'static str = $name;
            }
        )*

        /// Every topic's name, in the registry's order (which is the
        /// order the graph's rows write them: checked at compile time).
        pub const ALL: [&str; [$($name),*].len()] = [$($name),*];

        /// Calls `v.topic::<T>(..)` for every topic, in `ALL`'s order.
        pub fn visit(v: &mut impl Visit) {
            $( v.topic::<$T>(stringify!($T)); )*
        }

        /// `with_topic!(name, T => body, other => fallback)`: `body` with
        /// the type alias `T` bound to the sample type of the topic
        /// `name` (a `&str`), or `fallback` with `other` bound to a name
        /// that is no topic. Without the fallback, an unknown name gives
        /// `Err(UnknownTopic(name).into())` (a `failure::Failure` of bad
        /// input, or any error type that takes one).
        #[macro_export]
        macro_rules! with_topic {
            ($d n:expr, $d U:ident => $d body:expr, $d other:ident => $d fallback:expr) => {
                match $d n {
                    $( $name => {
                        type $d U = $crate::samples::$T;
                        $d body
                    } )*
                    $d other => $d fallback,
                }
            };
            ($d n:expr, $d U:ident => $d body:expr) => {
                match $d n {
                    $( $name => {
                        type $d U = $crate::samples::$T;
                        $d body
                    } )*
                    other => Err($crate::topics::UnknownTopic(other.to_owned()).into()),
                }
            };
        }
    };
}

registry! {$
    /// `drive`: x(k) from `world-simulator`.
    DRIVE = "drive" => DriveSample,
    /// `truth`: ground truth from `world-simulator`.
    TRUTH = "truth" => TruthSample,
    /// `measured`: x(k) as `ball-tracker` found it in the frame (camera only).
    MEASURED = "measured" => MeasuredSample,
    /// `percept`: x_tau(k), u_tau(k) from `delayed-perception`.
    PERCEPT = "percept" => PerceptSample,
    /// `adaptive`: y*(k), alpha(k), V(k) from `adaptive-response`.
    ADAPTIVE = "adaptive" => AdaptiveSample,
    /// `control`: y(k), u(k) from `anticipating-response`.
    CONTROL = "control" => ControlSample,
    /// `detection`: b(k) from `event-detector`.
    DETECTION = "detection" => DetectionSample,
    /// `events`: event boundaries from `event-detector`.
    EVENTS = "events" => EventSample,
}

/// `frame`: what the camera saw, from `world-simulator` when the scenario
/// has a `[camera]`. The one topic whose sample has no fixed size: a slice
/// of bytes (the pixels) with `samples::FrameHeader` as its iceoryx2 user
/// header, read and written through `ipc::FrameInbox` / `ipc::FrameOutbox`,
/// never as a `Topic`.
pub const FRAME: &str = "frame";

/// A name that is no topic: bad input (`failure::Failure` takes it with
/// exit code 2); it says which topics there are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnknownTopic(pub String);

impl fmt::Display for UnknownTopic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "unknown topic {:?}; the topics are {} and {FRAME}",
            self.0,
            ALL.join(", ")
        )
    }
}

impl std::error::Error for UnknownTopic {}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl Checks for DriveSample {
    fn values_finite(&self) -> bool {
        finite(&self.x) && finite(&self.u_applied)
    }
}
impl Checks for TruthSample {}
impl Checks for MeasuredSample {
    fn values_finite(&self) -> bool {
        finite(&self.x) && finite(&self.u_applied)
    }
}
impl Checks for PerceptSample {
    fn values_finite(&self) -> bool {
        finite(&self.x_tau) && finite(&self.u_tau)
    }
}
impl Checks for AdaptiveSample {
    fn values_finite(&self) -> bool {
        finite(&self.ystar) && finite(&self.alpha) && self.v.is_finite()
    }
}
impl Checks for ControlSample {
    fn values_finite(&self) -> bool {
        finite(&self.y) && finite(&self.u)
    }
}
impl Checks for DetectionSample {}
impl Checks for EventSample {
    const EVERY_TICK: bool = false;
}

impl InTrace for DriveSample {
    fn fill(&self, row: &mut TraceRow) {
        row.x = State::from(self.x);
    }
}
impl InTrace for TruthSample {
    fn fill(&self, row: &mut TraceRow) {
        row.theta = Params::from(self.theta);
        row.segment = self.segment as usize;
    }
}
impl InTrace for MeasuredSample {
    fn tracked(&self) -> Option<(State, bool)> {
        let found = self.header.flags & crate::samples::FLAG_BALL_NOT_FOUND == 0;
        Some((State::from(self.x), found))
    }
}
impl InTrace for PerceptSample {
    fn fill(&self, row: &mut TraceRow) {
        row.x_tau = State::from(self.x_tau);
    }
}
impl InTrace for AdaptiveSample {
    fn fill(&self, row: &mut TraceRow) {
        row.ystar = State::from(self.ystar);
        row.alpha = Params::from(self.alpha);
        row.v = self.v;
    }
}
impl InTrace for ControlSample {
    fn fill(&self, row: &mut TraceRow) {
        row.y = State::from(self.y);
        row.u = self.u;
    }
}
impl InTrace for DetectionSample {
    fn fill(&self, row: &mut TraceRow) {
        row.b = self.b;
        row.event = self.event != 0;
    }
}
impl InTrace for EventSample {}

/// `ring/<i>`: the baseline ring's hops (not a topic of the pipeline).
impl Topic for crate::samples::RingToken {
    const NAME: &'static str = "ring/0";
}
impl Checks for crate::samples::RingToken {}
impl InTrace for crate::samples::RingToken {}

/// The default namespace.
pub const DEFAULT_NAMESPACE: &str = "anticipate";

/// A validated namespace: 1 to 32 characters of `[A-Za-z0-9_-]`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Namespace(String);

/// Why a namespace was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NamespaceError(pub String);

impl fmt::Display for NamespaceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "namespace {:?} must be 1 to 32 characters of A-Z, a-z, 0-9, '_' or '-'",
            self.0
        )
    }
}

impl std::error::Error for NamespaceError {}

impl Namespace {
    /// Checks a namespace name.
    pub fn new(name: &str) -> Result<Self, NamespaceError> {
        let ok = !name.is_empty()
            && name.len() <= 32
            && name
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if ok {
            Ok(Self(name.to_owned()))
        } else {
            Err(NamespaceError(name.to_owned()))
        }
    }

    /// The namespace's name.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The iceoryx2 service name of a topic: `<namespace>/<topic>`.
    pub fn service(&self, topic: &str) -> String {
        format!("{}/{topic}", self.0)
    }

    /// The iceoryx2 node name of a process: `<namespace>/<process>`.
    pub fn node(&self, process: &str) -> String {
        format!("{}/{process}", self.0)
    }
}

impl Default for Namespace {
    fn default() -> Self {
        Self(DEFAULT_NAMESPACE.to_owned())
    }
}

impl fmt::Display for Namespace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::str::FromStr for Namespace {
    type Err = NamespaceError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::new(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_topic_is_the_name_of_its_sample_type_and_dispatches_to_it() {
        struct Names(Vec<(&'static str, &'static str)>);
        impl Visit for Names {
            fn topic<T: Topic>(&mut self, rust_name: &'static str) {
                assert_eq!(ALL[T::INDEX], T::NAME);
                self.0.push((T::NAME, rust_name));
            }
        }
        let mut names = Names(Vec::new());
        visit(&mut names);
        assert_eq!(names.0.iter().map(|n| n.0).collect::<Vec<_>>(), ALL);
        assert_eq!(names.0[0], ("drive", "DriveSample"));
        assert_eq!(index("nope"), ALL.len());
        for (name, rust) in names.0 {
            let got: Option<&str> =
                with_topic!(name, T => Some(std::any::type_name::<T>()), _x => None);
            assert!(got.is_some_and(|g| g.ends_with(rust)), "{name}: {got:?}");
        }
        let none = with_topic!("nope", T => Some(std::mem::size_of::<T>()), _x => None);
        assert_eq!(none, None);
        assert_eq!(EventSample::NAME, EVENTS);
        const { assert!(!EventSample::EVERY_TICK && DriveSample::EVERY_TICK) };
    }

    #[test]
    fn namespaces_are_checked_and_prefix_every_name() {
        assert!(Namespace::new("").is_err());
        assert!(Namespace::new("a/b").is_err());
        assert!(Namespace::new(&"x".repeat(33)).is_err());
        let ns = Namespace::new("test-1_a").map_err(|e| e.to_string());
        assert_eq!(
            ns.map(|n| n.service("drive")),
            Ok("test-1_a/drive".to_owned())
        );
    }
}
