//! `delayed-perception`: The perception delay: publishes x_tau(k) = x(k - d) and u_tau(k) = u(k - d).

fn main() -> std::process::ExitCode {
    anticipate_ipc::stage::main(
        "delayed-perception",
        "The perception delay: publishes x_tau(k) = x(k - d) and u_tau(k) = u(k - d).",
        delayed_perception::run,
    )
}
