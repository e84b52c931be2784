//! The pipeline's contract, with no transport: every sample that crosses a
//! process boundary (`samples`), the topic each travels on (`topics`), the
//! graph of who writes and reads which (`graph`), what a reader believes of
//! a sample it is given (`trust`), the clock the samples' times are read
//! from (`clock`) and the exit codes of every binary (`failure`).
//!
//! The modules depend on each other in one direction only: `samples` on
//! `clock`, `topics` on `samples`, `graph` on `topics`, `failure` on
//! `topics`; `trust` on none. The iceoryx2 adapter (`anticipate-ipc`) turns
//! on the `iceoryx2` feature, which makes the samples its payloads; nothing
//! else here knows a transport.

pub mod clock;
pub mod failure;
pub mod graph;
pub mod samples;
pub mod topics;
pub mod trust;
