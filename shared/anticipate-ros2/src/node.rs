//! A ROS 2 node of ours over DDS (ros2-client on RustDDS), its topics and
//! their QoS: what `anticipate ros2` (out.rs) and a live camera source
//! (camera.rs) both make.

use super::msgs::{Kind, Qos};
use anyhow::{Context as _, anyhow};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, QosProfile,
    dds::rustdds::Topic,
    qos::{History, WhenFull},
};
use std::time::Duration;

/// The QoS profile of `q` (docs/ros2.md, "QoS").
pub(crate) fn qos(q: Qos) -> QosProfile {
    match q {
        Qos::SensorData => QosProfile::subscription_default()
            .reliability_best_effort()
            .history(History::KeepLast { depth: 5 }),
        Qos::Reliable => QosProfile::subscription_default()
            .reliability_reliable(WhenFull::Wait(Duration::from_millis(100)))
            .history(History::KeepLast { depth: 100 }),
    }
}

/// Node `name` (in `/`) on ROS 2 domain `domain`, with a thread that
/// spins it (keeps its view of the graph: who matched whom).
pub(crate) fn open(domain: u16, name: &str) -> anyhow::Result<Node> {
    let ctx = Context::with_options(ContextOptions::new().domain_id(domain))
        .map_err(|e| anyhow!("cannot start DDS (domain {domain}): {e:?}"))?;
    let node_name = NodeName::new("/", name).map_err(|e| anyhow!("{name}: {e:?}"))?;
    let mut node = ctx
        .new_node(node_name, NodeOptions::new().enable_rosout(false))
        .map_err(|e| anyhow!("cannot make the ROS 2 node {name}: {e:?}"))?;
    let spinner = node
        .spinner()
        .map_err(|e| anyhow!("cannot spin the ROS 2 node: {e:?}"))?;
    std::thread::Builder::new()
        .name("ros2-spin".into())
        .spawn(move || futures::executor::block_on(spinner.spin()))
        .context("cannot start the ROS 2 node's thread")?;
    Ok(node)
}

/// The ROS 2 topic `full` (a fully qualified name) of messages `kind`.
pub(crate) fn topic(node: &mut Node, full: &str, kind: Kind, q: Qos) -> anyhow::Result<Topic> {
    let (dir, base) = full.rsplit_once('/').unwrap_or(("", full));
    let dir = if dir.is_empty() { "/" } else { dir };
    let name = Name::new(dir, base).map_err(|e| anyhow!("{full}: {e:?}"))?;
    let (package, type_name) = kind.type_name();
    node.create_topic(&name, MessageTypeName::new(package, type_name), &qos(q))
        .map_err(|e| anyhow!("cannot make the ROS 2 topic {full}: {e:?}"))
}
