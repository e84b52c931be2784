//! The supervisor of a pipeline on this host: `launch` spawns the five
//! services (or leaves some to the user, `--external`, or to another host,
//! `--remote`), waits until every topic is connected, fires the start event,
//! collects each tick's row into the run's output files, restarts a crashed
//! service from its checkpoint (`--restart`) and on any end stops the rest
//! and cleans up; `serve` runs some services here for a launcher on another
//! host. The services themselves are the `services/*` binaries.

pub mod launch;
pub mod serve;
