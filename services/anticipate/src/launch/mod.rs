//! `anticipate launch`: starts the five services, waits until every topic is
//! connected, fires the start event, collects every tick's row, and on any
//! end (done, a signal, a dead service) stops the rest and cleans up.

mod args;
pub(crate) mod children;
mod remote;
mod restart;
pub(crate) mod rt;

pub use args::LaunchArgs;
use children::{
    EXTERNAL_CHECK, Service, Spawner, check_children, external_gone, fault_from_env, stalled,
    stop_all,
};
use restart::{Restarts, Supervisor};
use rt::RtPlan;

use crate::{Failure, check_out_dir, fail1, load_scenario};
use anticipate_bridge::{self as bridge, Link};
use anticipate_ipc::collect::RowAssembler;
use anticipate_ipc::collector::Collector;
use anticipate_ipc::graph::{Placement, Plan, SERVICES};
use anticipate_ipc::ipc::{self, Exit, Flow, Ipc, Mode, RunInfo, TransferError, wait_loop};
use anticipate_ipc::{realtime, stage};
use anticipate_model::output::{
    self, MissClassifier, RunMode, SummaryBuilder, TraceRow, TraceWriter,
};
use anyhow::anyhow;
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// How the run ended, for the exit code.
enum End {
    Done,
    Signal(&'static str),
    Died(String),
}

/// Runs the pipeline.
pub fn launch(args: &LaunchArgs) -> Result<(), Failure> {
    let (remote, hosts) = bridge::split_remote(&args.remote);
    let plan = Plan::new(&args.external, &remote).map_err(|e| Failure::usage(anyhow!(e)))?;
    let rt = RtPlan::new(args.rt_priority, &args.cpus, args.lock_memory)?;
    let connect_timeout_s = args.connect_timeout_s.unwrap_or(
        match args.external.is_empty() && args.remote.is_empty() {
            true => 5.0,
            false => 60.0,
        },
    );
    for (flag, v) in [
        ("--connect-timeout-s", connect_timeout_s),
        ("--stall-timeout-s", args.stall_timeout_s),
    ] {
        if !(v > 0.0 && v < 1e9) {
            return Err(Failure::usage(anyhow!(
                "{flag} must be a number of seconds above 0, not {v}"
            )));
        }
    }
    let mut scenario = load_scenario(args.scenario.as_deref())?;
    if args.no_anticipation {
        scenario.controller.anticipation = false;
    }
    let bin_dir = children::locate_services(args.bin_dir.as_deref()).map_err(Failure::usage)?;
    // The bridge's port before any output exists: a port in use fails the
    // launch with nothing written.
    let session = match &args.listen {
        Some(ep) => Some(remote::open(ep, args, hosts, connect_timeout_s)?),
        None => None,
    };
    let fault = fault_from_env()?;
    check_out_dir(&args.out)?;
    let logs = args.out.join("logs");
    std::fs::create_dir_all(&logs)
        .map_err(|e| Failure::usage(anyhow!("cannot create {}: {e}", logs.display())))?;
    // Every service reads the same resolved scenario.
    let scenario_file = logs.join("scenario.toml");
    output::write_atomic(&scenario_file, scenario.to_toml_string().as_bytes())
        .map_err(|e| Failure::usage(anyhow!("cannot write {e}")))?;

    let mode = if args.lockstep {
        Mode::LockStep
    } else {
        Mode::RealTime
    };
    let ns = &args.namespace;
    let buffer = ipc::buffer_for_delay(scenario.perception.delay_ticks);
    // Creating our node also removes what crashed processes left behind.
    let mut node = Ipc::new(ns, "launcher", mode, buffer).map_err(fail1)?;
    let run_info = RunInfo {
        rate_hz: scenario.time.rate_hz,
        delay_ticks: scenario.perception.delay_ticks,
        ticks: scenario.ticks(),
        mode: RunMode::pipeline(args.lockstep),
        anticipation: scenario.controller.anticipation,
        threshold: scenario.detector_params().b_threshold(),
        method: scenario.detector.method.name().to_owned(),
    };
    node.describe_run(run_info.clone());
    node.limit_ticks(scenario.ticks().saturating_sub(1), true);
    // An external service may have come up first.
    let external: Vec<String> = plan
        .services(Placement::External)
        .map(|s| ns.node(s))
        .collect();
    let mut peers = node.live_peers();
    peers.retain(|p| !external.contains(p));
    if !peers.is_empty() {
        return Err(Failure {
            error: anyhow!(
                "namespace {ns} is in use by a running pipeline ({}); pick another --namespace",
                peers.join(", ")
            ),
            code: 1,
        });
    }
    if !args.lockstep {
        // The collector needs no wake-up per sample in real time (the
        // stamps it classifies are in the headers): it looks every 20 ms.
        node.set_reader_wake(ipc::ReaderWake::Periodic);
    }
    let inputs = Collector::open(&node).map_err(fail1)?;
    // The bridge before the spawns: local stages that read a remote
    // service's topic find its publisher (the bridge) in place.
    let link = match session {
        Some(session) => Some(remote::listen(session, args, &plan, &scenario, run_info)?),
        None => None,
    };

    let t_launch = Instant::now();
    let spawner = Spawner {
        bin_dir,
        ns: ns.clone(),
        scenario_file,
        lockstep: args.lockstep,
        logs: logs.clone(),
        checkpoints: args.restart.then(|| stage::checkpoint_dir(ns)),
        fault,
        // A stage outwaits the launcher, whose message names what is missing.
        startup_timeout_s: connect_timeout_s + 1.0,
        rt: rt.clone(),
    };
    if let Some(dir) = &spawner.checkpoints {
        // A checkpoint of an earlier run must never be resumed from.
        let _ = std::fs::remove_dir_all(dir);
        use std::os::unix::fs::DirBuilderExt;
        std::fs::DirBuilder::new()
            .mode(0o700)
            .recursive(true)
            .create(dir)
            .map_err(|e| fail1(anyhow!("cannot create {}: {e}", dir.display())))?;
    }
    let acks = match args.restart {
        true => Some(node.signal_listener(stage::RECONNECTED).map_err(fail1)?),
        false => None,
    };
    let mut services = Vec::with_capacity(SERVICES.len());
    for name in SERVICES {
        // A fresh log per run.
        let _ = std::fs::remove_file(logs.join(format!("{name}.log")));
        let child = match plan.placement(name) {
            Placement::External | Placement::Remote => Ok(None),
            Placement::Spawned => spawner.spawn(name, false).map(Some),
        };
        match child {
            Ok(child) => services.push(Service {
                name,
                child,
                finished: false,
                restarts: 0,
            }),
            Err(e) => {
                stop_all(&mut services);
                if let Some(l) = link {
                    l.close();
                }
                return Err(fail1(e));
            }
        }
    }

    // After the spawns, which would inherit it.
    let own_refusals = realtime::apply(&rt.request("launcher"));
    let supervisor = Supervisor {
        spawner: &spawner,
        acks: acks.as_ref(),
        max_restarts: args.max_restarts,
    };
    let result = run_pipeline(
        &node,
        &inputs,
        &mut services,
        &supervisor,
        &scenario,
        args,
        &Start {
            t_launch,
            connect_timeout_s,
            rt: &rt,
            own_refusals: &own_refusals,
            plan: &plan,
            link: link.as_ref(),
        },
    );
    // Leave the topics first: stages that finished linger until their
    // lossless readers are gone.
    drop(inputs);
    let mut bridge_refused = BTreeMap::new();
    let mut carried = None;
    if let Some(l) = link {
        eprintln!("anticipate: bridge: {}", l.end_line());
        bridge_refused = l.refused();
        carried = Some(l.carried());
        l.close();
    }
    stop_all(&mut services);
    node.cleanup_dead_nodes();
    if let Some(dir) = &spawner.checkpoints {
        let _ = std::fs::remove_dir_all(dir);
    }
    let Collected {
        writer,
        builder,
        end,
        misses,
        rejected,
        lost,
        refused,
        incomplete,
        restarts,
        connect,
        run,
    } = result?;

    let mut summary = builder.finish();
    summary.deadline_misses = misses.misses();
    summary.deadline_miss_causes = misses.causes;
    summary.longest_world_stall_ms = misses.longest_stall_ns as f64 / 1e6;
    summary.samples_lost = lost.iter().map(|(_, n)| n).sum();
    summary.rows_incomplete = incomplete;
    summary.inputs_rejected = rejected;
    summary.restarts = restarts;
    summary.link = carried;
    for (reader, counts) in [("collector", refused), ("bridge", bridge_refused)] {
        if !counts.is_empty() {
            summary.samples_refused.insert(reader.to_owned(), counts);
        }
    }
    let t_write = Instant::now();
    writer
        .finish_with_summary(&summary)
        .map_err(|e| fail1(anyhow!("cannot write {e}")))?;
    let write = t_write.elapsed();
    output::write_timing(
        &args.out,
        &[("connect", connect), ("run", run), ("write", write)],
    )
    .map_err(|e| fail1(anyhow!("cannot write {e}")))?;
    print!("{}", summary.human());
    if !lost.is_empty() || incomplete > 0 {
        let per: Vec<String> = lost.iter().map(|(s, n)| format!("{s}: {n}")).collect();
        println!(
            "samples lost: [{}], rows incomplete: {incomplete}",
            per.join(", ")
        );
    }
    println!(
        "wrote {} and {} (logs in {})",
        args.out.join("summary.json").display(),
        args.out.join("trace.csv").display(),
        logs.display()
    );
    if !args.no_plots && summary.ticks > 0 {
        crate::plot_run(&args.out);
    }
    match end {
        End::Done => Ok(()),
        End::Signal("SIGINT") => Err(Failure {
            error: anyhow!("interrupted; outputs hold the ticks collected so far"),
            code: 130,
        }),
        End::Signal(s) => {
            eprintln!("anticipate: stopped by {s}; outputs hold the ticks collected so far");
            Ok(())
        }
        End::Died(what) => Err(fail1(anyhow!(
            "{what}; the other services were stopped and the namespace cleaned"
        ))),
    }
}

/// What the collector gathered, and how long the phases took.
struct Collected {
    /// trace.csv so far (rows are written as they complete).
    writer: TraceWriter,
    /// The summary so far.
    builder: SummaryBuilder,
    end: End,
    misses: MissClassifier,
    rejected: u64,
    lost: Vec<(String, u64)>,
    /// Samples the collector refused, per reason.
    refused: BTreeMap<String, u64>,
    incomplete: u64,
    restarts: Vec<output::RestartRecord>,
    /// From the launcher's start until every service was connected.
    connect: Duration,
    /// From the start event until the last row was collected.
    run: Duration,
}

/// How the launch began: when, the connect timeout, the real-time plan and
/// what the kernel refused the launcher itself.
struct Start<'a> {
    t_launch: Instant,
    connect_timeout_s: f64,
    rt: &'a RtPlan,
    own_refusals: &'a [String],
    plan: &'a Plan,
    link: Option<&'a Link>,
}

fn run_pipeline(
    node: &Ipc,
    inputs: &Collector,
    services: &mut [Service],
    supervisor: &Supervisor<'_>,
    scenario: &anticipate_model::Scenario,
    args: &LaunchArgs,
    start: &Start<'_>,
) -> Result<Collected, Failure> {
    let Start {
        t_launch,
        connect_timeout_s,
        rt,
        own_refusals,
        plan,
        link,
    } = *start;
    let mut writer =
        TraceWriter::create(&args.out).map_err(|e| fail1(anyhow!("cannot write {e}")))?;
    let mut builder = SummaryBuilder::new(RunMode::pipeline(args.lockstep), scenario);
    // Wait until every service is connected, then start the world.
    let deadline = t_launch + Duration::from_secs_f64(connect_timeout_s.max(0.1));
    loop {
        if let Some(died) = check_children(services) {
            return Err(fail1(anyhow!(
                "{died} before the pipeline was connected (see {}/logs)",
                args.out.display()
            )));
        }
        let remote = link.and_then(Link::missing).map(|(service, what)| {
            anticipate_ipc::collector::Missing {
                service: SERVICES
                    .iter()
                    .copied()
                    .find(|s| *s == service)
                    .unwrap_or("?"),
                what,
            }
        });
        match remote.or_else(|| inputs.missing(args.wait_for_tools, plan)) {
            None => break,
            Some(m) if Instant::now() >= deadline => {
                let how = match plan.placement(m.service) {
                    Placement::External => " (external)",
                    Placement::Remote => " (remote)",
                    Placement::Spawned => "",
                };
                return Err(fail1(anyhow!(
                    "{}{how} did not connect within {connect_timeout_s} s: {} (see {}/logs/)",
                    m.service,
                    m.what,
                    args.out.display()
                )));
            }
            Some(_) => std::thread::sleep(Duration::from_millis(2)),
        }
        if let Some(gone) = link.and_then(Link::gone) {
            return Err(fail1(anyhow!("before the pipeline was connected, {gone}")));
        }
        if let Some(sig) = ipc::pending_signal() {
            return Ok(Collected {
                writer,
                builder,
                end: End::Signal(sig),
                misses: MissClassifier::new(scenario.time.rate_hz),
                rejected: 0,
                lost: Vec::new(),
                refused: BTreeMap::new(),
                incomplete: 0,
                restarts: Vec::new(),
                connect: t_launch.elapsed(),
                run: Duration::ZERO,
            });
        }
    }
    // Connect the collector to every publisher before the first sample.
    inputs.connect().map_err(fail1)?;
    if rt.any() {
        builder.realtime(rt.report(services, own_refusals));
    }
    let connected = t_launch.elapsed();
    tracing_line(&format!(
        "all {} services connected in {:.1} ms",
        services.len(),
        connected.as_secs_f64() * 1e3
    ));
    node.signal(stage::START_EVENT).map_err(fail1)?;
    if let Some(l) = link {
        l.started();
    }
    let t_start = Instant::now();

    let ticks = scenario.ticks();
    let mut asm = RowAssembler::new(
        scenario.time.rate_hz,
        // Rows wait for their slowest topic: across a link (a reader's
        // buffer, the window on the way, the buffer there) up to about 3.5
        // buffers behind, so the rows held are doubled with remote services.
        ipc::buffer_for_delay(scenario.perception.delay_ticks)
            * if plan.has_remote() { 8 } else { 4 },
    )
    .with_last_tick(ticks.saturating_sub(1));
    let mut batch: Vec<TraceRow> = Vec::with_capacity(4096);
    let mut last_row: Option<TraceRow> = None;
    let mut write_error: Option<std::io::Error> = None;
    let bar = ProgressBar::new(ticks);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] tick {pos}/{len} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut events = 0u64;
    let mut end = End::Done;
    let mut restarts = Restarts::default();
    let mut fatal: Option<Failure> = None;
    let mut last_draw = Instant::now();
    // Lock-step: the newest complete row and when it came (see --stall-timeout-s).
    let mut progress = (asm.next_tick(), Instant::now());
    let stall = Duration::from_secs_f64(args.stall_timeout_s);
    let mut last_check = Instant::now();
    let wake = inputs.wakeables();
    let exit = wait_loop::<TransferError>(&wake, |_| {
        events += inputs.drain(&mut asm)?;
        asm.pop(&mut batch);
        for r in batch.drain(..) {
            if let Err(e) = writer.push(&r) {
                write_error = Some(e);
                return Ok(Flow::Stop);
            }
            builder.push(&r);
            last_row = Some(r);
        }
        if last_draw.elapsed() >= Duration::from_millis(200) || asm.next_tick() >= ticks {
            last_draw = Instant::now();
            bar.set_position(asm.next_tick().min(ticks));
            if let Some(r) = &last_row {
                bar.set_message(format!(
                    "events {events}  alpha [{:.4}, {:.4}]  theta [{:.4}, {:.4}]",
                    r.alpha[0], r.alpha[1], r.theta[0], r.theta[1]
                ));
            }
        }
        if asm.next_tick() >= ticks {
            return Ok(Flow::Stop);
        }
        if asm.next_tick() > progress.0 {
            progress = (asm.next_tick(), Instant::now());
        } else if args.lockstep && !restarts.busy() && progress.1.elapsed() > stall {
            end = End::Died(stalled(progress.0, inputs, stall));
            return Ok(Flow::Stop);
        }
        match restarts.poll(supervisor, node, inputs, services) {
            Ok(None) => {}
            Ok(Some(died)) => {
                end = End::Died(died);
                return Ok(Flow::Stop);
            }
            Err(e) => {
                fatal = Some(e);
                return Ok(Flow::Stop);
            }
        }
        if last_check.elapsed() >= EXTERNAL_CHECK {
            last_check = Instant::now();
            if let Some(gone) = external_gone(node, inputs, services, ticks - 1) {
                end = End::Died(gone);
                return Ok(Flow::Stop);
            }
            if let Some(gone) = link.and_then(Link::gone) {
                end = End::Died(gone);
                return Ok(Flow::Stop);
            }
        }
        // Every service finished but some rows never completed (real
        // time, a sample lost): nothing more will come.
        if services.iter().all(|s| s.finished) {
            return Ok(Flow::Stop);
        }
        let poll = if restarts.busy() { 1 } else { 100 };
        Ok(Flow::Wait(Some(Duration::from_millis(poll))))
    })
    .map_err(fail1)?;
    bar.finish_and_clear();
    if let Some(f) = fatal {
        return Err(f);
    }
    restarts.watch(inputs);
    match exit {
        Exit::Signal(s) => end = End::Signal(s),
        Exit::Orphaned => end = End::Signal("SIGHUP"),
        Exit::Stopped => {}
    }
    if let Some(e) = write_error {
        return Err(fail1(anyhow!("cannot write {e}")));
    }
    let incomplete = if matches!(end, End::Done) {
        asm.finish(&mut batch)
    } else {
        asm.incomplete
    };
    for r in batch.drain(..) {
        writer
            .push(&r)
            .map_err(|e| fail1(anyhow!("cannot write {e}")))?;
        builder.push(&r);
    }
    let run = t_start.elapsed();
    Ok(Collected {
        writer,
        builder,
        end,
        misses: asm.misses,
        rejected: asm.inputs_rejected,
        lost: inputs.lost(),
        refused: inputs.refused_by_reason(asm.refused),
        incomplete,
        restarts: restarts.records,
        connect: connected,
        run,
    })
}

fn tracing_line(s: &str) {
    eprintln!("anticipate: {s}");
}
