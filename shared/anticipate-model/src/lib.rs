//! The report's model as plain structs, each with a `step`: world, perception
//! delay, adaptive response, anticipating response, controller and event
//! detectors; the scenario schema, the in-process reference loop, scoring and
//! the output files. Pure arithmetic in the model: no clock, no I/O, no IPC,
//! no allocation per tick. Must not depend on iceoryx2, clap, signal-hook,
//! plotters or mcap.
//!
//! # The report's equations in the code
//!
//! Numbered as the report prints them (arXiv 1006.5829); `NOTES.md` of the
//! reference material maps them to the LaTeX labels of the .tex.
//!
//! | eq. | what | where |
//! |---|---|---|
//! | (3), (10) | a drive linear in its parameters, with control input u | [`DriveModel`], [`Control`] |
//! | (7) | Chen and Lu's adaptation rule, alpha dot = -gamma F^T e | [`AdaptiveResponse::step`] |
//! | (8) | Chen's controller U, f(y*) + U = f(x_tau) - e | [`AdaptiveResponse::step`] |
//! | (9) | V = 1/2 e^T e | [`AdaptiveResponse::step`] |
//! | (11) | the delayed drive x_tau(k) = x(k - d) | [`DelayedPerception::percept`] |
//! | (13) | the adaptive response y* | [`AdaptiveResponse::step`] |
//! | (14) | the anticipating response y (sign as NOTES.md fixes it) | [`AnticipatingResponse::step`] |
//! | (15) | delayed drive and anticipating response together | [`CameraControl::step`], [`reference::ReferenceLoop::step`] |
//! | (16) | the detector's statistic b_V | [`detect::EventDetector::step`] |
//! | (17) | the ball on a plane | [`World::step`] |
//! | (18) | the image-plane drive x = v - c | [`World::step`], [`World::x`] |
//! | (19) | f, F, theta and u of the experiment | [`Ramp`], [`Ramp::theta`] |
//! | (21) | the camera's PD law | [`PdController::control`] |
//! | (22) | the closed-loop image dynamics it gives | the `controller` module and its tests |

pub mod adaptive;
pub mod anticipating;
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
