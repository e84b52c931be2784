//! `anticipate launch`: starts the five services, waits until every topic is
//! connected, fires the start event, collects every tick's row, and on any
//! end (done, a signal, a dead service) stops the rest and cleans up.

mod args;
mod bag;
pub(crate) mod children;
mod collecting;
mod remote;
mod restart;
pub(crate) mod rt;

pub use args::LaunchArgs;
use children::{Service, Spawner, check_children, fault_from_env, stop_all};
use collecting::{Around, Collected, Collecting, End};
use restart::Supervisor;
use rt::RtPlan;

use anticipate_bridge::{self as bridge, Link};
use anticipate_contract::failure::{Failure, check_out_dir, fail1, load_scenario};
use anticipate_contract::graph::{Pipeline, Placement, Plan, SERVICES};
use anticipate_ipc::collector::Collector;
use anticipate_ipc::ipc::{self, Exit, Ipc, Mode, RunInfo, TransferError, wait_loop};
use anticipate_ipc::{realtime, stage};
use anticipate_model::output::{self, MissClassifier, RunMode, SummaryBuilder, TraceWriter};
use anyhow::anyhow;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Runs the pipeline; `figures` renders the report's figures of the
/// finished run into its folder (unless --no-plots).
pub fn launch(args: &LaunchArgs, figures: &dyn Fn(&Path)) -> Result<(), Failure> {
    let (remote, hosts) = bridge::split_remote(&args.remote);
    let rt = RtPlan::new(args.rt_priority, &args.cpus, args.lock_memory)?;
    let connect_timeout_s = timeouts(args)?;
    let mut scenario = load_scenario(args.scenario.as_deref())?;
    let image_stamps = bag::apply(args, &mut scenario)?;
    let plan = Plan::new(Pipeline::of(&scenario), &args.external, &remote)
        .map_err(|e| Failure::usage(anyhow!(e)))?;
    if args.no_anticipation {
        scenario.controller.anticipation = false;
    }
    let needed: Vec<&str> = plan.pipeline().services().collect();
    let bin_dir =
        children::locate_services(args.bin_dir.as_deref(), &needed).map_err(Failure::usage)?;
    // The bridge's port before any output exists: a port in use fails the
    // launch with nothing written.
    let session = match &args.listen {
        Some(ep) => Some(remote::open(ep, args, hosts, connect_timeout_s)?),
        None => None,
    };
    let fault = fault_from_env()?;
    // A namespace in use is refused before anything is written.
    let (node, run_info) = open_node(args, &scenario, &plan)?;
    let (logs, scenario_file) = prepare_out(&args.out, &scenario)?;
    let inputs = Collector::open(&node, plan.pipeline()).map_err(fail1)?;
    // The bridge before the spawns: local stages that read a remote
    // service's topic find its publisher (the bridge) in place.
    let link = match session {
        Some(session) => Some(remote::listen(session, args, &plan, &scenario, run_info)?),
        None => None,
    };

    let t_launch = Instant::now();
    let spawner = Spawner {
        bin_dir,
        ns: args.namespace.clone(),
        scenario_file,
        lockstep: args.lockstep,
        logs: logs.clone(),
        checkpoints: args.restart.then(|| stage::checkpoint_dir(&args.namespace)),
        fault,
        // A stage outwaits the launcher, whose message names what is missing.
        startup_timeout_s: connect_timeout_s + 1.0,
        rt: rt.clone(),
    };
    let spawned = fresh_checkpoints(spawner.checkpoints.as_deref()).and_then(|()| {
        let acks = match args.restart {
            true => Some(node.signal_listener(stage::RECONNECTED).map_err(fail1)?),
            false => None,
        };
        Ok((acks, spawn_all(&spawner, &plan, &logs)?))
    });
    let (acks, mut services) = match spawned {
        Ok(s) => s,
        Err(e) => {
            if let Some(l) = link {
                l.close();
            }
            return Err(e);
        }
    };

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
    let mut bridge = (BTreeMap::new(), None);
    if let Some(l) = link {
        eprintln!("anticipate: bridge: {}", l.end_line());
        bridge = (l.refused(), Some(l.carried()));
        l.close();
    }
    stop_all(&mut services);
    node.cleanup_dead_nodes();
    if let Some(dir) = &spawner.checkpoints {
        let _ = std::fs::remove_dir_all(dir);
    }
    let end = write_outputs(args, result?, bridge, &logs, image_stamps.as_deref())?;
    if !args.no_plots && end.ticks > 0 {
        figures(&args.out);
    }
    end.how.exit()
}

/// `--connect-timeout-s` (its default: longer when someone else starts a
/// service) and `--stall-timeout-s`, checked.
fn timeouts(args: &LaunchArgs) -> Result<f64, Failure> {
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
    Ok(connect_timeout_s)
}

/// The output folder, checked, with its `logs/` and the resolved scenario
/// every service reads (`logs/scenario.toml`).
fn prepare_out(
    out: &Path,
    scenario: &anticipate_model::Scenario,
) -> Result<(PathBuf, PathBuf), Failure> {
    check_out_dir(out)?;
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs)
        .map_err(|e| Failure::usage(anyhow!("cannot create {}: {e}", logs.display())))?;
    let scenario_file = logs.join("scenario.toml");
    output::write_atomic(&scenario_file, scenario.to_toml_string().as_bytes())
        .map_err(|e| Failure::usage(anyhow!("cannot write {e}")))?;
    Ok((logs, scenario_file))
}

/// The launcher's node in the namespace, with the run's facts; refused
/// when a pipeline (other than the external services) runs there already.
fn open_node(
    args: &LaunchArgs,
    scenario: &anticipate_model::Scenario,
    plan: &Plan,
) -> Result<(Ipc, RunInfo), Failure> {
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
        camera: scenario.camera.is_some(),
        metres_per_pixel: scenario.camera.as_ref().map(|c| c.metres_per_pixel),
        ground_truth: scenario.source.is_none(),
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
        return Err(Failure::usage(anyhow!(
            "namespace {ns} is in use by a running pipeline ({}); pick another --namespace",
            peers.join(", ")
        )));
    }
    if !args.lockstep {
        // The collector needs no wake-up per sample in real time (the
        // stamps it classifies are in the headers): it looks every 20 ms.
        node.set_reader_wake(ipc::ReaderWake::Periodic);
    }
    Ok((node, run_info))
}

/// With --restart: an empty checkpoint folder of our own (a checkpoint of
/// an earlier run must never be resumed from).
fn fresh_checkpoints(dir: Option<&Path>) -> Result<(), Failure> {
    let Some(dir) = dir else {
        return Ok(());
    };
    let _ = std::fs::remove_dir_all(dir);
    use std::os::unix::fs::DirBuilderExt;
    std::fs::DirBuilder::new()
        .mode(0o700)
        .recursive(true)
        .create(dir)
        .map_err(|e| fail1(anyhow!("cannot create {}: {e}", dir.display())))
}

/// Every service of the run: the spawned ones started (each with a fresh
/// log), the others waited for; a spawn that fails stops those started.
fn spawn_all(spawner: &Spawner, plan: &Plan, logs: &Path) -> Result<Vec<Service>, Failure> {
    let mut services = Vec::with_capacity(SERVICES.len());
    for name in plan.pipeline().services() {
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
                return Err(fail1(e));
            }
        }
    }
    Ok(services)
}

/// How a run that wrote its outputs ended.
struct Ended {
    how: End,
    ticks: u64,
}

/// Completes the summary with what the collector and the bridge (what it
/// refused, what it carried) counted, writes summary.json and timing.json
/// after trace.csv, and prints the run's result.
fn write_outputs(
    args: &LaunchArgs,
    collected: Collected,
    bridge: (BTreeMap<String, u64>, Option<output::LinkCounts>),
    logs: &Path,
    image_stamps: Option<&[u64]>,
) -> Result<Ended, Failure> {
    let Collected {
        writer,
        builder,
        end,
        misses,
        rejected,
        missing,
        lost,
        refused,
        incomplete,
        restarts,
        connect,
        run,
    } = collected;
    let (bridge_refused, carried) = bridge;
    let mut summary = builder.finish();
    // A bag's run: each event with its image's stamp.
    for e in &mut summary.events {
        e.stamp_ns = image_stamps.and_then(|s| s.get(e.tick as usize).copied());
    }
    summary.deadline_misses = misses.misses();
    summary.deadline_miss_causes = misses.causes;
    summary.longest_world_stall_ms = misses.longest_stall_ns as f64 / 1e6;
    summary.samples_lost = lost.iter().map(|(_, n)| n).sum();
    summary.rows_incomplete = incomplete;
    summary.inputs_rejected = rejected;
    summary.inputs_missing = missing;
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
    Ok(Ended {
        how: end,
        ticks: summary.ticks,
    })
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
        rt,
        own_refusals,
        plan,
        link,
        ..
    } = *start;
    let writer = TraceWriter::create(&args.out).map_err(|e| fail1(anyhow!("cannot write {e}")))?;
    let mut builder = SummaryBuilder::new(RunMode::pipeline(args.lockstep), scenario);
    if let Some(sig) = await_connected(services, inputs, args, start)? {
        return Ok(Collected {
            writer,
            builder,
            end: End::Signal(sig),
            misses: MissClassifier::new(scenario.time.rate_hz),
            rejected: 0,
            missing: 0,
            lost: Vec::new(),
            refused: BTreeMap::new(),
            incomplete: 0,
            restarts: Vec::new(),
            connect: t_launch.elapsed(),
            run: Duration::ZERO,
        });
    }
    // Connect the collector to every publisher before the first sample.
    inputs.connect().map_err(fail1)?;
    if rt.any() {
        let pids = services
            .iter()
            .filter_map(|s| s.child.as_ref().map(|c| (s.name, c.id())));
        builder.realtime(rt.report(pids, own_refusals));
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
    let mut run = Collecting::new(writer, builder, scenario, plan, args);
    let mut around = Around {
        node,
        inputs,
        services,
        supervisor,
        link,
    };
    let wake = inputs.wakeables();
    let exit = wait_loop::<TransferError>(&wake, |_| run.step(&mut around)).map_err(fail1)?;
    run.bar.finish_and_clear();
    if let Some(f) = run.fatal.take() {
        return Err(f);
    }
    run.restarts.watch(inputs);
    match exit {
        Exit::Signal(s) => run.end = End::Signal(s),
        Exit::Orphaned => run.end = End::Signal("SIGHUP"),
        Exit::Stopped => {}
    }
    run.finish(inputs, connected, t_start.elapsed())
}

/// Waits until every service is connected (or the connect timeout, a
/// death, the link's loss, a signal: returned).
fn await_connected(
    services: &mut [Service],
    inputs: &Collector,
    args: &LaunchArgs,
    start: &Start<'_>,
) -> Result<Option<&'static str>, Failure> {
    let Start {
        t_launch,
        connect_timeout_s,
        plan,
        link,
        ..
    } = *start;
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
            None => return Ok(None),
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
            return Ok(Some(sig));
        }
    }
}

fn tracing_line(s: &str) {
    eprintln!("anticipate: {s}");
}
