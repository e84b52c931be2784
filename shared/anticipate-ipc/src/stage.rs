//! What every pipeline service shares: its command line, how it opens the
//! scenario and the namespace, and how it leaves. A service binary is this
//! plus one pure struct of `model` wired to its topics.

use crate::ipc::{self, ConnectError, Exit, Ipc, Mode, TransferError};
use crate::topics::Namespace;
use anticipate_model::scenario::{Scenario, ScenarioError};
use anticipate_model::{Control, State};
use std::fmt;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// How long a stage waits at start-up for the publishers of its inputs.
pub const STARTUP: Duration = Duration::from_secs(10);

/// The command line every service takes.
#[derive(Debug, Clone, clap::Args)]
pub struct StageArgs {
    /// Scenario file (TOML); default: the built-in report experiment.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Namespace prefix of every topic and node.
    #[arg(long, value_name = "NS", default_value = crate::topics::DEFAULT_NAMESPACE)]
    pub namespace: Namespace,
    /// Deterministic lock-step mode instead of real time.
    #[arg(long)]
    pub lockstep: bool,
    /// Feed the controller y* instead of y (overrides the scenario).
    #[arg(long)]
    pub no_anticipation: bool,
    /// Save this stage's state to FILE every `CHECKPOINT_EVERY` ticks
    /// (bincode), so that it can be restarted (`anticipate launch --restart`).
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// Start from the state in the --checkpoint file (a restart).
    #[arg(long, requires = "checkpoint")]
    pub resume: bool,
    /// Fault injection for tests: SIGKILL this process when it reaches tick N.
    #[arg(long, value_name = "N", hide = true)]
    pub crash_at_tick: Option<u64>,
}

/// Ticks between two checkpoints of a stage. It bounds what a restarted
/// stage must re-read, which the publishers' history (`replay_capacity`)
/// must cover together with a reader's buffer and a batch.
pub const CHECKPOINT_EVERY: u64 = 32;

/// What a lock-step publisher keeps for a restarted reader, in samples:
/// more than the reader's buffer, the ticks since its last checkpoint and
/// the largest batch together (see `ipc::Outbox::with_replay`).
pub fn replay_capacity(delay_ticks: u64) -> usize {
    4 * ipc::buffer_for_delay(delay_ticks)
}

/// Where `anticipate launch --restart` keeps the checkpoints of a namespace's
/// services: in memory (`/dev/shm/anticipate-<namespace>/`, private to the
/// user), since they guard against a process crash, not a machine crash,
/// and a file on disk costs ten times as much to replace (BENCHMARKS.md).
/// Falls back to the temporary folder where there is no /dev/shm.
pub fn checkpoint_dir(ns: &crate::topics::Namespace) -> PathBuf {
    let shm = std::path::Path::new("/dev/shm");
    let base = if shm.is_dir() {
        shm.to_path_buf()
    } else {
        std::env::temp_dir()
    };
    base.join(format!("anticipate-{}", ns.as_str()))
}

/// The file, beside the checkpoints, that the launcher keeps while it
/// restarts a stage; it holds the stage's name (see `ipc::Outbox::with_replay`).
pub const RESTART_MARKER: &str = "restarting";

/// The restart marker beside the checkpoint file `checkpoint`.
pub fn restart_marker(checkpoint: &std::path::Path) -> PathBuf {
    checkpoint.with_file_name(RESTART_MARKER)
}

/// The events of a restart: the launcher fires `RECONNECT` once a
/// restarted stage's ports exist; every stage then connects to the new
/// ports, replays to a returned reader and answers on `RECONNECTED` with
/// its index in `topics::SERVICES`; when the restarted stage's readers
/// have answered, the launcher fires `RESUME` and the restarted stage goes on.
pub const RECONNECT: &str = "restart/reconnect";
/// See `RECONNECT`.
pub const RECONNECTED: &str = "restart/reconnected";
/// See `RECONNECT`.
pub const RESUME: &str = "restart/resume";

/// Why a service stopped with an error.
#[derive(Debug)]
pub enum StageError {
    /// The scenario file is bad.
    Scenario(ScenarioError),
    /// The pipeline could not be joined.
    Connect(ConnectError),
    /// A sample could not be moved.
    Transfer(TransferError),
    /// A checkpoint could not be written or read.
    Checkpoint(CheckpointError),
}

impl fmt::Display for StageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Scenario(e) => e.fmt(f),
            Self::Connect(e) => e.fmt(f),
            Self::Transfer(e) => e.fmt(f),
            Self::Checkpoint(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for StageError {}

/// Why a checkpoint could not be written or read.
#[derive(Debug)]
pub struct CheckpointError {
    /// The checkpoint file.
    pub path: PathBuf,
    /// What went wrong.
    pub detail: String,
}

impl fmt::Display for CheckpointError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "checkpoint {}: {}", self.path.display(), self.detail)
    }
}

impl From<ScenarioError> for StageError {
    fn from(e: ScenarioError) -> Self {
        Self::Scenario(e)
    }
}
impl From<ConnectError> for StageError {
    fn from(e: ConnectError) -> Self {
        Self::Connect(e)
    }
}
impl From<CheckpointError> for StageError {
    fn from(e: CheckpointError) -> Self {
        Self::Checkpoint(e)
    }
}
impl From<TransferError> for StageError {
    fn from(e: TransferError) -> Self {
        Self::Transfer(e)
    }
}

impl StageError {
    /// The process exit code: 2 for bad input, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Scenario(_) => 2,
            _ => 1,
        }
    }
}

/// A service's scenario and its connection to the namespace.
pub struct Stage {
    /// The validated scenario.
    pub scenario: Scenario,
    /// The IPC connection.
    pub ipc: Ipc,
    /// The last tick of the run.
    pub last_tick: u64,
    /// With --checkpoint: the restart marker (lock-step publishers then keep
    /// history for a restarted reader).
    restart_marker: Option<PathBuf>,
}

impl Stage {
    /// Loads the scenario and creates the node `<namespace>/<process>`.
    pub fn open(args: &StageArgs, process: &str) -> Result<Self, StageError> {
        let mut scenario = match &args.scenario {
            Some(p) => Scenario::load(p)?,
            None => Scenario::paper(),
        };
        if args.no_anticipation {
            scenario.controller.anticipation = false;
        }
        let mode = if args.lockstep {
            Mode::LockStep
        } else {
            Mode::RealTime
        };
        let buffer = ipc::buffer_for_delay(scenario.perception.delay_ticks);
        let ipc = Ipc::new(&args.namespace, process, mode, buffer)?;
        let last_tick = scenario.ticks() - 1;
        let restart_marker = args.checkpoint.as_deref().map(restart_marker);
        Ok(Self {
            scenario,
            ipc,
            last_tick,
            restart_marker,
        })
    }

    /// The publisher of a topic; its last-tick sample is flagged `FLAG_LAST_TICK`.
    pub fn publish<T: crate::topics::Topic + iceoryx2::prelude::ZeroCopySend>(
        &self,
    ) -> Result<ipc::Outbox<T>, ConnectError> {
        let out = self.ipc.publish::<T>()?.with_last_tick(self.last_tick);
        Ok(match &self.restart_marker {
            Some(m) => out.with_replay(
                replay_capacity(self.scenario.perception.delay_ticks),
                m.clone(),
            ),
            None => out,
        })
    }

    /// Whether this is a real-time run.
    pub fn realtime(&self) -> bool {
        self.ipc.mode() == Mode::RealTime
    }
}

/// A stage's saved state: its own progress `P` (the pure structs and the
/// shell's bookkeeping) and where its ports stood.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Snapshot<P> {
    /// The tick the state is at (the first field: the launcher reads it
    /// alone to report where a restart resumes).
    pub tick: u64,
    /// Each output's next sequence number, in the stage's order.
    pub sent: Vec<u64>,
    /// Each input's position, in the stage's order.
    pub read: Vec<ipc::ReadPosition>,
    /// The stage's own state.
    pub progress: P,
}

/// Reads the tick of a checkpoint file without knowing its stage.
pub fn checkpoint_tick(path: &std::path::Path) -> Option<u64> {
    let bytes = std::fs::read(path).ok()?;
    bincode::serde::decode_from_slice::<u64, _>(&bytes, bincode::config::standard())
        .ok()
        .map(|(t, _)| t)
}

/// Saves a stage's state every `CHECKPOINT_EVERY` ticks (with
/// `--checkpoint`), reads it back on `--resume`, and plays the stage's
/// part in a restart (`RECONNECT`).
pub struct Checkpoints {
    process: &'static str,
    path: Option<PathBuf>,
    resume: bool,
    crash_at: Option<u64>,
    next_due: std::cell::Cell<u64>,
    index: usize,
    reconnect: Option<ipc::SignalInbox>,
    resume_signal: Option<ipc::SignalInbox>,
}

impl Checkpoints {
    /// The checkpoints of the stage `process` as its arguments ask. Call
    /// it before creating the stage's publishers (the launcher's restart
    /// events may follow right after).
    pub fn new(args: &StageArgs, stage: &Stage, process: &'static str) -> Result<Self, StageError> {
        let reconnect = match args.checkpoint {
            Some(_) => Some(stage.ipc.signal_listener(RECONNECT)?),
            None => None,
        };
        let resume_signal = match args.resume {
            true => Some(stage.ipc.signal_listener(RESUME)?),
            false => None,
        };
        Ok(Self {
            process,
            path: args.checkpoint.clone(),
            resume: args.resume,
            crash_at: args.crash_at_tick,
            next_due: std::cell::Cell::new(0),
            index: crate::topics::SERVICES
                .iter()
                .position(|s| *s == process)
                .unwrap_or(0),
            reconnect,
            resume_signal,
        })
    }

    /// On `--resume`: the saved progress, with the sequence numbers of
    /// `outputs` and the positions of `inputs` (in the order they were
    /// saved) restored. None if the stage crashed before its first
    /// checkpoint: it then starts from the beginning.
    pub fn resume<P: serde::de::DeserializeOwned>(
        &self,
        outputs: &mut [&mut dyn ipc::Output],
        inputs: &[&dyn ipc::Input],
    ) -> Result<Option<P>, StageError> {
        let Some(snap) = self.load::<P>()? else {
            return Ok(None);
        };
        eprintln!(
            "{}: resuming from the checkpoint of tick {}",
            self.process, snap.tick
        );
        for (o, seq) in outputs.iter_mut().zip(&snap.sent) {
            o.resume_seq(*seq);
        }
        for (i, pos) in inputs.iter().zip(&snap.read) {
            i.resume_at(*pos);
        }
        Ok(Some(snap.progress))
    }

    /// Saves `progress` at `tick` with where `outputs` and `inputs` stand,
    /// if a checkpoint is due.
    pub fn save_if_due<P: serde::Serialize>(
        &self,
        tick: u64,
        outputs: &[&dyn ipc::Output],
        inputs: &[&dyn ipc::Input],
        progress: &P,
    ) -> Result<(), StageError> {
        if !self.due(tick) {
            return Ok(());
        }
        self.save(&Snapshot {
            tick,
            sent: outputs.iter().map(|o| o.seq()).collect(),
            read: inputs.iter().map(|i| i.position()).collect(),
            progress,
        })
    }

    fn load<P: serde::de::DeserializeOwned>(&self) -> Result<Option<Snapshot<P>>, StageError> {
        let Some(path) = self.path.as_ref().filter(|_| self.resume) else {
            return Ok(None);
        };
        let err = |detail: String| CheckpointError {
            path: path.clone(),
            detail,
        };
        let bytes = match std::fs::read(path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(err(e.to_string()).into()),
        };
        let (snap, _): (Snapshot<P>, usize) =
            bincode::serde::decode_from_slice(&bytes, bincode::config::standard())
                .map_err(|e| err(format!("cannot decode: {e}")))?;
        self.next_due.set(snap.tick + CHECKPOINT_EVERY);
        Ok(Some(snap))
    }

    /// Whether a checkpoint is due at `tick` (and the crash test point).
    fn due(&self, tick: u64) -> bool {
        if self.crash_at.is_some_and(|c| tick >= c) {
            // Fault injection (hidden --crash-at-tick): die as a crash would.
            let _ = rustix::process::kill_process(
                rustix::process::getpid(),
                rustix::process::Signal::KILL,
            );
        }
        self.path.is_some() && tick >= self.next_due.get()
    }

    /// Writes the state (atomically: a crash while saving leaves the
    /// previous checkpoint).
    fn save<P: serde::Serialize>(&self, snap: &Snapshot<P>) -> Result<(), StageError> {
        let Some(path) = &self.path else {
            return Ok(());
        };
        let err = |detail: String| CheckpointError {
            path: path.clone(),
            detail,
        };
        let bytes = bincode::serde::encode_to_vec(snap, bincode::config::standard())
            .map_err(|e| err(format!("cannot encode: {e}")))?;
        anticipate_model::output::write_atomic(path, &bytes).map_err(|e| err(e.to_string()))?;
        self.next_due.set(snap.tick + CHECKPOINT_EVERY);
        Ok(())
    }

    /// On a restart of another stage (`RECONNECT`): connects `inputs` to the
    /// new ports, lets `outputs` replay to a returned reader, and answers.
    pub fn serve(
        &self,
        ipc: &Ipc,
        inputs: &[&dyn ipc::Input],
        outputs: &mut [&mut dyn ipc::Output],
    ) -> Result<(), StageError> {
        let Some(r) = &self.reconnect else {
            return Ok(());
        };
        if !r.fired() {
            return Ok(());
        }
        for i in inputs {
            i.reconnect()?;
        }
        for o in outputs.iter_mut() {
            o.guard()?;
        }
        ipc.signal_id(RECONNECTED, self.index)?;
        Ok(())
    }

    /// What the stage's wait loop sleeps on: `inputs` and the restart event.
    pub fn wake_set<'a>(&'a self, inputs: &[&'a dyn ipc::Wakeable]) -> Vec<&'a dyn ipc::Wakeable> {
        let mut v = inputs.to_vec();
        if let Some(r) = &self.reconnect {
            v.push(r);
        }
        v
    }

    /// After a resume: waits (at most `STARTUP`) until the launcher says
    /// that the readers of this stage's outputs are connected.
    pub fn await_resume(&self, ipc: &Ipc) -> Result<(), StageError> {
        let Some(go) = &self.resume_signal else {
            return Ok(());
        };
        // Tell the launcher that this stage's ports are up.
        ipc.signal_id(RECONNECTED, self.index)?;
        let until = Instant::now() + STARTUP;
        while !go.fired() {
            if Instant::now() >= until || crate::ipc::pending_signal().is_some() {
                return Err(ConnectError::Port {
                    service: ipc.namespace().service(RESUME),
                    detail: format!(
                        "the launcher did not say to resume within {} s",
                        STARTUP.as_secs()
                    ),
                }
                .into());
            }
            // Once per restart: iceoryx2's blocking wait needs a waitset.
            std::thread::sleep(Duration::from_millis(1));
        }
        // The launcher's RECONNECT of this restart was for the others.
        if let Some(r) = &self.reconnect {
            let _ = r.fired();
        }
        Ok(())
    }
}

/// An output a finished stage keeps alive (see `Checkpoints::linger`).
pub trait Lingering: Drained + ipc::Output {}
impl<T: Drained + ipc::Output> Lingering for T {}

impl Checkpoints {
    /// `linger`, and meanwhile plays this stage's part in a restart of
    /// another one (a restarted reader may still need this stage's history).
    pub fn linger(
        &self,
        ipc: &Ipc,
        outputs: &mut [&mut dyn Lingering],
        limit: Duration,
    ) -> Result<Exit, StageError> {
        linger_serving(outputs, limit, |outputs| {
            if let Some(r) = &self.reconnect
                && r.fired()
            {
                for o in outputs.iter_mut() {
                    o.guard()?;
                }
                ipc.signal_id(RECONNECTED, self.index)?;
            }
            Ok(())
        })
    }
}

/// Something a finished stage waits on before it leaves.
pub trait Drained {
    /// Lossless readers still connected.
    fn readers(&self) -> usize;
}

impl<T: crate::topics::Topic + iceoryx2::prelude::ZeroCopySend> Drained for ipc::Outbox<T> {
    fn readers(&self) -> usize {
        self.lossless_subscribers()
    }
}

/// After its last tick a stage keeps its outputs alive until every lossless
/// reader (the next stages, the collector) has left, so that nothing it
/// published is lost with it; at most `limit`, or until a signal.
pub fn linger(outputs: &mut [&mut dyn Lingering], limit: Duration) -> Exit {
    // Serving nothing cannot fail.
    linger_serving(outputs, limit, |_| Ok(())).unwrap_or(Exit::Stopped)
}

/// `linger`, calling `serve` between two looks at the readers.
fn linger_serving(
    outputs: &mut [&mut dyn Lingering],
    limit: Duration,
    mut serve: impl FnMut(&mut [&mut dyn Lingering]) -> Result<(), StageError>,
) -> Result<Exit, StageError> {
    let until = Instant::now() + limit;
    loop {
        if outputs.iter().all(|o| o.readers() == 0) || Instant::now() >= until {
            return Ok(Exit::Stopped);
        }
        serve(outputs)?;
        // A short sleep, only while shutting down: iceoryx2 has no event for
        // "a subscriber left".
        std::thread::sleep(Duration::from_millis(5));
        if let Some(sig) = crate::ipc::pending_signal() {
            return Ok(Exit::Signal(sig));
        }
        if crate::ipc::orphaned() {
            return Ok(Exit::Orphaned);
        }
    }
}

/// Whether a sample says its producer rejected its input (`FLAG_INPUT_REJECTED`).
pub fn rejected<T: crate::samples::HasHeader>(s: &T) -> bool {
    s.header().flags & crate::samples::FLAG_INPUT_REJECTED != 0
}

/// The last good output again, under this tick's `header`, flagged
/// `FLAG_INPUT_REJECTED`: what a stage publishes instead of letting a
/// non-finite (or held) input into its state.
pub fn held<T: crate::samples::HasHeader + Copy + Default>(
    last_good: Option<T>,
    header: crate::samples::Header,
) -> T {
    let mut s = last_good.unwrap_or_default();
    *s.header_mut() = crate::samples::Header {
        flags: crate::samples::FLAG_INPUT_REJECTED,
        ..header
    };
    s
}

/// Converts a sample's `[f64; 4]` to a model state.
pub fn state(v: [f64; 4]) -> State {
    State::from(v)
}

/// Converts a model state to a sample's `[f64; 4]`.
pub fn array4(s: &State) -> [f64; 4] {
    [s[0], s[1], s[2], s[3]]
}

/// A sample's `[u0, u1]` as the model's control `[u0, u1, 0, 0]`.
pub fn control(u: [f64; 2]) -> Control {
    Control::new(u[0], u[1], 0.0, 0.0)
}

/// Logs how a service ended, for the launcher's per-service log.
pub fn report_exit(process: &str, exit: Exit) {
    match exit {
        Exit::Stopped => eprintln!("{process}: done"),
        Exit::Signal(s) => eprintln!("{process}: stopped by {s}"),
        Exit::Orphaned => eprintln!("{process}: the launcher is gone; stopping"),
    }
}

/// Maps a stage's end to its exit code.
pub fn exit_code(exit: Exit) -> u8 {
    match exit {
        Exit::Stopped | Exit::Signal(_) => 0,
        Exit::Orphaned => 1,
    }
}

/// The whole `main` of a service: parses `StageArgs`, runs `run`, reports
/// how it ended and turns that into the exit code (2 for bad input).
pub fn main(
    process: &'static str,
    about: &'static str,
    run: fn(&StageArgs) -> Result<Exit, StageError>,
) -> std::process::ExitCode {
    use clap::{Args, Command, FromArgMatches};
    let cmd = StageArgs::augment_args(
        Command::new(process)
            .about(about)
            .version(env!("CARGO_PKG_VERSION")),
    );
    let args = match cmd
        .try_get_matches()
        .and_then(|m| StageArgs::from_arg_matches(&m))
    {
        Ok(a) => a,
        Err(e) => e.exit(),
    };
    match run(&args) {
        Ok(exit) => {
            report_exit(process, exit);
            std::process::ExitCode::from(exit_code(exit))
        }
        Err(e) => {
            eprintln!("{process}: {e}");
            std::process::ExitCode::from(e.exit_code())
        }
    }
}
