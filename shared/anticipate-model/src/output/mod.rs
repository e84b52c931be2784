//! The output files every run mode writes, `summary.json` and `trace.csv`: a
//! public contract, documented in docs/guide.md. Floats are written in their
//! shortest round-trip form, so traces of two runs compare byte for byte.

mod absent;
mod files;
mod misses;
mod trace;

pub use files::{check_out_dir, write_atomic, write_run, write_timing};
pub use misses::{MissCauses, MissClassifier};
pub use trace::{TRACE_HEADER, TraceError, TraceRow, TraceWriter, read_trace, write_trace};

use serde::{Deserialize, Serialize};
use std::io;
use std::path::Path;

/// One detected event boundary.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EventRecord {
    /// Tick of the detection.
    pub tick: u64,
    /// Its time, s.
    pub t_s: f64,
    /// b at the detection.
    pub b: f64,
    /// On frames from a bag: the `header.stamp` of the image of its tick
    /// (ns, the bag's clock); absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stamp_ns: Option<u64>,
}

/// One true change of plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChangeRecord {
    /// First tick on the new plane.
    pub tick: u64,
    /// Its time, s.
    pub t_s: f64,
}

/// One restart of a crashed service (`anticipate launch --restart`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RestartRecord {
    /// The service.
    pub service: String,
    /// How it ended, e.g. "was killed by signal 9 (SIGKILL)".
    pub cause: String,
    /// The newest tick the collector had of its output when it died.
    pub died_at_tick: Option<u64>,
    /// The tick of the checkpoint it resumed from (none: from the start).
    pub resumed_from_tick: Option<u64>,
    /// From noticing the crash until the restarted service's first new
    /// output reached the collector, ms (none: it never did).
    pub recovery_ms: Option<f64>,
}

/// The method of summaries written before it was recorded.
fn paper_method() -> String {
    "paper".to_owned()
}

/// How a run was made: the `mode` of `summary.json` and of the run facts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum RunMode {
    /// `anticipate simulate`: the reference loop in one process.
    #[serde(rename = "in-process")]
    InProcess,
    /// The five processes in deterministic lock-step.
    #[serde(rename = "lockstep")]
    LockStep,
    /// The five processes on the wall clock.
    #[serde(rename = "realtime")]
    RealTime,
}

impl RunMode {
    /// The pipeline's mode: lock-step or real time.
    pub fn pipeline(lockstep: bool) -> Self {
        if lockstep {
            Self::LockStep
        } else {
            Self::RealTime
        }
    }

    /// The name written in the files: `in-process`, `lockstep` or `realtime`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::InProcess => "in-process",
            Self::LockStep => "lockstep",
            Self::RealTime => "realtime",
        }
    }
}

impl std::fmt::Display for RunMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for RunMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [Self::InProcess, Self::LockStep, Self::RealTime]
            .into_iter()
            .find(|m| m.as_str() == s)
            .ok_or_else(|| format!("unknown run mode {s:?}"))
    }
}

/// `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// `in-process`, `lockstep` or `realtime`.
    pub mode: RunMode,
    /// Ticks in the run.
    pub ticks: u64,
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    /// Perception delay d, ticks.
    pub delay_ticks: u64,
    /// Whether the controller was fed the anticipated state.
    pub anticipation: bool,
    /// Detected event boundaries.
    pub events: Vec<EventRecord>,
    /// Whether the run has a ground truth (a simulated world); absent
    /// (true) but for a run on frames from outside (`[source]`), whose
    /// summary then has no truth_changes, theta_final or tracking figures.
    #[serde(default = "absent::yes", skip_serializing_if = "absent::is_true")]
    pub ground_truth: bool,
    /// True changes of plane.
    #[serde(default)]
    pub truth_changes: Vec<ChangeRecord>,
    /// alpha at the last tick, m/s^2.
    pub alpha_final: [f64; 2],
    /// theta at the last tick, m/s^2 (NaN, and absent, without ground truth).
    #[serde(default = "absent::nan2", skip_serializing_if = "absent::any_nan")]
    pub theta_final: [f64; 2],
    /// RMS over the run of the ball's image position |x_pos|, m (NaN, and
    /// absent, without ground truth).
    #[serde(default = "absent::nan", skip_serializing_if = "absent::f64_nan")]
    pub tracking_rms_m: f64,
    /// Max of |x_pos| over the run, m (NaN, and absent, without ground truth).
    #[serde(default = "absent::nan", skip_serializing_if = "absent::f64_nan")]
    pub tracking_max_m: f64,
    /// Ticks where the world did not have u(k) by its deadline (real time only).
    #[serde(default)]
    pub deadline_misses: u64,
    /// Why: they add up to `deadline_misses`.
    #[serde(default)]
    pub deadline_miss_causes: MissCauses,
    /// The longest the host kept the world from running on time, ms (real
    /// time; the world's lateness at its worst tick).
    #[serde(default)]
    pub longest_world_stall_ms: f64,
    /// The level of b above which the detector fires (b_event for `paper`;
    /// for `chi2` and `peak-ratio` the one their false-alarm rate implies).
    #[serde(default)]
    pub detector_threshold: f64,
    /// The detector's method (`[detector] method`).
    #[serde(default = "paper_method")]
    pub detector_method: String,
    /// Samples the collector missed (sequence gaps over all topics; 0 in lock-step).
    #[serde(default)]
    pub samples_lost: u64,
    /// Ticks whose row could not be completed (left out of trace.csv).
    #[serde(default)]
    pub rows_incomplete: u64,
    /// Ticks at which a stage rejected a non-finite input and held its output.
    #[serde(default)]
    pub inputs_rejected: u64,
    /// Real time: ticks whose input had not come when the next one did (a
    /// source's tick missed), the stages holding their output; not a fault.
    #[serde(default)]
    pub inputs_missing: u64,
    /// Services restarted after a crash (`--restart`), in order.
    #[serde(default)]
    pub restarts: Vec<RestartRecord>,
    /// Samples not believed, by the reader that refused them (`collector`:
    /// the launcher's, `bridge`: what the link brought) and the reason
    /// (`beyond_run`, `too_far_ahead`, `not_next` for a tick; the bridge
    /// also `type`, `origin`, `value`); absent when nothing was refused.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub samples_refused:
        std::collections::BTreeMap<String, std::collections::BTreeMap<String, u64>>,
    /// With a remote stage (`--remote`): what the launcher's bridge carried
    /// (its end line); absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link: Option<LinkCounts>,
    /// With `[camera]`: what the tracker made of the frames; absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraCounts>,
    /// With `--rt-priority`, `--cpus` or `--lock-memory`: what each process
    /// (the five services and the launcher) really ran with.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub realtime: std::collections::BTreeMap<String, RtSettings>,
    /// The cargo profile of the binary that wrote this summary (the
    /// launcher's, whose folder the services are spawned from; `simulate`'s):
    /// `release`, `launch` or `dev` (`build_info.rs`). Only `release`'s
    /// timings are the project's figures. Absent in summaries written before.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub build_profile: Option<String>,
}

/// What the tracker made of the camera's frames.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraCounts {
    /// Frames tracked.
    pub frames: u64,
    /// Frames in which the ball was not found (the state extrapolated).
    pub ball_not_found: u64,
    /// RMS over the frames of the tracked image position's distance from
    /// the true one, m (NaN, and absent, without ground truth).
    #[serde(default = "absent::nan", skip_serializing_if = "absent::f64_nan")]
    pub position_error_rms_m: f64,
    /// Its maximum, m (NaN, and absent, without ground truth).
    #[serde(default = "absent::nan", skip_serializing_if = "absent::f64_nan")]
    pub position_error_max_m: f64,
    /// Times the ball was lost: runs of frames without it.
    #[serde(default)]
    pub losses: u64,
    /// Times it was found again after such a run (one less than `losses`
    /// when the run ended without it).
    #[serde(default)]
    pub reacquisitions: u64,
    /// The longest run of frames without the ball.
    #[serde(default)]
    pub longest_loss_frames: u64,
}

/// What the launcher's bridge carried to and from the other host.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LinkCounts {
    /// Samples put on the link.
    pub sent: u64,
    /// Puts that failed.
    pub failed: u64,
    /// Samples not put because the link was behind (real time: more than
    /// the window on the way to the slowest receiver).
    pub dropped: u64,
    /// Tools' copies (lock-step: a topic neither a stage nor the collector
    /// over there reads) not put because the window was full: by design, a
    /// tool's copy never holds up the run.
    #[serde(default)]
    pub tools_dropped: u64,
    /// Samples taken from the link.
    pub received: u64,
    /// Gaps in the other side's sequence numbers: lost on the way here.
    pub lost: u64,
}

/// The scheduling and memory settings a process ran with, as the kernel
/// reports them (/proc/PID/stat and status).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RtSettings {
    /// `SCHED_FIFO`, `SCHED_OTHER`, ...
    pub policy: String,
    /// The real-time priority (0 under SCHED_OTHER).
    pub priority: u64,
    /// The CPUs it may run on (`Cpus_allowed_list`).
    pub cpus: String,
    /// Memory locked in RAM, KiB (`VmLck`).
    pub locked_kb: u64,
}

/// Builds a `Summary` row by row, in O(1) memory but for the events and
/// the changes (a long run need not keep its rows).
#[derive(Debug, Clone)]
pub struct SummaryBuilder {
    summary: Summary,
    prev_segment: Option<usize>,
    sum_sq: f64,
}

impl SummaryBuilder {
    /// An empty summary of a run of `scenario` in `mode`.
    pub fn new(mode: RunMode, scenario: &crate::Scenario) -> Self {
        let summary = Summary {
            mode,
            ticks: 0,
            rate_hz: scenario.time.rate_hz,
            delay_ticks: scenario.perception.delay_ticks,
            anticipation: scenario.controller.anticipation,
            events: Vec::new(),
            ground_truth: scenario.source.is_none(),
            truth_changes: Vec::new(),
            alpha_final: [0.0; 2],
            theta_final: [0.0; 2],
            tracking_rms_m: 0.0,
            tracking_max_m: 0.0,
            deadline_misses: 0,
            deadline_miss_causes: MissCauses::default(),
            longest_world_stall_ms: 0.0,
            detector_threshold: scenario.detector_params().b_threshold(),
            detector_method: scenario.detector.method.name().to_owned(),
            samples_lost: 0,
            rows_incomplete: 0,
            inputs_rejected: 0,
            inputs_missing: 0,
            restarts: Vec::new(),
            samples_refused: Default::default(),
            link: None,
            camera: None,
            realtime: Default::default(),
            build_profile: Some(crate::build_info::PROFILE.to_owned()),
        };
        Self {
            summary,
            prev_segment: None,
            sum_sq: 0.0,
        }
    }

    /// With `[camera]`: what the tracker made of the frames.
    pub fn camera(&mut self, counts: Option<CameraCounts>) {
        self.summary.camera = counts;
    }

    /// What each process ran with (`--rt-priority`, `--cpus`, `--lock-memory`).
    pub fn realtime(&mut self, seen: std::collections::BTreeMap<String, RtSettings>) {
        self.summary.realtime = seen;
    }

    /// Takes one row (in tick order).
    pub fn push(&mut self, r: &TraceRow) {
        let s = &mut self.summary;
        if r.event {
            s.events.push(EventRecord {
                tick: r.tick,
                t_s: r.t_s,
                b: r.b,
                stamp_ns: None,
            });
        }
        s.alpha_final = [r.alpha[0], r.alpha[1]];
        s.ticks += 1;
        if !s.ground_truth {
            return;
        }
        if self.prev_segment.is_some_and(|p| p != r.segment) {
            s.truth_changes.push(ChangeRecord {
                tick: r.tick,
                t_s: r.t_s,
            });
        }
        self.prev_segment = Some(r.segment);
        let pos = (r.x[2] * r.x[2] + r.x[3] * r.x[3]).sqrt();
        self.sum_sq += pos.powi(2);
        s.tracking_max_m = s.tracking_max_m.max(pos);
        s.theta_final = [r.theta[0], r.theta[1]];
    }

    /// The summary of the rows pushed so far.
    pub fn finish(mut self) -> Summary {
        let s = &mut self.summary;
        s.tracking_rms_m = (self.sum_sq / s.ticks.max(1) as f64).sqrt();
        match s.ground_truth {
            true => self.summary,
            false => self.summary.without_truth(),
        }
    }
}

impl Summary {
    /// This summary of a run without ground truth (frames from outside):
    /// no true changes, no theta, no tracking figures, none of the
    /// camera's position errors.
    pub fn without_truth(mut self) -> Self {
        self.ground_truth = false;
        self.truth_changes.clear();
        self.theta_final = [f64::NAN; 2];
        (self.tracking_rms_m, self.tracking_max_m) = (f64::NAN, f64::NAN);
        if let Some(c) = &mut self.camera {
            (c.position_error_rms_m, c.position_error_max_m) = (f64::NAN, f64::NAN);
        }
        self
    }

    /// The summary of a run of `scenario` from its rows.
    pub fn from_rows(mode: RunMode, scenario: &crate::Scenario, rows: &[TraceRow]) -> Self {
        let mut b = SummaryBuilder::new(mode, scenario);
        for r in rows {
            b.push(r);
        }
        b.finish()
    }

    /// A few lines for a person: events against the true changes, alpha against theta.
    pub fn human(&self) -> String {
        let mut s = String::new();
        let changes: Vec<String> = self
            .truth_changes
            .iter()
            .map(|c| format!("{:.2} s", c.t_s))
            .collect();
        let events: Vec<String> = self
            .events
            .iter()
            .map(|e| format!("{:.2} s", e.t_s))
            .collect();
        s.push_str(&format!(
            "{} run: {} ticks at {} Hz, perception delay {} ticks ({:.2} s), anticipation {}\n",
            self.mode,
            self.ticks,
            self.rate_hz,
            self.delay_ticks,
            self.delay_ticks as f64 / self.rate_hz,
            if self.anticipation { "on" } else { "off" }
        ));
        if !self.ground_truth {
            s.push_str(
                "no ground truth: the frames came from outside (a bag or a live camera), nothing to score against\n",
            );
        } else {
            s.push_str(&format!(
                "true changes of plane: [{}]\n",
                changes.join(", ")
            ));
        }
        s.push_str(&format!("events detected:       [{}]\n", events.join(", ")));
        for c in &self.truth_changes {
            let next = self.events.iter().find(|e| e.tick >= c.tick);
            match next {
                Some(e) => s.push_str(&format!(
                    "  change at {:.2} s: detected {} ticks later ({} beyond the perception delay)\n",
                    c.t_s,
                    e.tick - c.tick,
                    e.tick as i64 - c.tick as i64 - self.delay_ticks as i64
                )),
                None => s.push_str(&format!("  change at {:.2} s: not detected\n", c.t_s)),
            }
        }
        if !self.ground_truth {
            s.push_str(&format!(
                "alpha final: [{:.6}, {:.6}]\n",
                self.alpha_final[0], self.alpha_final[1]
            ));
        }
        if self.ground_truth {
            s.push_str(&format!(
                "alpha final: [{:.6}, {:.6}]  theta: [{:.6}, {:.6}]  |alpha - theta| = {:.2e}\n",
                self.alpha_final[0],
                self.alpha_final[1],
                self.theta_final[0],
                self.theta_final[1],
                ((self.alpha_final[0] - self.theta_final[0]).powi(2)
                    + (self.alpha_final[1] - self.theta_final[1]).powi(2))
                .sqrt()
            ));
            s.push_str(&format!(
                "ball in the image: RMS {:.4} m, max {:.4} m from the centre\n",
                self.tracking_rms_m, self.tracking_max_m
            ));
        }
        if let Some(c) = &self.camera {
            s.push_str(&format!(
                "camera: {} frames, ball not found in {}",
                c.frames, c.ball_not_found
            ));
            if c.losses > 0 {
                s.push_str(&format!(
                    " ({:.2} s without it: lost {} times, found again {}, the longest {:.2} s)",
                    c.ball_not_found as f64 / self.rate_hz,
                    c.losses,
                    c.reacquisitions,
                    c.longest_loss_frames as f64 / self.rate_hz
                ));
            }
            s.push_str(&match self.ground_truth {
                true => format!(
                    "; tracked position off by RMS {:.4} m, max {:.4} m\n",
                    c.position_error_rms_m, c.position_error_max_m
                ),
                false => "\n".to_owned(),
            });
        }
        if self.mode == RunMode::RealTime {
            let c = self.deadline_miss_causes;
            s.push_str(&match self.deadline_misses {
                0 => "deadline misses: 0\n".to_owned(),
                n => format!(
                    "{n} deadline {}: {} while the host did not run the world on time (longest stall {:.0} ms), {} late {}\n",
                    if n == 1 { "miss" } else { "misses" },
                    c.world_late,
                    self.longest_world_stall_ms,
                    c.control_late,
                    if c.control_late == 1 { "control" } else { "controls" }
                ),
            });
            if c.frame_late + c.frame_refused > 0 {
                s.push_str(&format!(
                    "  of which the camera's: {} ticks without a frame within 1.5 periods, {} with a frame refused\n",
                    c.frame_late, c.frame_refused
                ));
            }
        }
        if self.inputs_rejected > 0 {
            s.push_str(&format!(
                "FAULT: {} ticks had a non-finite input that a stage rejected (it held its last good output)\n",
                self.inputs_rejected
            ));
        }
        if self.inputs_missing > 0 {
            s.push_str(&format!(
                "{} ticks without their input in time (a source's tick missed): the stages held their last good output\n",
                self.inputs_missing
            ));
        }
        for r in &self.restarts {
            let at =
                |t: Option<u64>| t.map_or_else(|| "the start".to_owned(), |t| format!("tick {t}"));
            s.push_str(&format!(
                "RESTART: {} {} at {}; resumed from the checkpoint of {}; {}\n",
                r.service,
                r.cause,
                at(r.died_at_tick),
                at(r.resumed_from_tick),
                match r.recovery_ms {
                    Some(ms) => format!("its output was back after {ms:.0} ms"),
                    None => "its output never came back".to_owned(),
                }
            ));
        }
        s
    }
}

/// A run's facts: what a tool needs to know of a run it attaches to or
/// reads back. The launcher publishes them with the `drive` topic, `record`
/// writes them as MCAP metadata (docs/topics.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    /// Perception delay, ticks.
    pub delay_ticks: u64,
    /// Ticks in the run.
    pub ticks: u64,
    /// `realtime` or `lockstep`.
    pub mode: RunMode,
    /// Whether the controller is fed y (true) or y* (false).
    pub anticipation: bool,
    /// The level of b above which the detector fires (b_event for `paper`).
    pub threshold: f64,
    /// The detector's method (`[detector] method`, e.g. `paper`).
    pub method: String,
    /// Whether the scenario has a `[camera]`: the pipeline then has the
    /// `frame` and `measured` topics and `ball-tracker` (`graph::Pipeline`).
    pub camera: bool,
    /// The camera's metres a pixel (`[camera] metres_per_pixel`), for a tool
    /// that places a position in a frame; None without a camera.
    pub metres_per_pixel: Option<f64>,
    /// Whether the world is simulated (`world-simulator`: `drive` and
    /// `truth` exist); false for a run on recorded or live frames
    /// (`[source]`), which has no ground truth.
    pub ground_truth: bool,
}

/// `anticipate.camera`'s mark of a camera without ground truth.
const RECORDED: &str = "recorded:";

impl RunInfo {
    /// The run's facts as key-value pairs (`anticipate.rate_hz`, ...), as
    /// iceoryx2 attributes and MCAP metadata carry them.
    /// At most 8: iceoryx2 0.10 keeps 8 attributes a service.
    pub fn pairs(&self) -> [(&'static str, String); 8] {
        [
            ("anticipate.rate_hz", format!("{:?}", self.rate_hz)),
            ("anticipate.delay_ticks", self.delay_ticks.to_string()),
            ("anticipate.ticks", self.ticks.to_string()),
            ("anticipate.mode", self.mode.to_string()),
            ("anticipate.anticipation", self.anticipation.to_string()),
            ("anticipate.threshold", format!("{:?}", self.threshold)),
            ("anticipate.method", self.method.clone()),
            // With the camera its metres a pixel (`true` in recordings made
            // before the scale was written), else `false`; `recorded:` in
            // front for a camera whose frames come from outside (no truth).
            (
                "anticipate.camera",
                match (self.camera, self.metres_per_pixel) {
                    (false, _) => "false".to_owned(),
                    (true, None) => "true".to_owned(),
                    (true, Some(m)) if self.ground_truth => format!("{m:?}"),
                    (true, Some(m)) => format!("{RECORDED}{m:?}"),
                },
            ),
        ]
    }

    /// Why these facts cannot be a run's (they come from outside: a
    /// recording, a launcher on another host, a topic's attributes): a
    /// rate and a length a scenario could have, and a delay within the
    /// scenarios' bound, by which every reader's buffer is sized
    /// (`reference::lockstep_window`).
    pub fn check(&self) -> Result<(), String> {
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 1e6) {
            return Err(format!(
                "anticipate.rate_hz = {:?} is not a rate (above 0, at most 1e6 Hz)",
                self.rate_hz
            ));
        }
        if !(1..=1_000_000_000_000).contains(&self.ticks) {
            return Err(format!(
                "anticipate.ticks = {} is not between 1 and 1e12",
                self.ticks
            ));
        }
        if self.delay_ticks > crate::scenario::MAX_DELAY_TICKS {
            return Err(format!(
                "anticipate.delay_ticks = {} is more than {}",
                self.delay_ticks,
                crate::scenario::MAX_DELAY_TICKS
            ));
        }
        if self.threshold.is_nan() {
            return Err("anticipate.threshold is not a number".into());
        }
        Ok(())
    }

    /// Reads the pairs back (`check` says whether they can be a run's).
    pub fn from_pairs(get: impl Fn(&str) -> Option<String>) -> Option<Self> {
        Some(Self {
            rate_hz: get("anticipate.rate_hz")?.parse().ok()?,
            delay_ticks: get("anticipate.delay_ticks")?.parse().ok()?,
            ticks: get("anticipate.ticks")?.parse().ok()?,
            mode: get("anticipate.mode")?.parse().ok()?,
            anticipation: get("anticipate.anticipation")?.parse().ok()?,
            threshold: get("anticipate.threshold")?.parse().ok()?,
            // Recordings made before the method was recorded used the report's rule.
            method: get("anticipate.method").unwrap_or_else(|| "paper".to_owned()),
            // Recordings made before the camera had none.
            camera: get("anticipate.camera").is_some_and(|c| c != "false"),
            metres_per_pixel: get("anticipate.camera")
                .and_then(|m| m.trim_start_matches(RECORDED).parse().ok())
                .filter(|m: &f64| m.is_finite() && *m > 0.0),
            ground_truth: !get("anticipate.camera").is_some_and(|c| c.starts_with(RECORDED)),
        })
    }
}

/// The temporary name `write_atomic` writes `path` under.
fn partial_of(path: &Path) -> std::path::PathBuf {
    path.with_extension("partial")
}

/// `e`, with the file it is about in front of its message (the kind kept).
fn naming(path: &Path, e: io::Error) -> io::Error {
    io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Params, State};

    #[test]
    fn misses_after_a_stall_of_the_world_are_the_hosts_and_others_late_controls() {
        let p = 10_000_000; // 100 Hz
        let mut m = MissClassifier::new(100.0);
        for k in 0..10u64 {
            m.drive(k, 5_000 + k * p + 200_000, false);
        }
        // A late control with the world on time.
        m.drive(10, 5_000 + 10 * p + 300_000, true);
        // The host stalls the world for 77 ms before tick 11; it then
        // catches up tick by tick, each without its control.
        for k in 11..19u64 {
            m.drive(k, 5_000 + 11 * p + 77_000_000 + (k - 11) * 20_000, k > 11);
        }
        assert_eq!(m.causes.control_late, 1);
        assert_eq!(m.causes.world_late, 7);
        assert_eq!(m.misses(), 8);
        assert_eq!(m.longest_stall_ns, 77_000_000 - 200_000);
    }

    #[test]
    fn run_facts_no_run_could_have_are_refused_naming_the_key() {
        let good = RunInfo {
            rate_hz: 100.0,
            delay_ticks: 65,
            ticks: 10_000,
            mode: RunMode::LockStep,
            anticipation: true,
            threshold: 3.0,
            method: "paper".into(),
            camera: false,
            metres_per_pixel: None,
            ground_truth: true,
        };
        assert_eq!(good.check(), Ok(()));
        let bad = |f: &dyn Fn(&mut RunInfo), key: &str| {
            let mut i = good.clone();
            f(&mut i);
            let e = i.check().err().unwrap_or_default();
            assert!(e.starts_with(key), "{key}: {e}");
        };
        bad(&|i| i.rate_hz = f64::NAN, "anticipate.rate_hz");
        bad(&|i| i.rate_hz = -1.0, "anticipate.rate_hz");
        bad(&|i| i.ticks = 0, "anticipate.ticks");
        bad(
            &|i| {
                i.ticks = u64::MAX / 4;
                i.delay_ticks = u64::MAX / 8;
            },
            "anticipate.ticks",
        );
        bad(
            &|i| {
                i.ticks = 1_000_000;
                i.delay_ticks = 500_000;
            },
            "anticipate.delay_ticks",
        );
        bad(&|i| i.threshold = f64::NAN, "anticipate.threshold");
    }

    #[test]
    fn trace_floats_read_back_bit_exactly() {
        let v = 0.1f64 + 0.2;
        let row = TraceRow {
            tick: 12,
            t_s: 0.12,
            x: State::new(v, -1e-300, 3.0, f64::MIN_POSITIVE),
            x_tau: State::zeros(),
            ystar: State::zeros(),
            alpha: Params::zeros(),
            y: State::zeros(),
            u: [1.5, -2.25],
            v: 1e-30,
            b: 0.0,
            event: true,
            theta: Params::new(-2.4525, -0.657),
            segment: 2,
        };
        let mut out = Vec::new();
        write_trace(&mut out, &[row]).ok();
        let text = String::from_utf8(out).unwrap_or_default();
        let line = text.lines().nth(1).unwrap_or_default();
        let fields: Vec<&str> = line.split(',').collect();
        assert_eq!(fields.len(), TRACE_HEADER.split(',').count());
        assert_eq!(fields[0], "12");
        assert_eq!(fields[2].parse::<f64>().map(f64::to_bits), Ok(v.to_bits()));
        assert_eq!(
            fields[3].parse::<f64>().map(f64::to_bits),
            Ok((-1e-300f64).to_bits())
        );
        assert_eq!(fields[24], "1");
        assert_eq!(fields[27], "2");
        assert_eq!(read_trace(&text), Ok(vec![row]));
    }
}
