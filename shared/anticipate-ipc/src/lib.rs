//! The pipeline's transport: the iceoryx2 adapter (`ipc`, the only module
//! that names iceoryx2), the stage runner, the launcher's collector and the
//! headers other languages build against. What it carries (the samples,
//! their topics, the graph) is `anticipate-contract`, the model
//! `anticipate-model`.

pub mod collect;
pub mod collector;
pub mod headers;
#[cfg(feature = "foxglove")]
pub mod images;
pub mod ipc;
pub mod realtime;
pub mod stage;
pub mod tool;

// The contract's modules under their old paths inside this crate (its own
// code says `crate::samples`); other crates name `anticipate_contract`.
use anticipate_contract::{clock, failure, graph, samples, topics, trust};
