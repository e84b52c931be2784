//! The pipeline's topics: one name and one sample type each, under a
//! namespace prefix (`<namespace>/<topic>`, default namespace `anticipate`).
//! The user-facing description of each is docs/topics.md.

use crate::graph::GRAPH;
use crate::samples::{
    AdaptiveSample, ControlSample, DetectionSample, DriveSample, EventSample, MeasuredSample,
    PerceptSample, TruthSample,
};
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
    + bytemuck::Pod
    + Checks
    + 'static
{
    /// The topic's name inside a namespace.
    const NAME: &'static str;
}

/// Called by `visit` once per topic, in the registry's order.
pub trait Visit {
    /// One topic: its sample type `T` and the name of that type in Rust
    /// (`"DriveSample"`).
    fn topic<T: crate::ipc::Wire>(&mut self, rust_name: &'static str);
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
        /// `Err(failure::unknown_topic(name))`.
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
                    other => Err($crate::failure::unknown_topic(other).into()),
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

/// `ring/<i>`: the baseline ring's hops (not a topic of the pipeline).
impl Topic for crate::samples::RingToken {
    const NAME: &'static str = "ring/0";
}
impl Checks for crate::samples::RingToken {}

const fn same(a: &str, b: &str) -> bool {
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

// The graph writes exactly the registry's topics, in its order (and `frame`).
const _: () = {
    let mut n = 0;
    let mut i = 0;
    while i < GRAPH.len() {
        let mut j = 0;
        while j < GRAPH[i].writes.len() {
            // `frame` is no `Topic` (its samples have no fixed size).
            if !same(GRAPH[i].writes[j], FRAME) {
                assert!(
                    n < ALL.len() && same(GRAPH[i].writes[j], ALL[n]),
                    "the graph must write the registry's topics, in its order"
                );
                n += 1;
            }
            j += 1;
        }
        i += 1;
    }
    assert!(n == ALL.len(), "a topic of the registry that nobody writes");
};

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
            fn topic<T: crate::ipc::Wire>(&mut self, rust_name: &'static str) {
                self.0.push((T::NAME, rust_name));
            }
        }
        let mut names = Names(Vec::new());
        visit(&mut names);
        assert_eq!(names.0.iter().map(|n| n.0).collect::<Vec<_>>(), ALL);
        assert_eq!(names.0[0], ("drive", "DriveSample"));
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
