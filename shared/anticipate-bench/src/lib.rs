//! The measurement runs: `latency` (per hop, end to end, jitter, CPU and
//! memory of a real-time pipeline) and `ring`, the bare iceoryx2 ring that is
//! the transport's floor (its nodes are `anticipate ring-node`, hidden), and
//! `frames-bench`, one hop against the payload's size (camera frames).

pub mod frames;
pub mod latency;
pub mod ring;
