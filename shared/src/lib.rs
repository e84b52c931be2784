//! anticipate's library: the report's model as pure structs (`model`), the
//! scenario schema (`scenario`), the in-process reference run (`reference`)
//! and the output files (`output`). Only `ipc` may talk to iceoryx2.

pub mod clock;
pub mod collect;
pub mod ipc;
pub mod model;
pub mod output;
pub mod reference;
pub mod samples;
pub mod scenario;
pub mod score;
pub mod stage;
pub mod topics;

pub use scenario::{Scenario, ScenarioError};
