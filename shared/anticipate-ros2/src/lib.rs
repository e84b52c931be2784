//! `anticipate ros2`: a running pipeline's topics on ROS 2, as stock
//! messages (`sensor_msgs`, `geometry_msgs`; the mapping is msgs.rs and
//! docs/ros2.md). A tool like `view` and `record`: it attaches to a run on
//! this host (or, with `--connect`, to another host's launcher), reads every
//! topic lossily (with `--lossless`, in lock-step, every sample) and
//! publishes each sample as it comes under `--prefix` over DDS, which rclpy,
//! rviz, Foxglove's ROS 2 bridge and `ros2 bag record` read.
//!
//! DDS (ros2-client on RustDDS, pure Rust) is behind the feature `dds`:
//! without it the options parse and the command fails naming how to build
//! it. DDS discovers its peers by multicast: docs/ros2.md says how to keep
//! it inside a network namespace.

#[cfg(feature = "dds")]
pub mod camera;
pub mod live;
pub mod msgs;
#[cfg(feature = "dds")]
mod node;
#[cfg(feature = "dds")]
mod out;

use anticipate_contract::failure::Failure;
use anticipate_contract::topics::{DEFAULT_NAMESPACE, Namespace};

/// `anticipate ros2`.
#[derive(Debug, clap::Args)]
pub struct Ros2Args {
    /// Namespace of the pipeline to publish.
    #[arg(long, value_name = "NS", default_value = DEFAULT_NAMESPACE)]
    pub namespace: Namespace,
    /// A pipeline on another host.
    #[command(flatten)]
    pub remote: anticipate_bridge::ConnectArgs,
    /// The ROS 2 namespace of our topics (`<prefix>/drive`, `<prefix>/events`, ...).
    #[arg(long, value_name = "NAME", default_value = "/anticipate")]
    pub prefix: String,
    /// The ROS 2 domain (DDS domain id), as ROS_DOMAIN_ID.
    #[arg(long, value_name = "ID", env = "ROS_DOMAIN_ID", default_value_t = 0)]
    pub ros_domain_id: u16,
    /// Seconds to wait for the pipeline to appear (and, with
    /// --wait-for-subscribers, for the subscribers).
    #[arg(long, value_name = "S", default_value_t = 30.0)]
    pub wait_s: f64,
    /// Before attaching to the run, wait until this many ROS 2
    /// subscriptions (summed over our topics) have matched, e.g. for a
    /// lock-step run that should reach a listener from its first tick.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub wait_for_subscribers: usize,
    /// Read every sample (a lock-step run waits for this tool; start the
    /// launcher with --wait-for-tools 1). DDS still delivers the states and
    /// frames best effort.
    #[arg(long)]
    pub lossless: bool,
}

/// `anticipate ros2`.
pub fn run(args: &Ros2Args) -> Result<(), Failure> {
    check(args)?;
    #[cfg(feature = "dds")]
    return out::run(args);
    #[cfg(not(feature = "dds"))]
    Err(Failure::usage(anyhow::anyhow!(
        "this build of anticipate has no ROS 2 (`anticipate ros2`, DDS): deploy/launch.sh --ros2 builds it (and starts it beside the run), deploy/install.sh builds everything, or cargo build --release -p anticipate"
    )))
}

/// A ROS 2 domain (`--ros-domain-id`, ROS_DOMAIN_ID) as DDS takes it: a
/// number from 0 to 232; else what is wrong with `s`.
pub fn domain_id(s: &str) -> Result<u16, String> {
    s.trim()
        .parse::<u16>()
        .ok()
        .filter(|d| *d <= 232)
        .ok_or_else(|| format!("{s:?} is not a DDS domain of ROS 2 (0 to 232)"))
}

/// The options a build without DDS refuses as well.
fn check(args: &Ros2Args) -> Result<(), Failure> {
    let p = &args.prefix;
    // A trailing / is taken (`/robot1/`): our topics go under it.
    if !anticipate_model::scenario::is_ros_name(p.strip_suffix('/').unwrap_or(p)) {
        return Err(Failure::usage(anyhow::anyhow!(
            "--prefix {p:?} {}",
            anticipate_model::scenario::ROS_NAME_RULE
        )));
    }
    domain_id(&args.ros_domain_id.to_string())
        .map_err(|e| Failure::usage(anyhow::anyhow!("--ros-domain-id {e}")))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        a: Ros2Args,
    }

    fn args(extra: &[&str]) -> Ros2Args {
        let mut v = vec!["ros2"];
        v.extend_from_slice(extra);
        Cli::parse_from(v).a
    }

    #[test]
    fn a_prefix_that_is_no_ros_namespace_is_refused_naming_it() {
        for bad in ["anticipate", "/a//b", "/a-b", "/1a", "/a b"] {
            let Err(e) = check(&args(&["--prefix", bad])) else {
                panic!("{bad} taken")
            };
            assert_eq!(e.code, 2);
            assert!(
                e.error.to_string().contains(&format!("{bad:?}")),
                "{bad}: {}",
                e.error
            );
        }
        for good in ["/anticipate", "/robot1/anticipate", "/a_b/"] {
            assert!(check(&args(&["--prefix", good])).is_ok(), "{good}");
        }
    }

    #[test]
    fn a_domain_is_a_number_from_0_to_232() {
        assert_eq!(domain_id("0"), Ok(0));
        assert_eq!(domain_id(" 232"), Ok(232));
        for bad in ["233", "-1", "x", "", "70000"] {
            let Err(e) = domain_id(bad) else {
                panic!("{bad:?} taken")
            };
            assert!(e.contains(&format!("{bad:?}")), "{e}");
        }
        let Err(e) = check(&args(&["--ros-domain-id", "233"])) else {
            panic!("233 taken")
        };
        assert_eq!(e.code, 2);
    }
}
