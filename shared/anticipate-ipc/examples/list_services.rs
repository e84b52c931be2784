//! Prints the live services and nodes of a namespace (a debugging aid).
fn main() {
    let ns = anticipate_contract::topics::Namespace::new(
        &std::env::args()
            .nth(1)
            .unwrap_or_else(|| "anticipate".into()),
    )
    .unwrap_or_default();
    println!("services: {:?}", anticipate_ipc::ipc::live_services(&ns));
    println!("nodes: {:?}", anticipate_ipc::ipc::live_nodes(&ns));
}
