//! Tools that attach to a running pipeline: `topics` and `tap` (`record` is
//! in record.rs). They only read: every subscriber here is lossy (a reader
//! that stalls loses its own samples).

use crate::{Failure, fail1};
use anticipate_ipc::ipc::{ConnectError, Exit, Flow, Ipc, TransferError, Wire, wait_loop};
use anticipate_ipc::samples::FLAG_LAST_TICK;
use anticipate_ipc::tool::{attach, no_pipeline, not_running};
use anticipate_ipc::topics::{self, Namespace};
use anyhow::anyhow;
use std::io::Write;
use std::time::{Duration, Instant};

/// `anticipate topics`.
#[derive(Debug, clap::Args)]
pub struct TopicsArgs {
    /// Namespace of the pipeline.
    #[arg(long, value_name = "NS", default_value = topics::DEFAULT_NAMESPACE)]
    pub namespace: Namespace,
    /// Seconds to measure each topic's rate.
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    pub duration_s: f64,
    /// A pipeline on another host.
    #[command(flatten)]
    pub remote: anticipate_bridge::ConnectArgs,
}

struct TopicRow {
    name: &'static str,
    type_name: String,
    publishers: usize,
    subscribers: usize,
    count: u64,
    /// Bytes a sample (a frame: the last one's pixels).
    bytes: usize,
}

fn probe<T: Wire>(ipc: &Ipc, secs: f64) -> Result<Option<TopicRow>, Failure> {
    let inbox = match ipc.subscribe::<T>("topics", false, false) {
        Ok(i) => i,
        Err(ConnectError::NotRunning { .. }) => return Ok(None),
        Err(e) => return Err(fail1(e)),
    };
    inbox.connect().map_err(fail1)?;
    let until = Instant::now() + Duration::from_secs_f64(secs.max(0.0));
    let mut count = 0u64;
    wait_loop::<TransferError>(&[&inbox], |_| {
        count += inbox.drain(|_| Ok::<_, TransferError>(()))? as u64;
        let left = until.saturating_duration_since(Instant::now());
        Ok(if left.is_zero() {
            Flow::Stop
        } else {
            Flow::Wait(Some(left))
        })
    })
    .map_err(fail1)?;
    Ok(Some(TopicRow {
        name: T::NAME,
        type_name: inbox.type_name(),
        publishers: inbox.publishers(),
        subscribers: inbox.subscribers().saturating_sub(1),
        count,
        bytes: std::mem::size_of::<T>(),
    }))
}

/// Lists the live topics of a namespace with type, publishers, subscribers and rate.
pub fn topics(args: &TopicsArgs) -> Result<(), Failure> {
    let _mirror = anticipate_bridge::Mirror::open(&args.remote, &args.namespace, &[])?;
    let ipc = attach(&args.namespace, "topics")?;
    // The frames first: the camera's topic, when the run has one.
    let frames = crate::frame_tools::probe(&ipc, args.duration_s)?;
    let mut rows = Vec::new();
    for name in topics::ALL {
        let row = anticipate_ipc::with_topic!(name, T => probe::<T>(&ipc, args.duration_s))?;
        rows.extend(row);
    }
    if let Some((count, publishers, subscribers, bytes)) = frames {
        let at = rows.len().min(2);
        rows.insert(
            at,
            TopicRow {
                name: topics::FRAME,
                type_name: "[u8] + anticipate::FrameHeader".to_owned(),
                publishers,
                subscribers,
                count,
                bytes,
            },
        );
    }
    if rows.is_empty() {
        return Err(no_pipeline(&args.namespace));
    }
    println!(
        "{:<28} {:<26} {:>10} {:>11} {:>10} {:>10}",
        "topic", "type", "publishers", "subscribers", "rate (Hz)", "bytes"
    );
    for r in rows {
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
    anticipate_ipc::with_topic!(args.topic.as_str(), T => tap_topic::<T>(&ipc, args), other => {
        if other == topics::FRAME {
            crate::frame_tools::tap(&ipc, args.every, args.count)
        } else {
            Err(anticipate_ipc::failure::unknown_topic(other))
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
    let per: Vec<String> = anticipate_ipc::trust::Refusal::ALL
        .iter()
        .zip(counts)
        .filter(|(_, n)| **n > 0)
        .map(|(r, n)| format!("{n} {}", r.name()))
        .collect();
    (!per.is_empty()).then(|| per.join(", "))
}
