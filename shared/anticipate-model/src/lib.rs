//! The report's model as plain structs, each with a `step`: world, perception
//! delay, adaptive response, anticipating response, controller and event
//! detectors; the scenario schema, the in-process reference loop, scoring and
//! the output files. Pure arithmetic in the model: no clock, no I/O, no IPC,
//! no allocation per tick. Must not depend on iceoryx2, clap, signal-hook,
//! plotters or mcap.
//!
//! # The report's equations in the code
//!
//! Every module cites the report's equations by their printed numbers
//! (arXiv 1006.5829). The index of all of them, with the LaTeX labels of the
//! report's source and the module of each, and the choices the report
//! leaves open (the sign of eq. 14 among them), are in the repository's
//! `docs/report.md`.

pub mod adaptive;
pub mod anticipating;
pub mod build_info;
pub mod camera;
pub mod controller;
pub mod detect;
pub mod drive;
pub mod perception;
pub mod ring;
pub mod world;

pub mod output;
pub mod reference;
pub mod scenario;
pub mod score;

pub use adaptive::{AdaptiveOutput, AdaptiveResponse};
pub use anticipating::AnticipatingResponse;
pub use controller::{CameraControl, PdController};
pub use detect::{Detector, DetectorOutput, DetectorParams, Method};
pub use drive::{DriveModel, Ramp};
pub use perception::{CheckedPerception, DelayedPerception, Percept};
pub use scenario::{Scenario, ScenarioError};
pub use world::{Applied, ControlSchedule, ScheduledWorld, Segment, SegmentEnd, World};

/// A state of the drive or of a response, `[vel1, vel2, pos1, pos2]` (m/s, m/s,
/// m, m), velocities first as in the report.
pub type State = nalgebra::Vector4<f64>;

/// The parameter vector theta (of the drive) or alpha (learnt), in m/s^2.
pub type Params = nalgebra::Vector2<f64>;

/// The control input u of eq. (10), `[-cddot1, -cddot2, 0, 0]` in m/s^2: the
/// image-plane acceleration that the camera's own acceleration causes.
pub type Control = nalgebra::Vector4<f64>;
