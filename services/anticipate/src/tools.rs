//! Tools that attach to a running pipeline: `topics` and `tap` (`record` is
//! in record.rs). They only read: every subscriber here is lossy (a reader
//! that stalls loses its own samples).

use crate::{Failure, fail1};
use anticipate_contract::samples::FLAG_LAST_TICK;
use anticipate_contract::topics::{self, Namespace};
use anticipate_ipc::ipc::{
    ConnectError, Exit, Flow, Inbox, Ipc, TransferError, Wakeable, Wire, wait_loop,
};
use anticipate_ipc::tool::{attach, no_pipeline, not_running};
use anyhow::anyhow;
use std::io::Write;
use std::time::{Duration, Instant};

/// `anticipate topics`.
#[derive(Debug, clap::Args)]
pub struct TopicsArgs {
    /// Namespace of the pipeline.
    #[arg(long, value_name = "NS", default_value = topics::DEFAULT_NAMESPACE)]
    pub namespace: Namespace,
    /// Seconds to count the topics' samples over (all at once).
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    pub duration_s: f64,
    /// A pipeline on another host.
    #[command(flatten)]
    pub remote: anticipate_bridge::ConnectArgs,
}

pub(crate) struct TopicRow {
    pub(crate) name: &'static str,
    pub(crate) type_name: String,
    pub(crate) publishers: usize,
    pub(crate) subscribers: usize,
    pub(crate) count: u64,
    /// Bytes a sample (a frame: the last one's pixels).
    pub(crate) bytes: usize,
}

/// A topic `topics` counts the samples of: all of them at once, in one
/// wait loop, for `--duration-s`.
pub(crate) trait Counted {
    /// What wakes the loop when it has a sample.
    fn wakeable(&self) -> &dyn Wakeable;
    /// Takes what has come, and says how many.
    fn take(&self) -> Result<u64, TransferError>;
    /// Its row, `count` samples seen.
    fn row(&self, count: u64) -> TopicRow;
}

struct Sampled<T: Wire>(Inbox<T>);

impl<T: Wire> Counted for Sampled<T> {
    fn wakeable(&self) -> &dyn Wakeable {
        &self.0
    }
    fn take(&self) -> Result<u64, TransferError> {
        Ok(self.0.drain(|_| Ok::<_, TransferError>(()))? as u64)
    }
    fn row(&self, count: u64) -> TopicRow {
        TopicRow {
            name: T::NAME,
            type_name: self.0.type_name(),
            publishers: self.0.publishers(),
            subscribers: self.0.subscribers().saturating_sub(1),
            count,
            bytes: std::mem::size_of::<T>(),
        }
    }
}

/// A reader of topic `T`, None when nothing publishes it.
fn open<T: Wire>(ipc: &Ipc) -> Result<Option<Box<dyn Counted>>, Failure> {
    let inbox = match ipc.subscribe::<T>("topics", false, false) {
        Ok(i) => i,
        Err(ConnectError::NotRunning { .. }) => return Ok(None),
        Err(e) => return Err(fail1(e)),
    };
    inbox.connect().map_err(fail1)?;
    Ok(Some(Box::new(Sampled(inbox))))
}

/// Lists the live topics of a namespace with type, publishers, subscribers
/// and rate, every topic counted over the same `--duration-s`.
pub fn topics(args: &TopicsArgs) -> Result<(), Failure> {
    let _mirror = anticipate_bridge::Mirror::open(&args.remote, &args.namespace, &[])?;
    let ipc = attach(&args.namespace, "topics")?;
    let mut counted: Vec<Box<dyn Counted>> = Vec::new();
    for name in topics::ALL {
        counted.extend(anticipate_contract::with_topic!(name, T => open::<T>(&ipc))?);
    }
    // The camera's frames after `drive` and `truth`, when the run has them.
    if let Some(f) = crate::frame_tools::counted(&ipc)? {
        counted.insert(counted.len().min(2), f);
    }
    if counted.is_empty() {
        return Err(no_pipeline(&args.namespace));
    }
    let mut counts = vec![0u64; counted.len()];
    let until = Instant::now() + Duration::from_secs_f64(args.duration_s.max(0.0));
    let wake: Vec<&dyn Wakeable> = counted.iter().map(|c| c.wakeable()).collect();
    wait_loop::<TransferError>(&wake, |_| {
        for (c, n) in counted.iter().zip(&mut counts) {
            *n += c.take()?;
        }
        let left = until.saturating_duration_since(Instant::now());
        Ok(if left.is_zero() {
            Flow::Stop
        } else {
            Flow::Wait(Some(left))
        })
    })
    .map_err(fail1)?;
    println!(
        "{:<28} {:<26} {:>10} {:>11} {:>10} {:>10}",
        "topic", "type", "publishers", "subscribers", "rate (Hz)", "bytes"
    );
    for (c, n) in counted.iter().zip(counts) {
        let r = c.row(n);
        println!(
            "{:<28} {:<26} {:>10} {:>11} {:>10.1} {:>10}",
            args.namespace.service(r.name),
            r.type_name,
            r.publishers,
            r.subscribers,
            r.count as f64 / args.duration_s.max(1e-9),
            r.bytes
        );
    }
    // What the pipeline's processes on this host were built as.
    let pids = anticipate_bench::latency::service_pids(&args.namespace);
    let profiles = anticipate_ipc::tool::build_profiles(&pids);
    match anticipate_ipc::tool::not_release(&profiles) {
        Some(which) => println!("build: {which}, not release"),
        None if !profiles.is_empty() => println!("build: release"),
        None => {}
    }
    Ok(())
}

/// `anticipate tap`.
#[derive(Debug, clap::Args)]
pub struct TapArgs {
    /// The topic: drive, truth, percept, adaptive, control, detection, events, or with a `[camera]` measured and frame (its header and pixel statistics).
    pub topic: String,
    /// Stop after printing this many samples.
    #[arg(long, value_name = "N")]
    pub count: Option<u64>,
    /// Print every K-th sample only.
    #[arg(long, value_name = "K", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub every: u64,
    /// Namespace of the pipeline.
    #[arg(long, value_name = "NS", default_value = topics::DEFAULT_NAMESPACE)]
    pub namespace: Namespace,
    /// A pipeline on another host.
    #[command(flatten)]
    pub remote: anticipate_bridge::ConnectArgs,
}

/// Prints a topic's samples as JSON Lines on stdout.
pub fn tap(args: &TapArgs) -> Result<(), Failure> {
    if args.topic == topics::FRAME && args.remote.connect.is_some() {
        return Err(Failure::usage(anyhow!(
            "the frames do not cross the link to tools: tap frame on the host of world-simulator (docs/camera.md)"
        )));
    }
    let wanted = std::slice::from_ref(&args.topic);
    let _mirror = anticipate_bridge::Mirror::open(&args.remote, &args.namespace, wanted)?;
    let ipc = attach(&args.namespace, "tap")?;
    anticipate_ipc::tool::check_topic_in_run(&ipc, &args.namespace, &args.topic)?;
    anticipate_contract::with_topic!(args.topic.as_str(), T => tap_topic::<T>(&ipc, args), other => {
        if other == topics::FRAME {
            crate::frame_tools::tap(&ipc, args.every, args.count)
        } else {
            Err(anticipate_contract::failure::unknown_topic(other))
        }
    })
}

fn tap_topic<T: Wire>(ipc: &Ipc, args: &TapArgs) -> Result<(), Failure> {
    let inbox = ipc
        .subscribe::<T>("tap", false, false)
        .map_err(|e| not_running(e, &args.namespace))?;
    inbox.connect().map_err(fail1)?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let (mut seen, mut printed, mut closed) = (0u64, 0u64, false);
    let mut ended = false;
    let mut idle_since = Instant::now();
    let res = wait_loop::<TransferError>(&[&inbox], |_| {
        let got = inbox.drain(|s: T| {
            if s.header().flags & FLAG_LAST_TICK != 0 {
                ended = true;
            }
            if seen % args.every == 0 && args.count.is_none_or(|c| printed < c) && !closed {
                let ok =
                    serde_json::to_writer(&mut out, &s).is_ok() && out.write_all(b"\n").is_ok();
                // A closed pipe (`| head`) ends the tap quietly.
                closed |= !ok;
                printed += 1;
            }
            seen += 1;
            Ok(())
        })?;
        closed |= out.flush().is_err();
        if got > 0 {
            idle_since = Instant::now();
        }
        let gone = inbox.publishers() == 0 && idle_since.elapsed() > Duration::from_millis(500);
        if closed || ended || gone || args.count.is_some_and(|c| printed >= c) {
            return Ok(Flow::Stop);
        }
        Ok(Flow::Wait(Some(Duration::from_millis(500))))
    })
    .map_err(fail1)?;
    if inbox.lost() > 0 {
        eprintln!(
            "anticipate tap: {} samples of {} never reached this reader (it fell behind, or a link lost them on the way)",
            inbox.lost(),
            inbox.service_name()
        );
    }
    if let Some(line) = refusals(&inbox.refused()) {
        eprintln!(
            "anticipate tap: samples of {} refused for their tick: {line}",
            inbox.service_name()
        );
    }
    match res {
        Exit::Signal("SIGINT") => Err(Failure {
            error: anyhow!("interrupted"),
            code: 130,
        }),
        _ => Ok(()),
    }
}

/// A reader's refusals (`Inbox::refused`) as "N reason, ...", or None.
fn refusals(counts: &[u64; 3]) -> Option<String> {
    let per: Vec<String> = anticipate_contract::trust::Refusal::ALL
        .iter()
        .zip(counts)
        .filter(|(_, n)| **n > 0)
        .map(|(r, n)| format!("{n} {}", r.name()))
        .collect();
    (!per.is_empty()).then(|| per.join(", "))
}
