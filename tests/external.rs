//! External stages: `launch --external` waits for processes someone else
//! starts (our binaries by hand, or a process in another language), names
//! what is missing, notices one that disappears, and changes nothing else.

use anticipate_tests::*;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()))
}

fn simulate_trace(dir: &Path, scenario: Option<&Path>) -> Vec<u8> {
    read(&simulate_into(&dir.join("sim"), scenario))
}

/// A service binary started by hand: no launcher's environment at all.
fn by_hand(service: &str, args: &[&str]) -> Proc {
    let mut cmd = Command::new(bin(service));
    cmd.env_clear().args(args);
    Proc::spawn(service, cmd)
}

/// Contract: world-simulator run by hand as the external world of a
/// lock-step launch (started after the launcher, and in a second run
/// before it) gives the trace of `simulate`, byte for byte.
#[test]
fn an_external_world_run_by_hand_gives_simulates_trace_in_lockstep() {
    let tmp = tempdir();
    let sim = simulate_trace(tmp.path(), None);
    for (i, world_first) in [false, true].into_iter().enumerate() {
        let ns = namespace(&format!("ext{i}"));
        let out = tmp.path().join(format!("o{i}"));
        let world =
            world_first.then(|| by_hand("world-simulator", &["--namespace", &ns, "--lockstep"]));
        if world_first {
            std::thread::sleep(Duration::from_millis(300));
        }
        let l = launch(
            &ns,
            &out,
            &["--lockstep", "--no-plots", "--external", "world-simulator"],
        );
        let world = world
            .unwrap_or_else(|| by_hand("world-simulator", &["--namespace", &ns, "--lockstep"]));
        let run = l.wait();
        assert_success("launch --external world-simulator", &run);
        assert_success("world-simulator by hand", &world.wait());
        let trace = read(&out.join("trace.csv"));
        assert!(
            trace == sim,
            "world first: {world_first}: trace differs from simulate's\n{}",
            logs(&out)
        );
        // The launcher spawned the others only.
        assert!(!out.join("logs/world-simulator.log").exists());
        assert!(out.join("logs/delayed-perception.log").exists());
    }
}

/// Contract: an external service that never comes is named with what is
/// missing when the connect timeout is up; exit 1, nothing left running.
#[test]
fn a_missing_external_service_is_named_with_what_is_missing() {
    let tmp = tempdir();
    let ns = namespace("extmiss");
    let t0 = Instant::now();
    let out = launch(
        &ns,
        &tmp.path().join("o"),
        &[
            "--lockstep",
            "--external",
            "world-simulator",
            "--connect-timeout-s",
            "1",
        ],
    )
    .wait();
    assert_eq!(code(&out.status), 1, "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!(
            "world-simulator (external) did not connect within 1 s: no publisher on {ns}/drive yet"
        )),
        "{err}"
    );
    assert!(t0.elapsed() < Duration::from_secs(10));
    assert!(processes_mentioning(&format!("--namespace {ns} ")).is_empty());
    let bad = anticipate(&[
        "launch",
        "--external",
        "camera",
        "--out",
        tmp.path().join("b").to_str().unwrap_or_default(),
    ]);
    assert_eq!(code(&bad.status), 2, "{}", show(&bad));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("\"camera\" is not a service"));
}

/// Contract: an external process that disappears mid-run (kill -9) is
/// noticed through iceoryx2's node liveness and named within a second; the
/// run ends as with a crash of our own (exit 1, outputs written, the others
/// stopped).
#[test]
fn an_external_service_that_dies_is_named_within_a_second() {
    let tmp = tempdir();
    let ns = namespace("extdie");
    let out = tmp.path().join("o");
    let scen = scenario_file(tmp.path(), "s.toml", SHORT_SCENARIO);
    let l = launch(
        &ns,
        &out,
        &[
            "--no-plots",
            "--external",
            "event-detector",
            "--scenario",
            scen.to_str().unwrap_or_default(),
        ],
    );
    let det = by_hand(
        "event-detector",
        &[
            "--namespace",
            &ns,
            "--scenario",
            scen.to_str().unwrap_or_default(),
        ],
    );
    wait_until_up(&ns);
    std::thread::sleep(Duration::from_millis(1500));
    det.signal(rustix::process::Signal::KILL);
    let killed = Instant::now();
    let run = l.wait();
    let took = killed.elapsed();
    assert_eq!(code(&run.status), 1, "{}", show(&run));
    let err = String::from_utf8_lossy(&run.stderr);
    // Either of its topics (iceoryx2 removes the dead node's ports one by one).
    assert!(
        ["detection", "events"]
            .iter()
            .any(|t| err.contains(&format!(
                "event-detector (external) is gone: no publisher on {ns}/{t} any more"
            ))),
        "{err}"
    );
    // Noticed within a second, then the others stopped (at most ~2 s more).
    assert!(took < Duration::from_secs(4), "took {took:?}");
    assert!(out.join("summary.json").is_file() && out.join("trace.csv").is_file());
    assert!(processes_mentioning(&format!("--namespace {ns} ")).is_empty());
}

/// Contract: `--restart` restarts the services the launcher spawned, with
/// an external service in the run: lock-step stays identical to simulate;
/// a crashed service next to an external one is not restarted, and the
/// message says why.
#[test]
fn restart_works_beside_an_external_service_and_refuses_next_to_one() {
    let tmp = tempdir();
    let sim = simulate_trace(tmp.path(), None);
    // A lock-step --restart run with event-detector by hand and a crash of `fault`.
    let run_with = |tag: &str, fault: &str| {
        let ns = namespace(tag);
        let out = tmp.path().join(tag);
        let mut cmd = Command::new(bin("anticipate"));
        cmd.args([
            "launch",
            "--namespace",
            &ns,
            "--lockstep",
            "--restart",
            "--no-plots",
        ])
        .args(["--external", "event-detector", "--out"])
        .arg(&out)
        .env("ANTICIPATE_FAULT", fault);
        let l = Proc::spawn("anticipate launch", cmd);
        let det = by_hand("event-detector", &["--namespace", &ns, "--lockstep"]);
        (l.wait(), det, out)
    };
    let (run, det, out) = run_with("extrst", "world-simulator@3000");
    assert_ran("restart beside an external event-detector", &run, &out);
    assert_success("event-detector by hand", &det.wait());
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(
        summary["restarts"].as_array().map(Vec::len),
        Some(1),
        "{summary}"
    );
    assert!(
        read(&out.join("trace.csv")) == sim,
        "trace differs after the restart"
    );

    let (run, det, _) = run_with("extnext", "adaptive-response@3000");
    drop(det);
    assert_eq!(code(&run.status), 1, "{}", show(&run));
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("adaptive-response was killed by signal 9 (SIGKILL) and was not restarted: its neighbour event-detector is external"),
        "{err}"
    );
}

/// Contract: a spawned service that starts but never opens its ports is
/// named with what is missing of it.
#[test]
fn a_spawned_service_that_never_connects_is_named_with_what_is_missing() {
    use std::os::unix::fs::PermissionsExt;
    let tmp = tempdir();
    let bins = tmp.path().join("bin");
    std::fs::create_dir_all(&bins).unwrap_or_else(|e| panic!("{e}"));
    for b in [
        "anticipate",
        "world-simulator",
        "adaptive-response",
        "anticipating-response",
        "event-detector",
    ] {
        std::os::unix::fs::symlink(bin(b), bins.join(b)).unwrap_or_else(|e| panic!("{e}"));
    }
    let stuck = bins.join("delayed-perception");
    std::fs::write(&stuck, "#!/bin/sh\nsleep 30\n").unwrap_or_else(|e| panic!("{e}"));
    std::fs::set_permissions(&stuck, std::fs::Permissions::from_mode(0o755))
        .unwrap_or_else(|e| panic!("{e}"));
    let ns = namespace("stuck");
    let out = launch(
        &ns,
        &tmp.path().join("o"),
        &[
            "--bin-dir",
            bins.to_str().unwrap_or_default(),
            "--connect-timeout-s",
            "1",
            "--no-plots",
        ],
    )
    .wait();
    assert_eq!(code(&out.status), 1, "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!(
            "delayed-perception did not connect within 1 s: not subscribed to {ns}/drive yet"
        )),
        "{err}"
    );
}
