//! What every tool that attaches to a running pipeline shares (`topics`,
//! `tap`, `record`, `view`, `latency`): its node, the error when no pipeline
//! runs, the JSON schema of a topic and the wall-clock stamps of what it
//! shows or records.

use crate::failure::{Failure, fail1};
use crate::ipc::{self, ConnectError, Ipc, Mode, RunInfo};
use crate::topics::Namespace;
use anyhow::anyhow;

/// The JSON schema of a topic's samples (or of a frame's header), as
/// `record` and `view` give it (one definition for both; the samples
/// themselves are their serde JSON).
pub fn schema_of<T: schemars::JsonSchema>() -> Vec<u8> {
    serde_json::to_vec(&schemars::schema_for!(T)).unwrap_or_default()
}

/// The node of a tool: `<namespace>/<tool>-<pid>`. Its readers are
/// periodic (`ReaderWake::Periodic`): a tool needs no wake-up per sample,
/// and the pipeline's publishers then notify one listener fewer.
pub fn attach(ns: &Namespace, tool: &str) -> Result<Ipc, Failure> {
    let mut ipc = Ipc::new(
        ns,
        &format!("{tool}-{}", std::process::id()),
        Mode::RealTime,
        1024,
    )
    .map_err(fail1)?;
    ipc.set_reader_wake(ipc::ReaderWake::Periodic);
    Ok(ipc)
}

/// When a tool's `--wait-s` runs out, from now: a number of seconds from
/// 0 to 1e9, else bad input (an infinite or huge one would overflow the
/// clock).
pub fn deadline(wait_s: f64) -> Result<std::time::Instant, Failure> {
    if !(0.0..1e9).contains(&wait_s) {
        return Err(Failure::usage(anyhow!(
            "--wait-s must be a number of seconds from 0 to 1e9, not {wait_s}"
        )));
    }
    Ok(std::time::Instant::now() + std::time::Duration::from_secs_f64(wait_s))
}

/// A tool's node (`attach`) once the pipeline of `ns` runs, with the run's
/// facts, waiting for it until `until` (`view`, `ros2`).
pub fn attach_run(
    ns: &Namespace,
    tool: &str,
    until: std::time::Instant,
) -> Result<(Ipc, Option<RunInfo>), Failure> {
    let ipc = attach(ns, tool)?;
    loop {
        let waiting = std::time::Instant::now() < until && ipc::pending_signal().is_none();
        match ipc.run_info() {
            // The facts come first (a launcher holds them from the start);
            // then every topic of the run, once its stage has started.
            Ok(info) if !waiting || every_topic_is_there(&ipc, info.as_ref()) => {
                return Ok((ipc, info));
            }
            Ok(_) => {}
            Err(ConnectError::NotRunning { .. }) if waiting => {}
            Err(e) => return Err(not_running(e, ns)),
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

/// Whether every topic of the run that `info` describes exists.
fn every_topic_is_there(ipc: &Ipc, info: Option<&RunInfo>) -> bool {
    let pipeline = crate::graph::Pipeline::of_facts(info);
    let frame = pipeline.camera.then_some(crate::topics::FRAME);
    pipeline
        .topics()
        .chain(frame)
        .all(|t| ipc.has_topic(t).unwrap_or(true))
}

/// Connects a tool's reader: a lossless one (`Some(wait)`) to its topic's
/// publisher, waiting for it at most `wait`, before the run starts (iceoryx2
/// drops what a publisher sends to a reader it is not connected with yet,
/// and a lock-step launcher waiting for tools starts once they read); a
/// lossy one to whatever publishers there are.
pub fn connect_reader<P: ipc::Payload>(
    inbox: &ipc::Inbox<P>,
    lossless: Option<std::time::Duration>,
) -> Result<(), Failure> {
    let Some(wait) = lossless else {
        return inbox.connect().map_err(fail1);
    };
    inbox.await_publisher(wait).map_err(|e| match e {
        ConnectError::NotRunning { service } => fail1(anyhow!(
            "{service} had no publisher within {:.1} s: a lossless reader connects to every topic's publisher before the run starts (is a stage still starting, or --external and not started?)",
            wait.as_secs_f64()
        )),
        e => fail1(e),
    })
}

/// The error of a tool that found no pipeline to attach to (other errors unchanged).
pub fn not_running(e: ConnectError, ns: &Namespace) -> Failure {
    match e {
        ConnectError::NotRunning { .. } => no_pipeline(ns),
        e => fail1(e),
    }
}

/// Refuses (bad input) a topic that the pipeline running under `ns` does
/// not have, e.g. `measured` or `frame` of a run without a camera: "no
/// pipeline is running" would be false. Without the run's facts (none
/// yet, or no pipeline) it lets the tool go on to its own error.
pub fn check_topic_in_run(ipc: &Ipc, ns: &Namespace, topic: &str) -> Result<(), Failure> {
    let Ok(Some(info)) = ipc.run_info() else {
        return Ok(());
    };
    let run = crate::graph::Pipeline::of_run(&info);
    let known = crate::topics::ALL.contains(&topic) || topic == crate::topics::FRAME;
    // An unknown name is the caller's own error (it names every topic).
    if !known || run.rows().any(|r| run.writes(r).any(|w| w == topic)) {
        return Ok(());
    }
    let have: Vec<&str> = run.topics().collect();
    Err(crate::failure::Failure::usage(anyhow!(
        "the pipeline under {ns} has no topic {topic:?}{}; its topics are {}",
        match info.camera {
            false =>
                " (it runs without a camera: the camera's topics come with a [camera] in its scenario)",
            true => "",
        },
        have.join(", ")
    )))
}

/// The error of a tool that found no pipeline under `ns`.
pub fn no_pipeline(ns: &Namespace) -> Failure {
    fail1(anyhow!(
        "no pipeline is running under namespace {ns} in domain {} (see `anticipate domain`)",
        ipc::domain()
    ))
}

/// How `record` stamps its MCAP messages: Unix-epoch nanoseconds, so that
/// viewers' timelines show when the run happened (the samples' own headers
/// keep their CLOCK_MONOTONIC stamps). Real time: `log_time` is the wall
/// clock at the recorder's start plus the monotonic time since then at which
/// the sample was received. Lock-step: the tick's time from the run's start,
/// `start + tick / rate_hz`. `publish_time` is the sample's `published_ns`
/// on the same wall clock.
pub struct Stamps {
    /// Unix time minus CLOCK_MONOTONIC, ns.
    unix_minus_mono: i128,
    /// Lock-step: the period, ns.
    tick_ns: Option<u64>,
    /// Lock-step: the Unix time of tick 0, from the first sample.
    start: std::cell::Cell<Option<u64>>,
}

impl Stamps {
    /// The stamps of a recording (or a live view) of the run `info` that starts now.
    pub fn new(info: Option<&RunInfo>) -> Self {
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i128);
        let mono = i128::from(crate::clock::now_ns());
        let lockstep = info.filter(|i| i.mode == anticipate_model::output::RunMode::LockStep);
        Self {
            unix_minus_mono: wall - mono,
            tick_ns: lockstep.map(|i| (1e9 / i.rate_hz).round() as u64),
            start: std::cell::Cell::new(None),
        }
    }

    /// Unix time less CLOCK_MONOTONIC, ns.
    pub fn unix_minus_mono(&self) -> i128 {
        self.unix_minus_mono
    }

    /// A CLOCK_MONOTONIC time as Unix-epoch ns.
    pub fn unix(&self, mono_ns: u64) -> u64 {
        u64::try_from(i128::from(mono_ns) + self.unix_minus_mono).unwrap_or(0)
    }

    /// The `log_time` of a sample with header `h`, received at `received_ns`.
    pub fn log_time(&self, h: &crate::samples::Header, received_ns: u64) -> u64 {
        let Some(tick_ns) = self.tick_ns else {
            return self.unix(received_ns);
        };
        let start = match self.start.get() {
            Some(s) => s,
            None => {
                // x(k) was published at `origin_ns`: tick 0 k periods before.
                let s = self.unix(h.origin_ns).saturating_sub(h.tick * tick_ns);
                self.start.set(Some(s));
                s
            }
        };
        start + h.tick * tick_ns
    }
}

/// The cargo profile the running process `pid` was built with, read from
/// its binary (`anticipate_model::build_info`); None when it says none (not
/// ours, or older) or cannot be read. The file is read in pieces.
pub fn build_profile_of(pid: u32) -> Option<String> {
    use std::io::Read;
    let mut f = std::fs::File::open(format!("/proc/{pid}/exe")).ok()?;
    let mut buf = vec![0u8; 4 << 20];
    // What a piece's end keeps for the next: more than a needle and a name.
    const KEEP: usize = 64;
    let mut have = 0;
    loop {
        let n = f.read(&mut buf[have..]).ok()?;
        if n == 0 {
            return None;
        }
        have += n;
        if let Some(p) = anticipate_model::build_info::profile_in(&buf[..have]) {
            return Some(p.to_owned());
        }
        let keep = have.min(KEEP);
        buf.copy_within(have - keep..have, 0);
        have = keep;
    }
}

/// The cargo profile of each process of `pids` (by name), `unknown` where
/// its binary says none.
pub fn build_profiles(
    pids: &std::collections::BTreeMap<String, u32>,
) -> std::collections::BTreeMap<String, String> {
    pids.iter()
        .map(|(n, p)| {
            (
                n.clone(),
                build_profile_of(*p).unwrap_or_else(|| "unknown".to_owned()),
            )
        })
        .collect()
}

/// The profiles of the processes `pids` (by name) other than `release`,
/// or of those whose build is not known, as one clause for a person:
/// `the launch build (world-simulator, ...)`; None when every one is
/// release.
pub fn not_release(profiles: &std::collections::BTreeMap<String, String>) -> Option<String> {
    let mut by: std::collections::BTreeMap<&str, Vec<&str>> = Default::default();
    for (name, p) in profiles {
        if !anticipate_model::build_info::is_release(p) {
            by.entry(p.as_str()).or_default().push(name.as_str());
        }
    }
    let said: Vec<String> = by
        .iter()
        .map(|(p, names)| format!("the {p} build ({})", names.join(", ")))
        .collect();
    (!said.is_empty()).then(|| said.join(" and "))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unix_now() -> u64 {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64)
    }

    #[test]
    fn realtime_recordings_are_stamped_with_the_wall_clock_of_reception() {
        let stamps = Stamps::new(None);
        let h = crate::samples::Header::new(7, 0, 0, 0);
        let t = stamps.log_time(&h, crate::clock::now_ns());
        let now = unix_now();
        assert!(
            now.abs_diff(t) < 1_000_000_000,
            "{t} vs the wall clock {now}"
        );
    }

    #[test]
    fn lockstep_recordings_are_stamped_with_the_ticks_time_from_the_start() {
        let info = RunInfo {
            rate_hz: 100.0,
            delay_ticks: 65,
            ticks: 10_000,
            mode: anticipate_model::output::RunMode::LockStep,
            anticipation: true,
            threshold: 3.0,
            method: "paper".to_owned(),
            camera: false,
            metres_per_pixel: None,
            ground_truth: true,
        };
        let stamps = Stamps::new(Some(&info));
        let origin = crate::clock::now_ns();
        // The first sample seen is of tick 5: tick 0 was 50 ms before it.
        let first = stamps.log_time(&crate::samples::Header::new(5, origin, 0, 0), 0);
        let later = stamps.log_time(&crate::samples::Header::new(9, 0, 0, 0), 0);
        assert_eq!(later - first, 40_000_000);
        assert_eq!(first, stamps.unix(origin));
    }
}
