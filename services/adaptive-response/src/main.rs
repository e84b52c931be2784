//! The `adaptive-response` service binary: see the library.

use std::process::ExitCode;

/// Runs the stage with the service command line.
fn main() -> ExitCode {
    anticipate_ipc::stage::main::<adaptive_response::Adaptive>()
}
