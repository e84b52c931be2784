//! `adaptive-response`: The adaptive response: learns alpha online (Chen and Lu) and publishes y*(k), alpha(k) and V(k).

fn main() -> std::process::ExitCode {
    anticipate_ipc::stage::main(
        "adaptive-response",
        "The adaptive response: learns alpha online (Chen and Lu) and publishes y*(k), alpha(k) and V(k).",
        adaptive_response::run,
    )
}
