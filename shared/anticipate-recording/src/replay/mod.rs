//! `anticipate replay`: publishes a recording's samples (an MCAP file of
//! `record`) into a namespace, on the recorded schedule in real time or as
//! fast as the lossless readers allow in lock-step. With `launch --external
//! world-simulator` the downstream stages recompute from a recorded world
//! (with the camera: from its recorded frames, frames.rs).

#[cfg(feature = "camera")]
mod frames;

use crate::rundata::{mcap_metadata, unreadable};
use crate::{Failure, fail1};
use anticipate_contract::graph;
use anticipate_contract::samples::ControlSample;
use anticipate_contract::topics::{self, DEFAULT_NAMESPACE, Namespace};
use anticipate_ipc::ipc::{
    self, Exit, Flow, Inbox, Input, Ipc, Mode, Outbox, PayloadName, RunInfo, TransferError, Wire,
};
use anticipate_ipc::stage;
use anticipate_model::output::RunMode;
use anyhow::anyhow;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// `anticipate replay`.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The recording (an MCAP file written by `anticipate record`).
    #[arg(value_name = "FILE.mcap")]
    pub file: PathBuf,
    /// Namespace to publish into.
    #[arg(long, value_name = "NS", default_value = DEFAULT_NAMESPACE)]
    pub namespace: Namespace,
    /// Topics to publish, comma-separated (default: the world's, drive and
    /// truth, and frame for a recording of a run with the camera).
    #[arg(long, value_name = "TOPIC[,TOPIC...]", value_delimiter = ',')]
    pub topics: Vec<String>,
    /// Real time on the recorded schedule, X times as fast (default 1; the
    /// default mode is the running pipeline's).
    #[arg(long, value_name = "X", conflicts_with = "lockstep")]
    pub speed: Option<f64>,
    /// Lock-step: every sample, as fast as the lossless readers allow.
    #[arg(long)]
    pub lockstep: bool,
    /// Seconds to wait for a pipeline (its run facts) in the namespace;
    /// without one, the replay goes on alone (for tools), in the mode asked.
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    pub wait_s: f64,
    /// Seconds to wait for a launcher's start event.
    #[arg(long, value_name = "S", default_value_t = 60.0)]
    pub start_timeout_s: f64,
}

/// One topic of the recording, decoded, with its publisher.
trait Track {
    /// The tick of every sample, in order.
    fn ticks(&self) -> Vec<u64>;
    /// Publishes the samples of tick `k` (re-stamped: their origin is now).
    fn send(&mut self, k: u64) -> Result<(), TransferError>;
    /// Notifies the readers of what was sent.
    fn flush(&mut self) -> Result<(), TransferError>;
    /// Creates the publisher (its last-tick sample flagged).
    fn open(&mut self, node: &Ipc, last: u64) -> Result<(), ipc::ConnectError>;
    /// The publisher, for lingering once done.
    fn output(&mut self) -> Option<&mut dyn ipc::Output>;
}

struct Recorded<T: Wire> {
    samples: Vec<T>,
    next: usize,
    out: Option<Outbox<T>>,
}

impl<T: Wire> Track for Recorded<T> {
    fn ticks(&self) -> Vec<u64> {
        self.samples.iter().map(|s| s.header().tick).collect()
    }
    fn send(&mut self, k: u64) -> Result<(), TransferError> {
        let Some(out) = self.out.as_mut() else {
            return Ok(());
        };
        while let Some(s) = self.samples.get(self.next).filter(|s| s.header().tick <= k) {
            let mut s = *s;
            let now = anticipate_contract::clock::now_ns();
            let h = s.header_mut();
            (h.origin_ns, h.received_ns) = (now, now);
            out.send(s)?;
            self.next += 1;
        }
        Ok(())
    }
    fn flush(&mut self) -> Result<(), TransferError> {
        self.out.as_mut().map_or(Ok(()), Outbox::flush)
    }
    fn open(&mut self, node: &Ipc, last: u64) -> Result<(), ipc::ConnectError> {
        self.out = Some(node.publish::<T>()?.with_last_tick(last));
        Ok(())
    }
    fn output(&mut self) -> Option<&mut dyn ipc::Output> {
        self.out.as_mut().map(|o| o as &mut dyn ipc::Output)
    }
}

/// The recording's messages on `topic`, decoded into `T`; the error names
/// the topic and the first message that does not match the schema, or
/// whose tick does not follow the one before it on its topic (ticks only
/// grow, up to `last_tick`, the recorded run's last): nothing of a file is
/// believed before it is checked.
fn decode<T: Wire>(
    file: &Path,
    bytes: &[u8],
    topic: &str,
    last_tick: u64,
) -> Result<Recorded<T>, Failure> {
    let bad = |e: String| Failure::usage(anyhow!("{}: {e}", file.display()));
    let mut samples = Vec::new();
    let mut channels = std::collections::BTreeSet::new();
    for (i, msg) in crate::mcap_read::messages(bytes).enumerate() {
        let msg = msg.map_err(|e| bad(format!("not a readable MCAP file ({})", unreadable(&e))))?;
        channels.insert(msg.channel.topic.clone());
        if msg.channel.topic.rsplit('/').next() != Some(topic) {
            continue;
        }
        if let Some(schema) = &msg.channel.schema
            && schema.name != T::payload_name()
        {
            return Err(bad(format!(
                "topic {} carries {}, not {}",
                msg.channel.topic,
                schema.name,
                T::payload_name()
            )));
        }
        let s: T = serde_json::from_slice(&msg.data).map_err(|e| {
            bad(format!(
                "topic {}, message {} of the file (from 0) does not match the {} schema: {e}",
                msg.channel.topic,
                i,
                T::payload_name()
            ))
        })?;
        let tick = s.header().tick;
        let prev = samples.last().map(|p: &T| p.header().tick);
        if tick > last_tick || prev.is_some_and(|p| tick <= p) {
            let why = match prev {
                _ if tick > last_tick => format!("beyond the recorded run's last tick {last_tick}"),
                Some(p) => format!("after tick {p}: ticks only grow on a topic"),
                None => String::new(),
            };
            return Err(bad(format!(
                "topic {}, message {} of the file (from 0) has tick {tick}, {why}; the recording is refused",
                msg.channel.topic, i
            )));
        }
        samples.push(s);
    }
    if samples.is_empty() {
        let have: Vec<String> = channels.into_iter().collect();
        return Err(bad(format!(
            "the recording has no {topic} samples (its topics: {})",
            if have.is_empty() {
                "none".to_owned()
            } else {
                have.join(", ")
            }
        )));
    }
    Ok(Recorded {
        samples,
        next: 0,
        out: None,
    })
}

/// `anticipate replay`.
pub fn run(args: &ReplayArgs) -> Result<(), Failure> {
    if let Some(x) = args.speed
        && !(x > 0.0 && x < 1e6)
    {
        return Err(Failure::usage(anyhow!("--speed must be above 0, not {x}")));
    }
    let bytes = read(&args.file)?;
    let (recorded, names, mut tracks) = load(&args.file, &args.topics, &bytes)?;
    let ns = &args.namespace;
    let pipeline = pipeline_facts(ns, args.wait_s)?;
    let (lockstep, last) = schedule(args, &names, &recorded, &tracks, pipeline.as_ref())?;
    let mode = if lockstep {
        Mode::LockStep
    } else {
        Mode::RealTime
    };
    let buffer = ipc::buffer_for_delay(
        pipeline
            .as_ref()
            .map_or(recorded.delay_ticks, |p| p.delay_ticks),
    );
    let mut node =
        Ipc::new(ns, &format!("replay-{}", std::process::id()), mode, buffer).map_err(fail1)?;
    node.limit_ticks(last, true);
    let replaces_world = names
        .iter()
        .any(|t| graph::Pipeline::of_run(&recorded).writer_of(t) == Some("world-simulator"));
    // As the world's stand-in, read `control` as the graph says: in
    // lock-step x(k + 1) goes out once u(k) is in, as the world does.
    let control = match replaces_world {
        true => Some(
            node.subscribe::<ControlSample>("world-simulator", lockstep, true)
                .map_err(fail1)?,
        ),
        false => None,
    };
    let start = node.signal_listener(stage::START_EVENT).map_err(fail1)?;
    for t in tracks.iter_mut() {
        t.open(&node, last).map_err(fail1)?;
    }
    // A launcher starts its pipeline with the start event, once everything is connected.
    let launcher = Launcher::of(ns);
    if let Some(l) = &launcher {
        eprintln!("anticipate replay: waiting for the launcher under {ns} to start");
        let until = Instant::now() + Duration::from_secs_f64(args.start_timeout_s.max(0.1));
        while !start.fired() {
            if Instant::now() >= until || ipc::pending_signal().is_some() {
                return Err(fail1(anyhow!(
                    "the launcher under {ns} did not start within {} s",
                    args.start_timeout_s
                )));
            }
            l.still_there().map_err(fail1)?;
            // Start-up only.
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    let t0 = Instant::now();
    let speed = args.speed.unwrap_or(1.0);
    let rec_ticks = tracks.first().map(|t| t.ticks()).unwrap_or_default();
    let first = rec_ticks.first().copied().unwrap_or(0);
    let pace = Pace {
        lockstep,
        control: control.as_ref(),
        period: 1.0 / recorded.rate_hz / speed,
        t0,
        launcher: launcher.as_ref(),
    };
    let due = rec_ticks.iter().copied().take_while(|k| *k <= last);
    if let Exit::Signal(sig) = publish(&mut tracks, due, &pace).map_err(fail1)? {
        return Err(fail1(anyhow!("stopped by {sig}")));
    }
    eprintln!(
        "anticipate replay: published ticks {first}..={last} of {} from {} into {ns} ({}) in {:.1} s",
        names.join(", "),
        args.file.display(),
        if lockstep {
            "lock-step".to_owned()
        } else {
            format!("real time x{speed}")
        },
        t0.elapsed().as_secs_f64()
    );
    let mut outs: Vec<&mut dyn ipc::Output> =
        tracks.iter_mut().filter_map(|t| t.output()).collect();
    stage::linger(&mut outs, stage::LINGER);
    Ok(())
}

/// The tracks of a replay, over the bytes of its recording.
type Tracks<'a> = Vec<Box<dyn Track + 'a>>;

/// The recording's bytes (a replay holds them all: the largest recording
/// is its frames, which are decoded one at a time).
fn read(file: &Path) -> Result<Vec<u8>, Failure> {
    std::fs::read(file).map_err(|e| Failure::usage(anyhow!("{}: cannot read: {e}", file.display())))
}

/// Checks a recording as `replay` would before it publishes anything: its
/// run facts and every sample of `wanted` (the world's without any), as
/// `file` holds them in `bytes`; returns the number of samples of each.
/// Nothing of the file is believed before it is checked (fuzzed: fuzz/,
/// target `recording`).
pub fn check_recording(
    file: &Path,
    wanted: &[String],
    bytes: &[u8],
) -> Result<Vec<usize>, Failure> {
    let (_, _, tracks) = load(file, wanted, bytes)?;
    Ok(tracks.iter().map(|t| t.ticks().len()).collect())
}

/// The recording's run facts, the topics to publish and one checked track
/// for each.
fn load<'a>(
    file: &Path,
    wanted: &[String],
    bytes: &'a [u8],
) -> Result<(RunInfo, Vec<String>, Tracks<'a>), Failure> {
    let bad = |e: String| Failure::usage(anyhow!("{}: {e}", file.display()));
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(bad(
            "not an MCAP file (no MCAP magic at its start)".to_owned()
        ));
    }
    let meta = mcap_metadata(bytes)
        .map_err(|e| bad(format!("not a readable MCAP file ({})", unreadable(&e))))?;
    let recorded = RunInfo::from_pairs(|k| meta.get(k).cloned()).ok_or_else(|| {
        bad("it has no anticipate run metadata (was it written by `anticipate record`?)".to_owned())
    })?;
    recorded
        .check()
        .map_err(|e| bad(format!("its run metadata is not a run's: {e}")))?;
    // The recorded pipeline's graph: with the camera the world writes frames.
    let p = graph::Pipeline::of_run(&recorded);
    let names = match wanted.is_empty() {
        true => p
            .rows()
            .filter(|r| r.service == "world-simulator")
            .flat_map(|r| p.writes(r))
            .map(str::to_owned)
            .collect(),
        false => wanted.to_vec(),
    };
    let last_tick = recorded.ticks.saturating_sub(1);
    let mut tracks: Tracks<'a> = Vec::new();
    for t in &names {
        let track = match t.as_str() {
            topics::FRAME => frame_track(file, bytes, last_tick)?,
            t => {
                anticipate_contract::with_topic!(t, T => decode::<T>(file, bytes, t, last_tick).map(|r| Box::new(r) as Box<dyn Track + 'a>))?
            }
        };
        tracks.push(track);
    }
    Ok((recorded, names, tracks))
}

#[cfg(feature = "camera")]
fn frame_track<'a>(
    file: &Path,
    bytes: &'a [u8],
    last: u64,
) -> Result<Box<dyn Track + 'a>, Failure> {
    Ok(Box::new(frames::decode(file, bytes, last)?))
}

#[cfg(not(feature = "camera"))]
fn frame_track<'a>(_: &Path, _: &'a [u8], _: u64) -> Result<Box<dyn Track + 'a>, Failure> {
    Err(Failure::usage(anyhow!(
        "this anticipate was built without its camera feature, which replays frames: deploy/launch.sh builds it for a scenario with a [camera], deploy/install.sh builds everything"
    )))
}

/// The facts of the pipeline under `ns`: a launcher that is starting has
/// not made its topics yet, so they are waited for, at most `wait_s`.
fn pipeline_facts(ns: &Namespace, wait_s: f64) -> Result<Option<RunInfo>, Failure> {
    let probe = Ipc::new(
        ns,
        &format!("replay-{}", std::process::id()),
        Mode::RealTime,
        256,
    )
    .map_err(fail1)?;
    let until = Instant::now() + Duration::from_secs_f64(wait_s.max(0.0));
    loop {
        match probe.run_info().ok().flatten() {
            Some(p) => return Ok(Some(p)),
            None if Instant::now() < until && ipc::pending_signal().is_none() => {
                std::thread::sleep(Duration::from_millis(20));
            }
            None => return Ok(None),
        }
    }
}

/// Whether to replay in lock-step (the pipeline's mode, if one runs) and
/// the last tick to publish; refused when the recording cannot feed the
/// pipeline (another rate, too few ticks, gaps in lock-step).
fn schedule(
    args: &ReplayArgs,
    names: &[String],
    recorded: &RunInfo,
    tracks: &[Box<dyn Track + '_>],
    pipeline: Option<&RunInfo>,
) -> Result<(bool, u64), Failure> {
    let ns = &args.namespace;
    let bad = |e: String| Failure::usage(anyhow!("{}: {e}", args.file.display()));
    let lockstep = match (pipeline, args.lockstep, args.speed) {
        (Some(p), true, _) if p.mode == RunMode::RealTime => {
            return Err(Failure::usage(anyhow!(
                "the pipeline under {ns} runs in real time; replay it without --lockstep"
            )));
        }
        (Some(p), false, Some(_)) if p.mode == RunMode::LockStep => {
            return Err(Failure::usage(anyhow!(
                "the pipeline under {ns} runs in lock-step; replay with --lockstep, not --speed"
            )));
        }
        (Some(p), false, None) => p.mode == RunMode::LockStep,
        _ => args.lockstep,
    };
    if lockstep {
        // Lock-step loses nothing: a tick missing from the file would hold
        // the pipeline up for good.
        for (t, name) in tracks.iter().zip(names) {
            let ticks = t.ticks();
            if let Some(w) = ticks.windows(2).find(|w| w[1] != w[0] + 1) {
                return Err(bad(format!(
                    "topic {name} jumps from tick {} to {}: lock-step needs every tick (record with --lossless, and the frames without --frame-every)",
                    w[0], w[1]
                )));
            }
        }
    }
    let rec_ticks = tracks.first().map(|t| t.ticks()).unwrap_or_default();
    let last = match pipeline {
        Some(p) => {
            if p.rate_hz != recorded.rate_hz {
                return Err(bad(format!(
                    "recorded at {} Hz, but the pipeline under {ns} runs at {} Hz (its scenario's time.rate_hz)",
                    recorded.rate_hz, p.rate_hz
                )));
            }
            let world = names
                .iter()
                .any(|t| graph::Pipeline::of_run(recorded).writer_of(t) == Some("world-simulator"));
            if world && p.camera && !names.iter().any(|n| n == topics::FRAME) {
                return Err(bad(format!(
                    "the pipeline under {ns} sees the world through its camera: replay the frames of a run with the camera (--topics ...,frame)"
                )));
            }
            // The pipeline counts from tick 0 and refuses what is not its
            // next tick: a recording that joined its run late feeds nothing.
            if let Some(&first) = rec_ticks.first().filter(|&&t| t > 0) {
                return Err(bad(format!(
                    "it begins at tick {first} (the recorder joined its run late), and the pipeline under {ns} begins at tick 0; record a run from its first tick: launch --wait-for-tools 1, and record --lossless --wait-s 10"
                )));
            }
            let have = rec_ticks.last().map_or(0, |t| t + 1);
            if have < p.ticks {
                return Err(bad(format!(
                    "it holds {have} ticks, the pipeline under {ns} needs {} (its scenario's time.duration_s)",
                    p.ticks
                )));
            }
            p.ticks - 1
        }
        None => rec_ticks.last().copied().unwrap_or(0),
    };
    Ok((lockstep, last))
}

/// When a tick may go out: in real time on the recorded schedule from `t0`
/// (`period`: seconds per tick at the chosen speed); in lock-step as the
/// world, once the control of the tick before is in (`control`, when the
/// replay stands in for the world).
struct Pace<'a> {
    lockstep: bool,
    control: Option<&'a Inbox<ControlSample>>,
    period: f64,
    t0: Instant,
    /// The launcher this replay feeds, if one ran when it began.
    launcher: Option<&'a Launcher>,
}

/// The launcher a replay feeds: once it is gone, nothing reads what the
/// replay would send, and the replay ends at once (exit 1).
struct Launcher {
    ns: Namespace,
    node: String,
    /// When it was last seen alive (looked up at most every `EVERY`).
    seen: std::cell::Cell<Instant>,
}

impl Launcher {
    const EVERY: Duration = Duration::from_millis(200);

    /// The launcher under `ns`, if one is alive.
    fn of(ns: &Namespace) -> Option<Self> {
        let node = ns.node("launcher");
        ipc::live_nodes(ns).contains(&node).then(|| Self {
            ns: ns.clone(),
            node,
            seen: std::cell::Cell::new(Instant::now()),
        })
    }

    /// An error once the launcher has exited (a look every `EVERY`).
    fn still_there(&self) -> anyhow::Result<()> {
        if self.seen.get().elapsed() < Self::EVERY {
            return Ok(());
        }
        if !ipc::live_nodes(&self.ns).contains(&self.node) {
            return Err(anyhow!(
                "the launcher under {} has exited: nothing reads this replay any more",
                self.ns
            ));
        }
        self.seen.set(Instant::now());
        Ok(())
    }
}

/// Publishes every track's samples of the ticks `due`, each when `pace`
/// lets it go.
fn publish(
    tracks: &mut [Box<dyn Track + '_>],
    due: impl Iterator<Item = u64>,
    pace: &Pace<'_>,
) -> anyhow::Result<Exit> {
    let mut ticks = due.peekable();
    let first = ticks.peek().copied().unwrap_or(0);
    let gated = pace.lockstep && pace.control.is_some();
    let mut newest_control: Option<u64> = None;
    let wake: Vec<&dyn ipc::Wakeable> = pace.control.iter().map(|c| c.wakeable()).collect();
    ipc::wait_loop::<anyhow::Error>(&wake, |_| {
        if let Some(l) = pace.launcher {
            l.still_there()?;
        }
        if let Some(c) = pace.control {
            c.take_all(|u| newest_control = Some(u.header.tick))?;
        }
        let mut flow = Flow::Stop;
        let mut batch = 0;
        while let Some(&k) = ticks.peek() {
            if gated && k > first && newest_control.is_none_or(|c| c + 1 < k) {
                flow = Flow::Wait(None);
                break;
            }
            if !pace.lockstep {
                let due = pace.t0 + Duration::from_secs_f64((k - first) as f64 * pace.period);
                if let Some(wait) = due.checked_duration_since(Instant::now()) {
                    flow = Flow::Wait(Some(wait));
                    break;
                }
            }
            for t in tracks.iter_mut() {
                t.send(k)?;
            }
            ticks.next();
            batch += 1;
            if batch % 64 == 0 {
                tracks.iter_mut().try_for_each(|t| t.flush())?;
            }
        }
        tracks.iter_mut().try_for_each(|t| t.flush())?;
        Ok(flow)
    })
}
