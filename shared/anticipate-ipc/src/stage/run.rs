//! The one runner of every stage: opens its ports as its graph row says,
//! resumes it from a checkpoint, and loops (sleep until an input arrives,
//! hand each sample to the stage, publish, checkpoint) until its last tick
//! is out; then it keeps its outputs alive until their readers have left.

use super::checkpoint::Checkpoints;
use super::{Context, Inputs, Opened, Out, Outputs, Stage, StageArgs, StageError, check_graph};
use crate::graph::Role;
use crate::ipc::{self, Exit, Flow, Output, TransferError, Wakeable, wait_loop};
use std::time::{Duration, Instant};

/// How long a restarted stage waits for the launcher to say go on.
pub const STARTUP: Duration = Duration::from_secs(10);

/// How long a finished stage keeps its outputs alive at most, for readers
/// that have not yet taken all it published.
pub const LINGER: Duration = Duration::from_secs(10);

/// The name of the bare event the launcher fires once every service is
/// connected: the source stage starts on it.
pub const START_EVENT: &str = "start";

/// Runs the stage `S` until its last tick is published and read, or a
/// signal, or the launcher's death.
pub fn run<S: Stage>(args: &StageArgs) -> Result<Exit, StageError> {
    let row = check_graph::<S>()?;
    let node = Opened::open(args, S::NAME)?;
    let ckpt = Checkpoints::new(args, &node, S::NAME)?;
    // In real time an input read along with another is not slept on (one
    // wake-up fewer per tick); lock-step keeps a wake-up per input, which
    // measured faster (the stage starts on a batch as soon as it comes).
    let pipeline = node.pipeline;
    let wakes = match node.realtime() {
        true => pipeline.wakes(row),
        false => vec![true; pipeline.reads(row).count()],
    };
    let active: Vec<bool> = row.reads.iter().map(|r| r.when.holds(pipeline)).collect();
    let inputs = S::Inputs::open(&node.ipc, S::NAME, &active, &wakes)?;
    let input_ports = S::Inputs::each(&inputs);
    let start = match pipeline.is_source(row) {
        true => Some(node.ipc.signal_listener(START_EVENT)?),
        false => None,
    };
    for (port, read) in input_ports.iter().zip(pipeline.reads(row)) {
        if read.role == Role::Upstream {
            port.await_publisher(Duration::from_secs_f64(
                args.startup_timeout_s.clamp(0.1, 1e6),
            ))?;
        }
    }
    // Before the outputs exist: once the launcher sees every port, every
    // stage runs as it will for the whole run.
    apply_realtime(args, S::NAME);
    let mut out = S::Outputs::open(&node)?;
    let mut cx = Context {
        scenario: node.scenario.clone(),
        realtime: node.realtime(),
        last_tick: node.last_tick,
        now_ns: 0,
    };
    let resumed = ckpt.resume::<S>(&input_ports, &mut |f| S::Outputs::each(&mut out, f))?;
    // A restarted source goes on at once (the start event fired long ago),
    // from the beginning if it crashed before its first checkpoint.
    let mut started = start.is_none() || resumed.is_some();
    let mut fresh_restart = args.resume && resumed.is_none();
    if fresh_restart && !node.realtime() {
        // Restarted before its first checkpoint: from the first sample of
        // each input, which the publishers' replays bring.
        let start = ipc::ReadPosition {
            last_tick: None,
            next_seq: Some(0),
        };
        input_ports.iter().for_each(|i| i.resume_at(start));
    }
    let mut stage = resumed.unwrap_or_else(|| S::new(&cx));
    ckpt.await_resume(&node.ipc)?;

    // An input read along with another (`Row::wakes`) is not slept on.
    let mut wake: Vec<&dyn Wakeable> = input_ports
        .iter()
        .zip(wakes.iter().copied())
        .filter(|(_, w)| *w)
        .map(|(i, _)| i.wakeable())
        .collect();
    wake.extend(start.as_ref().map(|s| s as &dyn Wakeable));
    wake.extend(ckpt.wakeable());
    let mut done = false;
    let exit = wait_loop::<StageError>(&wake, |_| {
        serve::<S>(&ckpt, &node, &input_ports, &mut out)?;
        if !started {
            let go = start.as_ref().is_some_and(|s| s.fired());
            if !go && !std::mem::take(&mut fresh_restart) {
                return Ok(Flow::Wait(None));
            }
            started = true;
            cx.now_ns = crate::clock::now_ns();
            stage.start(&cx, &mut out)?;
        }
        cx.now_ns = crate::clock::now_ns();
        S::Inputs::drain::<StageError>(&inputs, |s| {
            ckpt.crash_point(S::Inputs::tick_of(&s));
            Ok(stage.input(&cx, s, &mut out)?)
        })?;
        let flow = stage.poll(&cx, &mut out)?;
        let last = flush_outputs::<S>(&mut out)?;
        checkpoint(&ckpt, &input_ports, &mut out, &stage)?;
        done = last;
        Ok(if last { Flow::Stop } else { flow })
    })?;
    if let Some(line) = stage.report(&cx) {
        eprintln!("{}: {line}", S::NAME);
    }
    if let Some(line) = refusals(&input_ports) {
        eprintln!("{}: {line}", S::NAME);
    }
    for i in input_ports.iter().filter(|i| i.malformed() > 0) {
        let (n, topic) = (i.malformed(), i.service_name());
        eprintln!(
            "{}: {n} samples of {topic} refused: their header did not describe their payload",
            S::NAME
        );
    }
    if !done {
        return Ok(exit);
    }
    drop(input_ports);
    drop(inputs);
    linger_serving(
        |f| S::Outputs::each(&mut out, f),
        LINGER,
        || ckpt.restart_announced(),
        || ckpt.answer(&node.ipc),
    )
}

/// Asks the kernel for what the stage's options say (priority, CPUs,
/// locked memory); says each refusal on stderr.
fn apply_realtime(args: &StageArgs, name: &str) {
    let rt = crate::realtime::RtRequest {
        priority: args.rt_priority,
        cpus: args.cpus.clone(),
        lock_memory: args.lock_memory,
    };
    for line in crate::realtime::apply(&rt) {
        eprintln!("{name}: {line}");
    }
}

/// Flushes every output (finished too once one sent the last tick:
/// outputs without a sample at every tick, `events`, are done as well);
/// returns whether the last tick is out.
fn flush_outputs<S: Stage>(out: &mut <S::Outputs as Outputs>::Ports) -> Result<bool, StageError> {
    let mut last = false;
    S::Outputs::each(out, &mut |o| {
        last |= o.sent_last();
        Ok(())
    })?;
    S::Outputs::each(out, &mut |o| {
        if last {
            o.finish();
        }
        o.flush()
    })?;
    Ok(last)
}

/// Saves a checkpoint when one is due at the stage's tick (or its newest
/// input's): a consistent cut, every sample read is in the state and every
/// sample that state implies is published.
fn checkpoint<S: Stage>(
    ckpt: &Checkpoints,
    input_ports: &[&dyn ipc::Input],
    out: &mut <S::Outputs as Outputs>::Ports,
    stage: &S,
) -> Result<(), StageError> {
    let newest = input_ports
        .iter()
        .filter_map(|i| i.position().last_tick)
        .max();
    let tick = stage.tick().or(newest).unwrap_or(0);
    if ckpt.due(tick) {
        let outputs = &mut |f: &mut dyn FnMut(&mut dyn Output) -> Result<(), TransferError>| {
            S::Outputs::each(out, f)
        };
        ckpt.save(tick, outputs, input_ports, stage)?;
    }
    Ok(())
}

/// The samples `inputs` refused for their tick, as one line (None: none).
pub fn refusals(inputs: &[&dyn ipc::Input]) -> Option<String> {
    let per: Vec<String> = inputs
        .iter()
        .filter_map(|i| {
            let n = i.refused();
            let reasons: Vec<String> = crate::trust::Refusal::ALL
                .iter()
                .zip(n)
                .filter(|(_, n)| *n > 0)
                .map(|(r, n)| format!("{n} {}", r.name()))
                .collect();
            (!reasons.is_empty()).then(|| format!("{}: {}", i.service_name(), reasons.join(", ")))
        })
        .collect();
    (!per.is_empty()).then(|| format!("samples refused for their tick: {}", per.join("; ")))
}

/// On a restart of another stage (`RECONNECT`): connects the inputs to
/// the new ports, lets the outputs replay to a returned reader, and answers.
fn serve<S: Stage>(
    ckpt: &Checkpoints,
    node: &Opened,
    inputs: &[&dyn ipc::Input],
    out: &mut Out<S>,
) -> Result<(), StageError> {
    if !ckpt.restart_announced() {
        return Ok(());
    }
    for i in inputs {
        i.reconnect()?;
    }
    S::Outputs::each(out, &mut |o| o.guard())?;
    ckpt.answer(&node.ipc)?;
    Ok(())
}

/// After its last tick a stage keeps its outputs alive until every lossless
/// reader (the next stages, the collector) has left, so that nothing it
/// published is lost with it; at most `limit`, or until a signal.
pub fn linger(outputs: &mut [&mut dyn Output], limit: Duration) -> Exit {
    let each = |f: &mut dyn FnMut(&mut dyn Output) -> Result<(), TransferError>| {
        outputs.iter_mut().try_for_each(|o| f(&mut **o))
    };
    // Serving nothing cannot fail.
    linger_serving::<StageError>(each, limit, || false, || Ok(())).unwrap_or(Exit::Stopped)
}

/// `linger`, and meanwhile plays this stage's part in a restart of another
/// one (a restarted reader may still need this stage's history).
fn linger_serving<E: From<TransferError> + From<ipc::ConnectError>>(
    mut each: impl FnMut(
        &mut dyn FnMut(&mut dyn Output) -> Result<(), TransferError>,
    ) -> Result<(), TransferError>,
    limit: Duration,
    announced: impl Fn() -> bool,
    answer: impl Fn() -> Result<(), ipc::ConnectError>,
) -> Result<Exit, E> {
    let until = Instant::now() + limit;
    loop {
        let mut readers = 0;
        each(&mut |o| {
            readers += o.lossless_readers();
            Ok(())
        })?;
        if readers == 0 || Instant::now() >= until {
            return Ok(Exit::Stopped);
        }
        if announced() {
            each(&mut |o| o.guard())?;
            answer()?;
        }
        // A short sleep, only while shutting down: iceoryx2 has no event for
        // "a subscriber left".
        std::thread::sleep(Duration::from_millis(5));
        if let Some(sig) = ipc::pending_signal() {
            return Ok(Exit::Signal(sig));
        }
        if ipc::orphaned() {
            return Ok(Exit::Orphaned);
        }
    }
}
