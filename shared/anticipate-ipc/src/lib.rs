//! The pipeline's transport: the samples and their topics, the graph of who
//! reads what, the iceoryx2 adapter (`ipc`, the only module that names
//! iceoryx2), the stage runner and the launcher's collector. The model it
//! carries lives in `anticipate-model`.

pub mod clock;
pub mod collect;
pub mod collector;
pub mod failure;
pub mod graph;
pub mod headers;
#[cfg(feature = "foxglove")]
pub mod images;
pub mod ipc;
pub mod realtime;
pub mod samples;
pub mod stage;
pub mod tool;
pub mod topics;
pub mod trust;
