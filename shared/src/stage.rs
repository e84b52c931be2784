//! What every pipeline service shares: its command line, how it opens the
//! scenario and the namespace, and how it leaves. A service binary is this
//! plus one pure struct of `model` wired to its topics.

use crate::ipc::{self, ConnectError, Exit, Ipc, Mode, TransferError};
use crate::model::{Control, State};
use crate::scenario::{Scenario, ScenarioError};
use crate::topics::Namespace;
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
}

/// Why a service stopped with an error.
#[derive(Debug)]
pub enum StageError {
    /// The scenario file is bad.
    Scenario(ScenarioError),
    /// The pipeline could not be joined.
    Connect(ConnectError),
    /// A sample could not be moved.
    Transfer(TransferError),
}

impl fmt::Display for StageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Scenario(e) => e.fmt(f),
            Self::Connect(e) => e.fmt(f),
            Self::Transfer(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for StageError {}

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
        Ok(Self {
            scenario,
            ipc,
            last_tick,
        })
    }

    /// The publisher of a topic; its last-tick sample is flagged `FLAG_LAST_TICK`.
    pub fn publish<T: crate::topics::Topic + iceoryx2::prelude::ZeroCopySend>(
        &self,
    ) -> Result<ipc::Outbox<T>, ConnectError> {
        Ok(self.ipc.publish::<T>()?.with_last_tick(self.last_tick))
    }

    /// Whether this is a real-time run.
    pub fn realtime(&self) -> bool {
        self.ipc.mode() == Mode::RealTime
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
pub fn linger(outputs: &[&dyn Drained], limit: Duration) -> Exit {
    let until = Instant::now() + limit;
    loop {
        if outputs.iter().all(|o| o.readers() == 0) || Instant::now() >= until {
            return Exit::Stopped;
        }
        // A short sleep, only while shutting down: iceoryx2 has no event for
        // "a subscriber left".
        std::thread::sleep(Duration::from_millis(5));
        if let Some(sig) = crate::ipc::pending_signal() {
            return Exit::Signal(sig);
        }
        if crate::ipc::orphaned() {
            return Exit::Orphaned;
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
