//! Faults, signals, bad input and access, against the real binaries.

use anticipate_contract::samples::{AdaptiveSample, DriveSample, FLAG_INPUT_REJECTED, Header};
use anticipate_contract::topics::Namespace;
use anticipate_ipc::ipc::{self, Ipc, Mode};
use anticipate_tests::*;
use rustix::process::Signal;
use std::process::Command;
use std::time::{Duration, Instant};

/// `launch` without the figures (these tests look at processes and files).
fn launch_quiet(ns: &str, out: &std::path::Path, extra: &[&str]) -> Proc {
    launch(ns, out, &[&["--no-plots"], extra].concat())
}

fn ns(s: &str) -> Namespace {
    Namespace::new(s).unwrap_or_default()
}

fn pid_of(service: &str, namespace: &str) -> u32 {
    let pids = processes_mentioning(&format!("--namespace {namespace} "));
    for p in pids {
        let cmd = std::fs::read(format!("/proc/{p}/cmdline")).unwrap_or_default();
        let exe = cmd
            .split(|b| *b == 0)
            .next()
            .map(|e| String::from_utf8_lossy(e).into_owned())
            .unwrap_or_default();
        if exe.ends_with(&format!("/{service}")) {
            return p;
        }
    }
    panic!("no {service} process in {namespace}");
}

fn kill(pid: u32, sig: Signal) {
    if let Some(p) = rustix::process::Pid::from_raw(pid as i32) {
        let _ = rustix::process::kill_process(p, sig);
    }
}

const LONG: &str = "[time]\nduration_s = 60.0\n";

fn assert_namespace_clean(name: &str) {
    let start = Instant::now();
    loop {
        let (n, s) = (ipc::live_nodes(&ns(name)), ipc::live_services(&ns(name)));
        if n.is_empty() && s.is_empty() {
            return;
        }
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "left behind in {name}: nodes {n:?}, services {s:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// kill -9 of any service: the launcher names it and the signal, stops the
/// rest, cleans the namespace and exits 1; the next launch just works.
#[test]
fn kill_9_of_any_service_is_reported_cleaned_up_and_the_next_launch_starts() {
    let tmp = tempdir();
    let scen = scenario_file(tmp.path(), "long.toml", LONG);
    for service in anticipate_contract::graph::Pipeline::REPORT.services() {
        let name = namespace(&format!("k9-{}", &service[..5]));
        let p = launch(
            &name,
            &tmp.path().join(service),
            &["--scenario", scen.to_str().unwrap_or_default()],
        );
        wait_until_up(&name);
        std::thread::sleep(Duration::from_millis(300));
        let t = Instant::now();
        kill(pid_of(service, &name), Signal::KILL);
        let out = p.wait();
        let took = t.elapsed();
        println!("{service}: launcher exited {took:?} after the kill");
        assert_eq!(code(&out.status), 1, "{service}: {}", show(&out));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(service) && err.contains("SIGKILL"),
            "{service}: {err}"
        );
        assert!(
            processes_mentioning(&format!("--namespace {name} ")).is_empty(),
            "{service}: processes left"
        );
        assert_namespace_clean(&name);
        let again = launch(
            &name,
            &tmp.path().join(format!("{service}-again")),
            &["--lockstep"],
        )
        .wait();
        assert_success(&format!("launch after kill -9 of {service}"), &again);
    }
}

/// A lock-step stage that stops making progress (frozen with SIGSTOP) does
/// not hang the launcher: after the stall timeout it ends the run, says
/// where every topic stood, stops everything and exits 1.
#[test]
fn a_stalled_lockstep_pipeline_is_ended_with_where_it_stood() {
    let tmp = tempdir();
    let scen = scenario_file(tmp.path(), "long.toml", "[time]\nduration_s = 6000.0\n");
    let name = namespace("stall");
    let p = launch_quiet(
        &name,
        &tmp.path().join("o"),
        &[
            "--lockstep",
            "--stall-timeout-s",
            "2",
            "--scenario",
            scen.to_str().unwrap_or_default(),
        ],
    );
    // Freeze it once rows are being written (the run has started).
    let partial = tmp.path().join("o").join("trace.csv.partial");
    let start = Instant::now();
    while std::fs::metadata(&partial).map_or(0, |m| m.len()) < 100_000 {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the run did not start"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    kill(pid_of("adaptive-response", &name), Signal::STOP);
    let out = p.wait();
    assert_eq!(code(&out.status), 1, "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("made no progress for 2 s") && err.contains("adaptive-response"),
        "{err}"
    );
    assert!(
        processes_mentioning(&format!("--namespace {name} ")).is_empty(),
        "processes left"
    );
    assert_namespace_clean(&name);
}

/// kill -9 of the launcher: the orphans leave by themselves, and the next
/// launch in the namespace cleans up after the launcher and starts.
#[test]
fn kill_9_of_the_launcher_makes_the_services_leave_and_the_next_launch_starts() {
    let tmp = tempdir();
    let scen = scenario_file(tmp.path(), "long.toml", LONG);
    let name = namespace("k9-launcher");
    let p = launch(
        &name,
        &tmp.path().join("a"),
        &["--scenario", scen.to_str().unwrap_or_default()],
    );
    wait_until_up(&name);
    p.signal(Signal::KILL);
    let _ = p.wait();
    let t = Instant::now();
    while !processes_mentioning(&format!("--namespace {name} ")).is_empty() {
        let left: Vec<String> = processes_mentioning(&format!("--namespace {name} "))
            .iter()
            .map(|p| std::fs::read_to_string(format!("/proc/{p}/stat")).unwrap_or_default())
            .collect();
        assert!(
            t.elapsed() < Duration::from_secs(5),
            "orphaned services still running after 5 s: {left:#?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    println!(
        "orphans gone {:?} after the launcher was killed",
        t.elapsed()
    );
    let again = launch_quiet(&name, &tmp.path().join("b"), &["--lockstep"]).wait();
    assert_success("launch after kill -9 of the launcher", &again);
    assert_namespace_clean(&name);
}

/// SIGINT (exit 130) and SIGHUP (exit 0) stop everything within a second and
/// leave valid outputs of the ticks collected so far.
#[test]
fn sigint_and_sighup_stop_everything_and_leave_valid_outputs() {
    let tmp = tempdir();
    let scen = scenario_file(tmp.path(), "long.toml", LONG);
    for (sig, want) in [(Signal::INT, 130), (Signal::HUP, 0)] {
        let name = namespace(&format!("sig{}", want));
        let dir = tmp.path().join(format!("o{want}"));
        let p = launch(
            &name,
            &dir,
            &["--scenario", scen.to_str().unwrap_or_default()],
        );
        wait_until_up(&name);
        wait_for_rows(&dir);
        let t = Instant::now();
        p.signal(sig);
        let out = p.wait();
        println!("{sig:?}: stopped in {:?}", t.elapsed());
        assert_eq!(code(&out.status), want, "{sig:?}: {}", show(&out));
        assert!(
            processes_mentioning(&format!("--namespace {name} ")).is_empty(),
            "{sig:?}: processes left"
        );
        assert_namespace_clean(&name);
        let trace = std::fs::read_to_string(dir.join("trace.csv")).unwrap_or_default();
        let rows = anticipate_model::output::read_trace(&trace)
            .unwrap_or_else(|e| panic!("{sig:?}: invalid trace: {e}"));
        assert!(!rows.is_empty());
        let summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap_or_default())
                .unwrap_or_default();
        assert_eq!(summary["ticks"].as_u64(), Some(rows.len() as u64));
    }
}

/// A user's own world process sends NaN: the stages never let it into their
/// state, flag the ticks concerned, and recover when finite samples return.
#[test]
fn non_finite_input_is_rejected_flagged_and_recovered_from() {
    let tmp = tempdir();
    let name = namespace("nan");
    let scen = scenario_file(
        tmp.path(),
        "s.toml",
        "[time]\nduration_s = 3.0\n[perception]\ndelay_ticks = 5\n",
    );
    let sc = scen.to_str().unwrap_or_default();
    let n = ns(&name);
    // This test is the world: it publishes drive samples itself.
    let me = Ipc::new(&n, "test-world", Mode::RealTime, ipc::buffer_for_delay(5))
        .unwrap_or_else(|e| panic!("{e}"));
    let adaptive = me
        .subscribe::<AdaptiveSample>("test", true, true)
        .unwrap_or_else(|e| panic!("{e}"));
    let mut drive = me
        .publish::<DriveSample>()
        .unwrap_or_else(|e| panic!("{e}"));
    let services: Vec<Proc> = [
        "delayed-perception",
        "adaptive-response",
        "anticipating-response",
        "event-detector",
    ]
    .iter()
    .map(|s| {
        let mut cmd = Command::new(bin(s));
        cmd.args(["--namespace", &name, "--scenario", sc]);
        Proc::spawn(s, cmd)
    })
    .collect();
    let start = Instant::now();
    while adaptive.publishers() == 0 {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "adaptive-response never came up"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    adaptive.connect().unwrap_or_else(|e| panic!("{e}"));
    let mut got: Vec<AdaptiveSample> = Vec::new();
    for k in 0..300u64 {
        let x = if (100..103).contains(&k) {
            [f64::NAN, 0.0, f64::INFINITY, 0.0]
        } else {
            [0.001 * k as f64, 0.0, 0.0, 0.0]
        };
        drive
            .send(DriveSample {
                header: Header {
                    tick: k,
                    ..Header::default()
                },
                x,
                u_applied: [0.0; 2],
            })
            .unwrap_or_else(|e| panic!("{e}"));
        drive.flush().unwrap_or_else(|e| panic!("{e}"));
        std::thread::sleep(Duration::from_millis(2));
        adaptive
            .drain(|a| {
                got.push(a);
                Ok::<_, ipc::TransferError>(())
            })
            .unwrap_or_else(|e| panic!("{e}"));
    }
    let t = Instant::now();
    while got.last().is_none_or(|a| a.header.tick < 299) && t.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(5));
        adaptive
            .drain(|a| {
                got.push(a);
                Ok::<_, ipc::TransferError>(())
            })
            .unwrap_or_else(|e| panic!("{e}"));
    }
    drop(services);
    assert_eq!(got.len(), 300, "adaptive samples received");
    for a in &got {
        let finite = a
            .ystar
            .iter()
            .chain(&a.alpha)
            .chain([&a.v])
            .all(|v| v.is_finite());
        assert!(finite, "tick {}: non-finite output {a:?}", a.header.tick);
    }
    let flagged: Vec<u64> = got
        .iter()
        .filter(|a| a.header.flags & FLAG_INPUT_REJECTED != 0)
        .map(|a| a.header.tick)
        .collect();
    // x(100..103) feed x_tau(105..108) and, through u, the percepts after them.
    assert!(
        flagged.contains(&105) && flagged.contains(&107),
        "flagged ticks {flagged:?}"
    );
    assert!(
        flagged.iter().all(|t| (104..=109).contains(t)),
        "flagged ticks {flagged:?}"
    );
    let late: Vec<(u64, u32)> = got[250..]
        .iter()
        .filter(|a| a.header.flags & FLAG_INPUT_REJECTED != 0)
        .map(|a| (a.header.tick, a.header.flags))
        .collect();
    assert!(late.is_empty(), "did not recover: {late:?}");
}

/// Someone else's service under one of our names, with another payload type:
/// a clear error at start-up naming the topic.
#[test]
fn a_foreign_payload_type_on_one_of_our_topics_is_a_clear_error_naming_it() {
    use iceoryx2::prelude::*;
    let tmp = tempdir();
    let name = namespace("foreign");
    let node = NodeBuilder::new()
        .config(&anticipate_ipc::ipc::config())
        .create::<ipc::Service>()
        .unwrap_or_else(|e| panic!("{e:?}"));
    let svc_name = ServiceName::new(&format!("{name}/drive")).unwrap_or_else(|e| panic!("{e:?}"));
    let _foreign = node
        .service_builder(&svc_name)
        .publish_subscribe::<u64>()
        .create()
        .unwrap_or_else(|e| panic!("{e:?}"));
    let out = launch_quiet(&name, &tmp.path().join("o"), &["--lockstep"]).wait();
    assert_eq!(code(&out.status), 1, "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&format!("{name}/drive")), "{err}");
    assert!(err.trim_end().lines().count() <= 2, "{err}");
}

/// Our shared memory and iceoryx2 files are the owning user's only. The one
/// exception is iceoryx2's machine-wide node counter (`*.global_mgmt`),
/// which iceoryx2 creates world-accessible on purpose: it holds a counter,
/// no data of ours.
#[test]
fn iceoryx2_files_of_a_run_are_readable_and_writable_by_the_owner_only() {
    use std::os::unix::fs::MetadataExt;
    let tmp = tempdir();
    let name = namespace("modes");
    let scen = scenario_file(tmp.path(), "s.toml", "[time]\nduration_s = 3.0\n");
    let p = launch(
        &name,
        &tmp.path().join("o"),
        &["--scenario", scen.to_str().unwrap_or_default()],
    );
    wait_until_up(&name);
    let mut checked = 0;
    let domain = anticipate_ipc::ipc::domain();
    let prefix = domain.prefix();
    let mut dirs = vec![std::path::PathBuf::from("/dev/shm"), domain.root_path()];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let Ok(m) = e.metadata() else { continue };
            if m.is_dir() {
                dirs.push(e.path());
            } else if e.file_name().to_string_lossy().starts_with(&prefix)
                && !e.file_name().to_string_lossy().ends_with(".global_mgmt")
                && m.uid() == rustix::process::getuid().as_raw()
            {
                assert_eq!(
                    m.mode() & 0o077,
                    0,
                    "{} has mode {:o}",
                    e.path().display(),
                    m.mode() & 0o777
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 10, "only {checked} iceoryx2 files found");
    assert_success("pipeline", &p.wait());
}
