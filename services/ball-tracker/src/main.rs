//! The `ball-tracker` service binary: see the library.

use std::process::ExitCode;

/// Runs the stage with the service command line.
fn main() -> ExitCode {
    anticipate_ipc::stage::main::<ball_tracker::Tracking>()
}
