//! `event-detector`: The event detector: publishes b(k) every tick and an event at each boundary.

fn main() -> std::process::ExitCode {
    anticipate_ipc::stage::main(
        "event-detector",
        "The event detector: publishes b(k) every tick and an event at each boundary.",
        event_detector::run,
    )
}
