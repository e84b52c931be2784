//! What a pipeline service is: a `Stage` (its inputs, its outputs, its
//! state and its step) and one generic runner (`run`) that owns everything
//! else: the command line, waiting, draining, flushing, checkpoints,
//! restart and reconnect, linger and signals. A service crate is its
//! `Stage` impl and a `main` that calls `stage::main::<S>()`.

mod checkpoint;
mod outputs;
mod run;
mod view;

pub use checkpoint::{
    CHECKPOINT_EVERY, CheckpointError, RECONNECT, RECONNECTED, RESTART_MARKER, RESUME,
    checkpoint_dir, checkpoint_tick, decode_checkpoint, replay_capacity, restart_marker,
};
pub use outputs::Outputs;
pub use run::{LINGER, START_EVENT, STARTUP, linger, run};
pub use view::View;

use crate::ipc::{
    ConnectError, Exit, Flow, Frame, FrameInbox, FrameOutbox, Inbox, Input, Ipc, Outbox,
    TransferError, Wire,
};
use crate::samples::{FLAG_INPUT_REJECTED, HasHeader, Header};
use crate::topics::Namespace;
use anticipate_model::camera::CameraConfig;
use anticipate_model::scenario::{Scenario, ScenarioError};
use either::Either;
use std::fmt;
use std::path::PathBuf;

/// One service of the pipeline: a pure state with a step, wired by `run` to
/// the topics of its row in `graph::GRAPH`. `Self` is what a checkpoint
/// saves, so it holds everything the stage carries from tick to tick.
pub trait Stage: Sized + serde::Serialize + serde::de::DeserializeOwned {
    /// The service's name: its row in `graph::GRAPH` and its binary.
    const NAME: &'static str;
    /// One line on what it does (its `--help`).
    const ABOUT: &'static str;
    /// The samples it reads, in the order of its graph row: `(A,)` or `(A, B)`.
    type Inputs: Inputs;
    /// The samples it writes, in the order of its graph row.
    type Outputs: Outputs;

    /// The state at tick 0 of a run.
    fn new(cx: &Context) -> Self;

    /// The tick the state is at (what a checkpoint is labelled with);
    /// by default the newest tick read.
    fn tick(&self) -> Option<u64> {
        None
    }

    /// One input sample, in the order it arrived on its topic.
    fn input(&mut self, cx: &Context, sample: In<Self>, out: &mut Out<Self>) -> Sent;

    /// After the inputs of a wake-up: publishes what has become due and
    /// says how long to sleep at most.
    fn poll(&mut self, _cx: &Context, _out: &mut Out<Self>) -> Result<Flow, TransferError> {
        Ok(Flow::Wait(None))
    }

    /// The source only: its first output, when the launcher says start.
    fn start(&mut self, _cx: &Context, _out: &mut Out<Self>) -> Sent {
        Ok(())
    }

    /// A line for the service's log when its loop ends.
    fn report(&self, _cx: &Context) -> Option<String> {
        None
    }
}

/// What sending returns.
pub type Sent = Result<(), TransferError>;

/// What a stage receives: its input sample type, or `Either` of two.
pub type In<S> = <<S as Stage>::Inputs as Inputs>::Sample;
/// Where a stage sends: a tuple of publishers, one per output.
pub type Out<S> = <<S as Stage>::Outputs as Outputs>::Ports;

/// What a stage knows of its run.
#[derive(Debug, Clone)]
pub struct Context {
    /// The validated scenario (with `--no-anticipation` applied).
    pub scenario: Scenario,
    /// Real time (true) or lock-step.
    pub realtime: bool,
    /// The last tick of the run.
    pub last_tick: u64,
    /// When this wake-up began (CLOCK_MONOTONIC ns).
    pub now_ns: u64,
}

/// The topics a stage reads, as a tuple of sample types.
pub trait Inputs {
    /// The subscribers, one per sample type.
    type Ports;
    /// One sample received.
    type Sample;
    /// The topics' names, in order.
    fn topics() -> Vec<&'static str>;
    /// Subscribes as `role` (lossless, creating the topic if needed) to
    /// every topic this run's pipeline has the stage read (`active`, in
    /// the order of `topics`), each woken per batch where `wakes` says so
    /// (`Row::wakes`, in the same order), else read along with the others.
    fn open(
        ipc: &Ipc,
        role: &str,
        active: &[bool],
        wakes: &[bool],
    ) -> Result<Self::Ports, ConnectError>;
    /// Each subscriber opened, in order.
    fn each(ports: &Self::Ports) -> Vec<&dyn Input>;
    /// The tick a received sample belongs to.
    fn tick_of(s: &Self::Sample) -> u64;
    /// Hands every waiting sample to `f`, topic by topic.
    fn drain<E: From<TransferError>>(
        ports: &Self::Ports,
        f: impl FnMut(Self::Sample) -> Result<(), E>,
    ) -> Result<(), E>;
}

/// How input `i` is woken: per batch unless `wakes` says it need not be.
fn wake(wakes: &[bool], i: usize) -> crate::ipc::ReaderWake {
    match wakes.get(i) {
        Some(false) => crate::ipc::ReaderWake::Periodic,
        _ => crate::ipc::ReaderWake::PerBatch,
    }
}

impl<A: Wire> Inputs for (A,) {
    type Ports = (Inbox<A>,);
    type Sample = A;
    fn topics() -> Vec<&'static str> {
        vec![A::NAME]
    }
    fn open(
        ipc: &Ipc,
        role: &str,
        _: &[bool],
        wakes: &[bool],
    ) -> Result<Self::Ports, ConnectError> {
        Ok((ipc.subscribe_with_wake(role, true, true, wake(wakes, 0))?,))
    }
    fn each(ports: &Self::Ports) -> Vec<&dyn Input> {
        vec![&ports.0]
    }
    fn tick_of(s: &A) -> u64 {
        s.header().tick
    }
    fn drain<E: From<TransferError>>(
        ports: &Self::Ports,
        f: impl FnMut(A) -> Result<(), E>,
    ) -> Result<(), E> {
        ports.0.drain(f).map(|_| ())
    }
}

impl<A: Wire, B: Wire> Inputs for (A, B) {
    /// An input the run's pipeline does not have the stage read is not
    /// opened (delayed-perception reads `drive` or `measured`).
    type Ports = (Option<Inbox<A>>, Option<Inbox<B>>);
    type Sample = Either<A, B>;
    fn topics() -> Vec<&'static str> {
        vec![A::NAME, B::NAME]
    }
    fn open(
        ipc: &Ipc,
        role: &str,
        active: &[bool],
        wakes: &[bool],
    ) -> Result<Self::Ports, ConnectError> {
        let on = |i: usize| active.get(i).copied().unwrap_or(true);
        // `wakes` counts the opened inputs only.
        let (wa, wb) = (wake(wakes, 0), wake(wakes, usize::from(on(0))));
        Ok((
            on(0)
                .then(|| ipc.subscribe_with_wake(role, true, true, wa))
                .transpose()?,
            on(1)
                .then(|| ipc.subscribe_with_wake(role, true, true, wb))
                .transpose()?,
        ))
    }
    fn each(ports: &Self::Ports) -> Vec<&dyn Input> {
        let a = ports.0.as_ref().map(|p| p as &dyn Input);
        let b = ports.1.as_ref().map(|p| p as &dyn Input);
        a.into_iter().chain(b).collect()
    }
    fn tick_of(s: &Either<A, B>) -> u64 {
        either::for_both!(s, x => x.header().tick)
    }
    fn drain<E: From<TransferError>>(
        ports: &Self::Ports,
        mut f: impl FnMut(Either<A, B>) -> Result<(), E>,
    ) -> Result<(), E> {
        if let Some(p) = &ports.0 {
            p.drain(|a| f(Either::Left(a)))?;
        }
        if let Some(p) = &ports.1 {
            p.drain(|b| f(Either::Right(b)))?;
        }
        Ok(())
    }
}

/// The `frame` topic in a stage's `Inputs` or `Outputs` (`(Frames,)`,
/// `(A, B, Frames)`): its samples have no fixed size, so they travel as
/// the shared-memory sample itself (`Frame`), through `FrameInbox` and
/// `FrameOutbox`.
#[derive(Debug, Clone, Copy)]
pub struct Frames;

impl Inputs for (Frames,) {
    type Ports = (FrameInbox,);
    type Sample = Frame;
    fn topics() -> Vec<&'static str> {
        vec![crate::topics::FRAME]
    }
    fn open(ipc: &Ipc, role: &str, _: &[bool], _: &[bool]) -> Result<Self::Ports, ConnectError> {
        Ok((ipc.subscribe_frames(crate::topics::FRAME, role, true, true)?,))
    }
    fn each(ports: &Self::Ports) -> Vec<&dyn Input> {
        vec![&ports.0]
    }
    fn tick_of(s: &Frame) -> u64 {
        s.header().header.tick
    }
    fn drain<E: From<TransferError>>(
        ports: &Self::Ports,
        f: impl FnMut(Frame) -> Result<(), E>,
    ) -> Result<(), E> {
        ports.0.drain(f).map(|_| ())
    }
}

/// A service's scenario and its connection to the namespace, as `run` opens them.
pub struct Opened {
    /// The validated scenario.
    pub scenario: Scenario,
    /// The run's pipeline (the scenario's).
    pub pipeline: crate::graph::Pipeline,
    /// The IPC connection.
    pub ipc: Ipc,
    /// The last tick of the run.
    pub last_tick: u64,
    /// With --checkpoint: the restart marker (lock-step publishers then keep
    /// history for a restarted reader).
    restart_marker: Option<PathBuf>,
}

impl Opened {
    /// Loads the scenario and creates the node `<namespace>/<process>`.
    fn open(args: &StageArgs, process: &str) -> Result<Self, StageError> {
        let mut scenario = match &args.scenario {
            Some(p) => Scenario::load(p)?,
            None => Scenario::paper(),
        };
        let pipeline = crate::graph::Pipeline::of(&scenario);
        if args.no_anticipation {
            scenario.controller.anticipation = false;
        }
        let mode = if args.lockstep {
            crate::ipc::Mode::LockStep
        } else {
            crate::ipc::Mode::RealTime
        };
        if let Some(d) = &args.domain {
            crate::ipc::set_domain(d.clone());
        }
        let buffer = crate::ipc::buffer_for_delay(scenario.perception.delay_ticks);
        let mut ipc = Ipc::new(&args.namespace, process, mode, buffer)?;
        let last_tick = scenario.ticks() - 1;
        ipc.limit_ticks(last_tick, true);
        let restart_marker = args.checkpoint.as_deref().map(restart_marker);
        Ok(Self {
            scenario,
            pipeline,
            ipc,
            last_tick,
            restart_marker,
        })
    }

    /// The publisher of a topic; its last-tick sample is flagged `FLAG_LAST_TICK`.
    pub fn publish<T: Wire>(&self) -> Result<Outbox<T>, ConnectError> {
        let out = self.ipc.publish::<T>()?.with_last_tick(self.last_tick);
        Ok(match &self.restart_marker {
            Some(m) => out.with_replay(
                replay_capacity(self.scenario.perception.delay_ticks),
                m.clone(),
            ),
            None => out,
        })
    }

    /// The publisher of what `cam` sees, with the same flag and replay as
    /// `publish`'s.
    pub fn publish_frames(&self, cam: &CameraConfig) -> Result<FrameOutbox, ConnectError> {
        let out = self
            .ipc
            .publish_frames(crate::topics::FRAME, cam.frame_bytes())?;
        let out = out.with_last_tick(self.last_tick).for_camera(cam);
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
        self.ipc.mode() == crate::ipc::Mode::RealTime
    }
}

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
    /// The domain: an isolated iceoryx2 world (default: this user's own, user<UID>).
    #[arg(long, value_name = "NAME", env = crate::ipc::DOMAIN_ENV)]
    pub domain: Option<crate::ipc::Domain>,
    /// Feed the controller y* instead of y (overrides the scenario).
    #[arg(long)]
    pub no_anticipation: bool,
    /// Save this stage's state to FILE (bincode) after a batch once
    /// `CHECKPOINT_EVERY` ticks have passed, so that it can be restarted
    /// (`anticipate launch --restart`).
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// Start from the state in the --checkpoint file (a restart).
    #[arg(long, requires = "checkpoint")]
    pub resume: bool,
    /// Run under SCHED_FIFO at this priority (1 to 99); refused without
    /// CAP_SYS_NICE or RLIMIT_RTPRIO (said in one line, then ignored).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u8).range(1..=99))]
    pub rt_priority: Option<u8>,
    /// Run only on these CPUs (e.g. 1 or 0-1,3).
    #[arg(long, value_name = "LIST")]
    pub cpus: Option<crate::realtime::CpuList>,
    /// Lock this process's memory in RAM after start-up (mlockall).
    #[arg(long)]
    pub lock_memory: bool,
    /// Seconds to wait at start-up for the publishers of the inputs (the
    /// launcher passes its --connect-timeout-s).
    #[arg(long, value_name = "S", default_value_t = 10.0, hide = true)]
    pub startup_timeout_s: f64,
    /// Fault injection for tests: SIGKILL this process when it reaches tick N.
    #[arg(long, value_name = "N", hide = true)]
    pub crash_at_tick: Option<u64>,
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
    /// A checkpoint could not be written or read.
    Checkpoint(CheckpointError),
    /// The stage's sample types are not the topics its row in
    /// `graph::GRAPH` names (a programming error, caught by each service's tests).
    Graph {
        /// The service.
        service: &'static str,
        /// What differs.
        detail: String,
    },
}

impl fmt::Display for StageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Scenario(e) => e.fmt(f),
            Self::Connect(e) => e.fmt(f),
            Self::Transfer(e) => e.fmt(f),
            Self::Checkpoint(e) => e.fmt(f),
            Self::Graph { service, detail } => {
                write!(f, "{service} does not match its row in the graph: {detail}")
            }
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

/// A service's one test: its stage's ports are its row of the graph
/// (`check_graph`). One line at the end of the service's lib.rs:
/// `#[cfg(test)] anticipate_ipc::graph_row_test!(Adaptive);`.
#[macro_export]
macro_rules! graph_row_test {
    ($stage:ident) => {
        #[cfg(test)]
        mod graph_row {
            #[test]
            fn its_ports_are_its_row_of_the_graph() {
                if let Err(e) = $crate::stage::check_graph::<super::$stage>() {
                    panic!("{e}");
                }
            }
        }
    };
}

/// Checks that a stage's sample types are the topics of its graph row.
pub fn check_graph<S: Stage>() -> Result<&'static crate::graph::Row, StageError> {
    let err = |detail: String| StageError::Graph {
        service: S::NAME,
        detail,
    };
    let row = crate::graph::row(S::NAME).ok_or_else(|| err("no such row".to_owned()))?;
    let reads: Vec<&str> = row.reads.iter().map(|r| r.topic).collect();
    if S::Inputs::topics() != reads {
        return Err(err(format!(
            "reads {:?}, the graph says {reads:?}",
            S::Inputs::topics()
        )));
    }
    if S::Outputs::topics() != row.writes {
        return Err(err(format!(
            "writes {:?}, the graph says {:?}",
            S::Outputs::topics(),
            row.writes
        )));
    }
    Ok(row)
}

/// Two tick-ordered streams joined on the tick: a stage that needs both
/// samples of tick k pushes what arrives and pops the pairs. A tick one of
/// them lost (real time only) is skipped.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Join<A, B> {
    left: std::collections::VecDeque<A>,
    right: std::collections::VecDeque<B>,
}

impl<A: HasHeader + Copy, B: HasHeader + Copy> Join<A, B> {
    /// Room for `capacity` samples of each stream before it reallocates.
    pub fn with_capacity(capacity: usize) -> Self {
        Self {
            left: std::collections::VecDeque::with_capacity(capacity),
            right: std::collections::VecDeque::with_capacity(capacity),
        }
    }

    /// A sample of either stream.
    pub fn push(&mut self, s: Either<A, B>) {
        match s {
            Either::Left(a) => self.left.push_back(a),
            Either::Right(b) => self.right.push_back(b),
        }
    }

    /// The oldest complete pair, if any.
    pub fn pop(&mut self) -> Option<(A, B)> {
        loop {
            let (a, b) = (*self.left.front()?, *self.right.front()?);
            let (ta, tb) = (a.header().tick, b.header().tick);
            if ta <= tb {
                self.left.pop_front();
            }
            if tb <= ta {
                self.right.pop_front();
            }
            if ta == tb {
                return Some((a, b));
            }
        }
    }
}

/// Whether a sample says its producer rejected its input (`FLAG_INPUT_REJECTED`).
pub fn rejected<T: HasHeader>(s: &T) -> bool {
    s.header().flags & FLAG_INPUT_REJECTED != 0
}

/// The header of a stage's output for the input header `h`: same tick and
/// origin, received now, no flags.
pub fn received(h: Header) -> Header {
    Header {
        received_ns: crate::clock::now_ns(),
        flags: 0,
        ..h
    }
}

/// `received(h)`, keeping those of `h`'s flags that are in `keep`.
pub fn received_keeping(h: Header, keep: u32) -> Header {
    Header {
        flags: h.flags & keep,
        ..received(h)
    }
}

/// The last good output again, under this tick's `header`, flagged
/// `FLAG_INPUT_REJECTED` (beside the header's own flags, none from
/// `received`): what a stage publishes instead of letting a non-finite (or
/// held) input into its state.
pub fn held<T: HasHeader + Copy + Default>(last_good: Option<T>, header: Header) -> T {
    let mut s = last_good.unwrap_or_default();
    *s.header_mut() = Header {
        flags: header.flags | FLAG_INPUT_REJECTED,
        ..header
    };
    s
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

/// The whole `main` of a service: parses `StageArgs`, runs the stage,
/// reports how it ended and turns that into the exit code (2 for bad input).
pub fn main<S: Stage>() -> std::process::ExitCode {
    use clap::{Args, Command, FromArgMatches};
    let cmd = StageArgs::augment_args(
        Command::new(S::NAME)
            .about(S::ABOUT)
            .version(anticipate_model::build_info::VERSION),
    );
    let args = match cmd
        .try_get_matches()
        .and_then(|m| StageArgs::from_arg_matches(&m))
    {
        Ok(a) => a,
        Err(e) => e.exit(),
    };
    match run::<S>(&args) {
        Ok(exit) => {
            report_exit(S::NAME, exit);
            std::process::ExitCode::from(exit_code(exit))
        }
        Err(e) => {
            eprintln!("{}: {e}", S::NAME);
            std::process::ExitCode::from(e.exit_code())
        }
    }
}
