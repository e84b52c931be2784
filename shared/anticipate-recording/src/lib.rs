//! Recordings, a capability of their own: `anticipate record` (topics of a
//! running pipeline into MCAP), `anticipate replay` (a recording published
//! into a namespace) and the reading of a finished run back (an output
//! folder or a recording) for `plot` and `score`. Every build reads every
//! chunk compression the project or a common MCAP writer uses (chunks.rs);
//! nothing a recording declares is believed (mcap_read.rs).

pub mod bag;
pub mod chunks;
pub mod mcap_read;
pub mod record;
pub mod replay;
pub mod rundata;

pub use anticipate_contract::failure::Failure;
pub(crate) use anticipate_contract::failure::fail1;
