//! `world-simulator`: The drive: integrates ball and camera on the scenario clock, publishes x(k) and the ground truth, applies u(k).

fn main() -> std::process::ExitCode {
    anticipate_ipc::stage::main(
        "world-simulator",
        "The drive: integrates ball and camera on the scenario clock, publishes x(k) and the ground truth, applies u(k).",
        world_simulator::run,
    )
}
