//! `anticipating-response`: The anticipating response and the camera controller: publishes y(k) and the control u(k).

fn main() -> std::process::ExitCode {
    anticipate_ipc::stage::main(
        "anticipating-response",
        "The anticipating response and the camera controller: publishes y(k) and the control u(k).",
        anticipating_response::run,
    )
}
