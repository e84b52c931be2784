//! `anticipate record`: topics of a running pipeline into an MCAP file. It
//! only reads: its subscribers are lossy (a reader that stalls loses its own
//! samples) except with `--lossless` in lock-step mode. The camera's frames
//! are recorded as Foxglove's images (frames.rs).

#[cfg(feature = "camera")]
pub mod frames;

use crate::{Failure, fail1};
use anticipate_contract::samples::{DriveSample, EventSample, FLAG_LAST_TICK};
use anticipate_contract::topics::{self, Namespace, Topic};
use anticipate_ipc::ipc::{
    self, ConnectError, Exit, Flow, Inbox, Ipc, RunInfo, TransferError, Wire, wait_loop,
};
use anticipate_ipc::tool::{Stamps, attach, not_running, schema_of};
use anyhow::anyhow;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// `anticipate record`.
#[derive(Debug, clap::Args)]
pub struct RecordArgs {
    /// The MCAP file to write (written as FILE.partial, renamed when complete).
    #[arg(long, value_name = "FILE.mcap")]
    pub out: PathBuf,
    /// Topics to record (default: all the run has, with a camera its frames).
    #[arg(long, value_name = "TOPIC", num_args = 1.., value_delimiter = ',')]
    pub topics: Vec<String>,
    /// Keep the frames whose tick is a multiple of N (the others are read
    /// and not written): a camera run makes 30 MB a second of VGA frames.
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub frame_every: u64,
    /// In lock-step mode, make the pipeline wait for this recorder rather than drop samples.
    #[arg(long)]
    pub lossless: bool,
    /// Keep trying this many seconds to find the pipeline before giving up.
    #[arg(long, value_name = "S", default_value_t = 0.0)]
    pub wait_s: f64,
    /// Namespace of the pipeline.
    #[arg(long, value_name = "NS", default_value = topics::DEFAULT_NAMESPACE)]
    pub namespace: Namespace,
    /// A pipeline on another host.
    #[command(flatten)]
    pub remote: anticipate_bridge::ConnectArgs,
}

type McapWriter = mcap::Writer<std::io::BufWriter<std::fs::File>>;

/// What a channel has written: how many samples, the first one's tick,
/// whether the run's last tick came.
#[derive(Default)]
struct Tally {
    count: std::cell::Cell<u64>,
    first_tick: std::cell::Cell<Option<u64>>,
    ended: std::cell::Cell<bool>,
}

impl Tally {
    /// One sample of `tick` written.
    fn wrote(&self, tick: u64) {
        self.count.set(self.count.get() + 1);
        if self.first_tick.get().is_none() {
            self.first_tick.set(Some(tick));
        }
    }
}

/// One recorded topic, type-erased.
trait Channel {
    fn name(&self) -> &'static str;
    fn wakeable(&self) -> &dyn ipc::Wakeable;
    /// Writes every waiting sample, stamped by `stamps`; returns how many.
    fn drain_into(&self, w: &mut McapWriter, stamps: &Stamps) -> Result<usize, RecordError>;
    fn tally(&self) -> &Tally;
    fn ended(&self) -> bool {
        self.tally().ended.get()
    }
    fn count(&self) -> u64 {
        self.tally().count.get()
    }
    /// The tick of the first sample written, if any, of a topic with a
    /// sample at every tick (`events` has one at each event only).
    fn first_tick(&self) -> Option<u64>;
    fn lost(&self) -> u64;
    fn refused(&self) -> u64;
}

/// Why recording stopped early.
#[derive(Debug)]
enum RecordError {
    Transfer(TransferError),
    Write(String),
}

impl From<TransferError> for RecordError {
    fn from(e: TransferError) -> Self {
        Self::Transfer(e)
    }
}

impl std::fmt::Display for RecordError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Transfer(e) => e.fmt(f),
            Self::Write(e) => write!(f, "cannot write the recording: {e}"),
        }
    }
}

impl std::error::Error for RecordError {}

struct TopicChannel<T: Wire> {
    inbox: Inbox<T>,
    channel: u16,
    tally: Tally,
}

impl<T: Wire> Channel for TopicChannel<T> {
    fn name(&self) -> &'static str {
        T::NAME
    }
    fn wakeable(&self) -> &dyn ipc::Wakeable {
        &self.inbox
    }
    fn drain_into(&self, w: &mut McapWriter, stamps: &Stamps) -> Result<usize, RecordError> {
        let mut buf = Vec::with_capacity(512);
        self.inbox.drain(|s: T| {
            let h = *s.header();
            if h.flags & FLAG_LAST_TICK != 0 {
                self.tally.ended.set(true);
            }
            buf.clear();
            serde_json::to_writer(&mut buf, &s).map_err(|e| RecordError::Write(e.to_string()))?;
            let header = mcap::records::MessageHeader {
                channel_id: self.channel,
                sequence: u32::try_from(h.seq).unwrap_or(u32::MAX),
                log_time: stamps.log_time(&h, anticipate_contract::clock::now_ns()),
                publish_time: stamps.unix(h.published_ns),
            };
            w.write_to_known_channel(&header, &buf)
                .map_err(|e| RecordError::Write(format!("{:#}", anyhow::Error::new(e))))?;
            self.tally.wrote(h.tick);
            Ok(())
        })
    }
    fn tally(&self) -> &Tally {
        &self.tally
    }
    fn first_tick(&self) -> Option<u64> {
        self.tally.first_tick.get().filter(|_| T::EVERY_TICK)
    }
    fn lost(&self) -> u64 {
        self.inbox.lost()
    }
    fn refused(&self) -> u64 {
        self.inbox.refused().iter().sum()
    }
}

/// How long a lossless recorder waits for a topic's publisher (`--wait-s`,
/// at least a second), and `None` for one that may miss samples. iceoryx2
/// drops what a publisher sends into the full buffer of a reader it is not
/// connected with yet (it cannot wait for it without risking a deadlock),
/// and connects a reader only to publishers that exist: a lossless reader
/// connects to each topic's publisher before it attaches to `drive`, which
/// lets a launcher waiting for tools start.
fn publisher_wait(args: &RecordArgs, until: Instant) -> Option<Duration> {
    args.lossless.then(|| {
        until
            .saturating_duration_since(Instant::now())
            .max(Duration::from_secs(1))
    })
}

fn open_channel<T: Wire>(
    ipc: &Ipc,
    lossless: Option<Duration>,
    w: &mut McapWriter,
) -> Result<Box<dyn Channel>, Failure> {
    let inbox = ipc
        .subscribe::<T>("record", lossless.is_some(), false)
        .map_err(|e| not_running(e, ipc.namespace()))?;
    anticipate_ipc::tool::connect_reader(&inbox, lossless)?;
    let schema = schema_of::<T>();
    let type_name = inbox.type_name();
    let schema_id = w
        .add_schema(&type_name, "jsonschema", &schema)
        .map_err(fail1)?;
    let channel = w
        .add_channel(
            schema_id,
            &ipc.namespace().service(T::NAME),
            "json",
            &Default::default(),
        )
        .map_err(fail1)?;
    Ok(Box::new(TopicChannel {
        inbox,
        channel,
        tally: Tally::default(),
    }))
}

/// Records topics of a running pipeline to an MCAP file.
pub fn record(args: &RecordArgs) -> Result<(), Failure> {
    let _mirror = anticipate_bridge::Mirror::open(&args.remote, &args.namespace, &args.topics)?;
    // Without --topics: every topic of the pipeline that runs, once its
    // facts say which (`record_into`).
    let names = args.topics.clone();
    for n in &names {
        if !topics::ALL.contains(&n.as_str()) && n != topics::FRAME {
            return Err(Failure::usage(anyhow!(
                "unknown topic {n:?}; the topics are {}, {}",
                topics::ALL.join(", "),
                topics::FRAME
            )));
        }
    }
    if !cfg!(feature = "camera") && names.iter().any(|n| n == topics::FRAME) {
        return Err(Failure::usage(anyhow!(
            "this anticipate was built without its camera feature, which records frames: deploy/launch.sh builds it for a scenario with a [camera], deploy/install.sh builds everything"
        )));
    }
    let partial = args.out.with_extension("mcap.partial");
    let file = std::fs::File::create(&partial)
        .map_err(|e| Failure::usage(anyhow!("cannot write {}: {e}", args.out.display())))?;
    match record_into(args, &names, file) {
        Ok(exit) => {
            std::fs::rename(&partial, &args.out).map_err(|e| {
                fail1(anyhow!(
                    "cannot rename {} to {}: {e}",
                    partial.display(),
                    args.out.display()
                ))
            })?;
            match exit {
                Exit::Signal("SIGINT") => Err(Failure {
                    error: anyhow!(
                        "interrupted; {} holds what was recorded so far",
                        args.out.display()
                    ),
                    code: 130,
                }),
                _ => Ok(()),
            }
        }
        Err(e) => {
            // Nothing half-written is left; an earlier recording at
            // `args.out` stays as it was.
            let _ = std::fs::remove_file(&partial);
            Err(Failure {
                error: e.error.context(format!("recording {}", args.out.display())),
                code: e.code,
            })
        }
    }
}

fn record_into(args: &RecordArgs, names: &[String], file: std::fs::File) -> Result<Exit, Failure> {
    let mut ipc = attach(&args.namespace, "record")?;
    if args.lossless {
        // A lossless recorder holds a lock-step pipeline: it must not wait
        // a poll period for every buffer it empties.
        ipc.set_reader_wake(ipc::ReaderWake::PerBatch);
    }
    // Find the pipeline (retrying for --wait-s).
    let until = anticipate_ipc::tool::deadline(args.wait_s)?;
    let mut names = names.to_vec();
    let info: Option<RunInfo> = loop {
        let live = ipc::live_services(&args.namespace);
        if args.topics.is_empty() {
            // The run's pipeline, from the facts on `drive` (none: the
            // report's, whose topics all exist once the launcher is up).
            let facts = match live.contains(&args.namespace.service(DriveSample::NAME)) {
                true => ipc.run_info().ok().flatten(),
                false => None,
            };
            let p = anticipate_contract::graph::Pipeline::of_facts(facts.as_ref());
            let camera = p.camera;
            names = p.topics().map(str::to_owned).collect();
            if camera && cfg!(feature = "camera") {
                names.push(topics::FRAME.to_owned());
            }
        }
        let all_there = names
            .iter()
            .all(|n| live.contains(&args.namespace.service(n)));
        let probe = if all_there {
            ipc.run_info()
        } else {
            Err(ConnectError::NotRunning {
                service: args.namespace.service(DriveSample::NAME),
            })
        };
        match probe {
            Ok(i) => break i,
            Err(ConnectError::NotRunning { .. })
                if Instant::now() < until && ipc::pending_signal().is_none() =>
            {
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(e) => return Err(not_running(e, &args.namespace)),
        }
    };
    let mut w = mcap::WriteOptions::new()
        .profile("")
        .create(std::io::BufWriter::new(file))
        .map_err(fail1)?;
    let mut meta = std::collections::BTreeMap::new();
    meta.insert("namespace".to_owned(), args.namespace.to_string());
    if let Some(i) = &info {
        meta.extend(i.pairs().into_iter().map(|(k, v)| (k.to_owned(), v)));
    }
    w.write_metadata(&mcap::records::Metadata {
        name: "anticipate".to_owned(),
        metadata: meta,
    })
    .map_err(fail1)?;
    let mut channels: Vec<Box<dyn Channel>> = Vec::new();
    // The pipeline's first topic (`drive`) last: a launcher waiting for
    // tools (--wait-for-tools) counts them there, so every other topic is
    // already attached when it starts.
    let attach = anticipate_contract::graph::Pipeline::of_facts(info.as_ref()).attach_topic();
    names.sort_by_key(|n| n == attach);
    for n in &names {
        let lossless = publisher_wait(args, until);
        channels.push(if n == topics::FRAME {
            open_frames(&ipc, args, lossless, &mut w)?
        } else {
            anticipate_contract::with_topic!(n.as_str(), T => open_channel::<T>(&ipc, lossless, &mut w))?
        });
    }
    if info.as_ref().is_some_and(|i| i.camera)
        && !names.iter().any(|n| n == topics::FRAME)
        && args.topics.is_empty()
    {
        eprintln!(
            "anticipate record: the run has a camera; its frames are not recorded (this anticipate was built without its camera feature: deploy/launch.sh builds it for a scenario with a [camera], deploy/install.sh builds everything)"
        );
    }
    let stamps = Stamps::new(info.as_ref());
    let first_wait = Duration::from_secs_f64(args.wait_s.max(2.0)); // checked by `deadline`
    let exit = run_recorder(&channels, &mut w, &stamps, first_wait)?;
    w.finish().map_err(fail1)?;
    eprintln!(
        "{:<24} {:>10} {:>8} {:>8} {:>10}",
        "topic", "received", "missed", "refused", "from tick"
    );
    for c in &channels {
        eprintln!(
            "{:<24} {:>10} {:>8} {:>8} {:>10}",
            args.namespace.service(c.name()),
            c.count(),
            c.lost(),
            c.refused(),
            c.first_tick()
                .map_or_else(|| "-".to_owned(), |t| t.to_string())
        );
    }
    // `missed` counts the gaps after the first sample read: what the
    // pipeline had published before it is said here.
    if let Some(late) = channels
        .iter()
        .filter_map(|c| c.first_tick())
        .max()
        .filter(|&t| t > 0)
    {
        eprintln!(
            "anticipate: recorded from tick {late} on (at the latest): what was published before was gone when record read it{}",
            if args.lossless {
                " (it attached after the run had started)"
            } else {
                " (to record a run from its first tick: launch --wait-for-tools 1 and record --lossless)"
            }
        );
    }
    Ok(exit)
}

#[cfg(feature = "camera")]
fn open_frames(
    ipc: &Ipc,
    args: &RecordArgs,
    lossless: Option<Duration>,
    w: &mut McapWriter,
) -> Result<Box<dyn Channel>, Failure> {
    frames::open(ipc, lossless, args.frame_every, w)
}

#[cfg(not(feature = "camera"))]
fn open_frames(
    _: &Ipc,
    _: &RecordArgs,
    _: Option<Duration>,
    _: &mut McapWriter,
) -> Result<Box<dyn Channel>, Failure> {
    Err(Failure::usage(anyhow!(
        "this anticipate was built without its camera feature, which records frames"
    )))
}

/// Records until every topic's last tick, or until the pipeline has been
/// silent for 2 s (gone: killed, or never finished its run), or, before its
/// first sample, for `first_wait` (`--wait-s`: a run may take a while to
/// send its first tick, e.g. a bag's source checking its file).
fn run_recorder(
    channels: &[Box<dyn Channel>],
    w: &mut McapWriter,
    stamps: &Stamps,
    first_wait: Duration,
) -> Result<Exit, Failure> {
    let wakeables: Vec<&dyn ipc::Wakeable> = channels.iter().map(|c| c.wakeable()).collect();
    let mut idle_since = Instant::now();
    let mut silence = first_wait;
    wait_loop::<RecordError>(&wakeables, |_| {
        let mut got = 0;
        for c in channels {
            got += c.drain_into(w, stamps)?;
        }
        if got > 0 {
            idle_since = Instant::now();
            silence = Duration::from_secs(2);
        }
        // Every topic but `events` flags its last tick; one more pass catches
        // the events published with it.
        if channels
            .iter()
            .filter(|c| c.name() != EventSample::NAME)
            .all(|c| c.ended())
        {
            for c in channels {
                c.drain_into(w, stamps)?;
            }
            return Ok(Flow::Stop);
        }
        // The pipeline is gone (killed, or never finished its run).
        if idle_since.elapsed() > silence {
            return Ok(Flow::Stop);
        }
        Ok(Flow::Wait(Some(Duration::from_millis(500))))
    })
    .map_err(fail1)
}
