//! The `camera-source` service binary: see the library.

use std::process::ExitCode;

/// Runs the stage with the service command line.
fn main() -> ExitCode {
    anticipate_ipc::stage::main::<camera_source::Source>()
}
