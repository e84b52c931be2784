//! The DDS side of `anticipate ros2`: one ROS 2 node (`anticipate_ros2`),
//! a publisher for each ROS 2 topic of the run's topics (msgs.rs), and the
//! loop that forwards every sample read from iceoryx2 as it arrives.

use super::Ros2Args;
use super::msgs::{self, Image, JointState, Kind, Msg, RosTopic, TimeBase, ToRos, Vector3Stamped};
use super::node;
use anticipate_contract::failure::{Failure, fail1};
use anticipate_contract::graph::Pipeline;
use anticipate_contract::samples::FLAG_LAST_TICK;
use anticipate_contract::topics::{self, FRAME, Topic};
use anticipate_ipc::ipc::{self, Exit, Flow, FrameInbox, Inbox, Ipc, TransferError};
use anticipate_ipc::tool;
use anyhow::anyhow;
use ros2_client::{Node, Publisher};
use std::time::{Duration, Instant};

/// A publisher of one of our ROS 2 topics.
enum Pub {
    Joint(Publisher<JointState>),
    Vector(Publisher<Vector3Stamped>),
    Image(Publisher<Image>),
}

/// The node and its publishers, with what they sent and failed to send.
struct Ros {
    node: Node,
    pubs: Vec<Pub>,
    sent: u64,
    failed: u64,
}

impl Ros {
    fn open(args: &Ros2Args) -> Result<Self, Failure> {
        Ok(Self {
            node: node::open(args.ros_domain_id, "anticipate_ros2").map_err(fail1)?,
            pubs: Vec::new(),
            sent: 0,
            failed: 0,
        })
    }

    /// A publisher of `t` under `prefix`; its index in `pubs`.
    fn add(&mut self, prefix: &str, t: &RosTopic) -> Result<usize, Failure> {
        let full = format!("{}/{}", prefix.trim_end_matches('/'), t.name);
        let topic = node::topic(&mut self.node, &full, t.kind, t.qos).map_err(fail1)?;
        let made = |e| fail1(anyhow!("cannot publish {full}: {e:?}"));
        let p = match t.kind {
            Kind::JointState => Pub::Joint(self.node.create_publisher(&topic, None).map_err(made)?),
            Kind::Vector3Stamped => {
                Pub::Vector(self.node.create_publisher(&topic, None).map_err(made)?)
            }
            Kind::Image => Pub::Image(self.node.create_publisher(&topic, None).map_err(made)?),
        };
        self.pubs.push(p);
        Ok(self.pubs.len() - 1)
    }

    /// Publishes `m` on publisher `i` (a message of another kind than the
    /// publisher's is a bug, counted as failed).
    fn send(&mut self, i: usize, m: Msg) {
        let ok = match (&self.pubs[i], m) {
            (Pub::Joint(p), Msg::Joint(m)) => p.publish(m).is_ok(),
            (Pub::Vector(p), Msg::Vector(m)) => p.publish(m).is_ok(),
            (Pub::Image(p), Msg::Image(m)) => p.publish(m).is_ok(),
            _ => false,
        };
        match ok {
            true => self.sent += 1,
            false => self.failed += 1,
        }
    }

    /// Subscriptions matched, summed over our publishers.
    fn subscriptions(&self) -> usize {
        self.pubs
            .iter()
            .map(|p| match p {
                Pub::Joint(p) => p.get_subscription_count(&self.node),
                Pub::Vector(p) => p.get_subscription_count(&self.node),
                Pub::Image(p) => p.get_subscription_count(&self.node),
            })
            .sum()
    }
}

/// One of our topics' readers and its publishers.
trait Feed {
    fn wakeable(&self) -> &dyn ipc::Wakeable;
    /// Publishes every waiting sample; returns whether the run's last tick came.
    fn forward(&self, ros: &mut Ros, base: &TimeBase) -> Result<bool, TransferError>;
}

struct TopicFeed<T: Topic> {
    inbox: Inbox<T>,
    /// `pubs` indices of `T::TOPICS`.
    pubs: Vec<usize>,
}

impl<T: Topic + ToRos> Feed for TopicFeed<T> {
    fn wakeable(&self) -> &dyn ipc::Wakeable {
        &self.inbox
    }
    fn forward(&self, ros: &mut Ros, base: &TimeBase) -> Result<bool, TransferError> {
        let mut last = false;
        self.inbox.take_all(|s: T| {
            let h = *s.header();
            last |= h.flags & FLAG_LAST_TICK != 0;
            for (i, m) in self.pubs.iter().zip(s.to_ros(base.stamp(&h))) {
                ros.send(*i, m);
            }
        })?;
        Ok(last)
    }
}

struct FrameFeed {
    inbox: FrameInbox,
    publisher: usize,
}

impl Feed for FrameFeed {
    fn wakeable(&self) -> &dyn ipc::Wakeable {
        &self.inbox
    }
    fn forward(&self, ros: &mut Ros, base: &TimeBase) -> Result<bool, TransferError> {
        let mut last = false;
        self.inbox.take_all(|f| {
            let h = *f.header();
            last |= h.header.flags & FLAG_LAST_TICK != 0;
            let img = msgs::image(&h, f.pixels(), base.stamp(&h.header));
            ros.send(self.publisher, Msg::Image(img));
        })?;
        Ok(last)
    }
}

/// Waits until `n` subscriptions have matched our publishers, or `until`.
fn await_subscribers(ros: &Ros, n: usize, until: Instant) -> Result<(), Failure> {
    while ros.subscriptions() < n {
        if Instant::now() >= until || ipc::pending_signal().is_some() {
            return Err(fail1(anyhow!(
                "--wait-for-subscribers {n}: {} ROS 2 subscriptions matched in time (is the listener in this network namespace and ROS 2 domain?)",
                ros.subscriptions()
            )));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}

pub(super) fn run(args: &Ros2Args) -> Result<(), Failure> {
    let until = tool::deadline(args.wait_s)?;
    let _mirror = anticipate_bridge::Mirror::open(&args.remote, &args.namespace, &[])?;
    let (ipc, info) = tool::attach_run(&args.namespace, "ros2", until)?;
    let pipeline = Pipeline::of_facts(info.as_ref());
    let base = match info.as_ref() {
        Some(i) if i.mode == anticipate_model::output::RunMode::LockStep => TimeBase::LockStep {
            period_ns: (1e9 / i.rate_hz).round() as u64,
        },
        _ => TimeBase::RealTime {
            unix_minus_mono: tool::Stamps::new(None).unix_minus_mono(),
        },
    };
    let mut ros = Ros::open(args)?;
    let lossless = args.lossless.then(|| {
        until
            .saturating_duration_since(Instant::now())
            .max(Duration::from_secs(1))
    });
    // The publishers first (a listener may match them while we wait), then
    // the readers, the pipeline's first topic (`drive`) last: a lock-step
    // launcher waiting for tools starts when a lossless reader reads it.
    let in_run: Vec<&str> = pipeline.topics().collect();
    let mut names: Vec<&str> = topics::ALL
        .iter()
        .copied()
        .filter(|n| in_run.contains(n))
        .collect();
    names.sort_by_key(|n| *n == pipeline.attach_topic());
    let frame = match pipeline.camera {
        true => Some(ros.add(&args.prefix, &msgs::FRAME_TOPIC)?),
        false => None,
    };
    let mut pubs = Vec::new();
    for name in &names {
        pubs.push(anticipate_contract::with_topic!(*name, T => publishers_of::<T>(&mut ros, &args.prefix))?);
    }
    if args.wait_for_subscribers > 0 {
        await_subscribers(&ros, args.wait_for_subscribers, until)?;
    }
    let mut feeds: Vec<Box<dyn Feed>> = Vec::new();
    if let Some(publisher) = frame {
        let inbox = ipc
            .subscribe_frames(FRAME, "ros2", lossless.is_some(), false)
            .map_err(|e| tool::not_running(e, ipc.namespace()))?;
        tool::connect_reader(&inbox, lossless)?;
        feeds.push(Box::new(FrameFeed { inbox, publisher }));
    }
    for (name, pubs) in names.iter().zip(pubs) {
        feeds.push(
            anticipate_contract::with_topic!(*name, T => reader_of::<T>(&ipc, pubs, lossless))?,
        );
    }
    println!(
        "ros2: publishing {} ({}) on ROS 2 domain {} under {} ({} topics)",
        args.namespace,
        ipc::domain(),
        args.ros_domain_id,
        args.prefix,
        ros.pubs.len()
    );
    let wake: Vec<&dyn ipc::Wakeable> = feeds.iter().map(|f| f.wakeable()).collect();
    let mut ended = false;
    let exit = ipc::wait_loop::<TransferError>(&wake, |_| {
        for f in &feeds {
            ended |= f.forward(&mut ros, &base)?;
        }
        Ok(if ended { Flow::Stop } else { Flow::Wait(None) })
    })
    .map_err(fail1)?;
    let how = match exit {
        Exit::Stopped => "the run has ended",
        _ => "stopped",
    };
    println!(
        "ros2: {how}; {} messages published ({} failed)",
        ros.sent, ros.failed
    );
    Ok(())
}

fn publishers_of<T: Topic + ToRos>(ros: &mut Ros, prefix: &str) -> Result<Vec<usize>, Failure> {
    T::TOPICS.iter().map(|t| ros.add(prefix, t)).collect()
}

fn reader_of<T: Topic + ToRos>(
    ipc: &Ipc,
    pubs: Vec<usize>,
    lossless: Option<Duration>,
) -> Result<Box<dyn Feed>, Failure> {
    let inbox = ipc
        .subscribe::<T>("ros2", lossless.is_some(), false)
        .map_err(|e| tool::not_running(e, ipc.namespace()))?;
    tool::connect_reader(&inbox, lossless)?;
    Ok(Box::new(TopicFeed { inbox, pubs }))
}
