//! `anticipate launch --restart`: a crashed service is restarted from its
//! checkpoint; in lock-step the trace stays byte-identical to an
//! uninterrupted run, in real time the pipeline recovers and counts what it
//! missed. Against the real binaries.

use anticipate_contract::graph::Pipeline;
use anticipate_tests::*;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// `anticipate launch --restart --no-plots`, with `ANTICIPATE_FAULT` when given.
fn launch_restartable(ns: &str, out: &Path, fault: Option<&str>, extra: &[&str]) -> Proc {
    let mut cmd = Command::new(bin("anticipate"));
    cmd.args([
        "launch",
        "--restart",
        "--no-plots",
        "--namespace",
        ns,
        "--out",
    ])
    .arg(out)
    .args(extra);
    if let Some(f) = fault {
        cmd.env("ANTICIPATE_FAULT", f);
    }
    Proc::spawn("anticipate launch --restart", cmd)
}

/// kill -9 of the process of `service` in namespace `ns`.
fn kill_9(ns: &str, service: &str) {
    signal_service(ns, service, rustix::process::Signal::KILL);
}

fn simulate(out: &Path, extra: &[&str]) -> Vec<u8> {
    let o = out.to_str().unwrap_or_default();
    assert_success(
        "simulate",
        &anticipate(&[&["simulate", "--no-plots", "--out", o], extra].concat()),
    );
    std::fs::read(out.join("trace.csv")).unwrap_or_default()
}

/// The one restart recorded in summary.json: (service, died at, resumed from).
fn the_restart(out: &Path) -> (String, Option<u64>, Option<u64>, Option<f64>) {
    let s = read_json(&out.join("summary.json"));
    let r = s["restarts"].as_array().cloned().unwrap_or_default();
    assert_eq!(r.len(), 1, "restarts: {r:?}");
    (
        r[0]["service"].as_str().unwrap_or_default().to_owned(),
        r[0]["died_at_tick"].as_u64(),
        r[0]["resumed_from_tick"].as_u64(),
        r[0]["recovery_ms"].as_f64(),
    )
}

/// Each service crashes once (SIGKILL of itself at a chosen tick: before
/// its second checkpoint, in the middle, near the end); the lock-step trace
/// equals `simulate`'s byte for byte.
#[test]
fn lockstep_trace_is_byte_identical_after_a_crash_of_any_service() {
    let tmp = tempdir();
    let reference = simulate(&tmp.path().join("ref"), &[]);
    let ticks = [5000, 17, 9990, 4321, 2500];
    for (service, tick) in Pipeline::REPORT.services().zip(ticks) {
        let out = tmp.path().join(service);
        let ns = namespace(&format!("rs-{}", &service[..5]));
        let fault = format!("{service}@{tick}");
        let o = launch_restartable(&ns, &out, Some(&fault), &["--lockstep"]).wait();
        assert_ran(&fault, &o, &out);
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(
            stdout.contains(&format!("RESTART: {service}")),
            "{fault}: {stdout}"
        );
        let (who, died, resumed, _) = the_restart(&out);
        assert_eq!(who, *service);
        println!("{fault}: died at {died:?}, resumed from {resumed:?}");
        // (`died` is what the collector had received; the stage may have
        // sent, and checkpointed, a little more.)
        assert!(resumed.is_some(), "{fault}: no checkpoint to resume from");
        let trace = std::fs::read(out.join("trace.csv")).unwrap_or_default();
        assert!(
            trace == reference,
            "{fault}: trace.csv differs from simulate's"
        );
    }
}

/// The same for the event detector with our `peak-ratio` detector on
/// noisy perception: its running maxima survive the checkpoint.
#[test]
fn lockstep_trace_is_byte_identical_after_a_crash_with_the_peak_ratio_detector() {
    let tmp = tempdir();
    let scen = scenario_file(
        tmp.path(),
        "peak.toml",
        "[perception]\nnoise_std = 0.02\n[detector]\nmethod = \"peak-ratio\"\n",
    );
    let s = scen.to_str().unwrap_or_default();
    let reference = simulate(&tmp.path().join("ref"), &["--scenario", s]);
    let out = tmp.path().join("ls");
    let fault = "event-detector@3370";
    let o = launch_restartable(
        &namespace("rs-peak"),
        &out,
        Some(fault),
        &["--lockstep", "--scenario", s],
    )
    .wait();
    assert_ran(fault, &o, &out);
    let (who, _, resumed, _) = the_restart(&out);
    assert_eq!(who, "event-detector");
    assert!(resumed.is_some(), "no checkpoint to resume from");
    let trace = std::fs::read(out.join("trace.csv")).unwrap_or_default();
    assert!(trace == reference, "trace.csv differs from simulate's");
    let j = read_json(&out.join("summary.json"));
    assert_eq!(j["events"].as_array().map(Vec::len), Some(2), "{j}");
}

/// With the camera (the report's run seen through pixels, cut to 12 s):
/// the tracker crashes, and the world, which renders the frames, crashes;
/// each is restarted from its checkpoint (the world renders the frames
/// since the tracker's checkpoint again, to the byte) and the lock-step
/// trace equals `simulate`'s with the camera byte for byte.
#[test]
fn lockstep_trace_is_byte_identical_after_a_crash_with_the_camera() {
    let tmp = tempdir();
    let scen = scenario_file(tmp.path(), "camera.toml", &camera_toml_for(12.0));
    let s = scen.to_str().unwrap_or_default();
    let reference = simulate(&tmp.path().join("ref"), &["--scenario", s]);
    for (service, tick) in [("ball-tracker", 517), ("world-simulator", 733)] {
        let out = tmp.path().join(service);
        let fault = format!("{service}@{tick}");
        let ns = namespace(&format!("rs-cam-{}", &service[..5]));
        let o = launch_restartable(&ns, &out, Some(&fault), &["--lockstep", "--scenario", s]);
        let o = o.wait();
        assert_ran(&fault, &o, &out);
        let (who, died, resumed, _) = the_restart(&out);
        assert_eq!(who, service);
        println!("{fault}: died at {died:?}, resumed from {resumed:?}");
        assert!(resumed.is_some(), "{fault}: no checkpoint to resume from");
        let trace = std::fs::read(out.join("trace.csv")).unwrap_or_default();
        assert!(
            trace == reference,
            "{fault}: trace.csv differs from simulate's"
        );
        let j = read_json(&out.join("summary.json"));
        assert_eq!(j["camera"]["frames"].as_u64(), Some(1200), "{j}");
    }
}

/// Two neighbours crash at once (adaptive-response and one of its readers,
/// on the same percept sample): one is restarted while the other is still
/// dead, then the other; the lock-step trace still equals `simulate`'s.
/// Which death the launcher notices first is up to the machine: when the
/// reader's comes first and its upstream dies while the reader is being
/// restarted (it finds the upstream's topic gone and exits), the reader's restart
/// is taken back and both are restarted, upstream first. Also the reader
/// crashing first and its upstream a hundred ticks later, after the
/// reader's restart is done.
#[test]
fn lockstep_trace_is_byte_identical_after_two_services_crash_at_once() {
    let tmp = tempdir();
    let reference = simulate(&tmp.path().join("ref"), &[]);
    for (tag, fault) in [
        ("two", "adaptive-response@6000,anticipating-response@6000"),
        ("down", "anticipating-response@5000,adaptive-response@5100"),
    ] {
        two_crash(tmp.path(), tag, fault, &reference);
    }
}

fn two_crash(tmp: &Path, tag: &str, fault: &str, reference: &[u8]) {
    let out = tmp.join(tag);
    let ns = namespace(&format!("rs-{tag}"));
    let o = launch_restartable(&ns, &out, Some(fault), &["--lockstep"]).wait();
    assert_ran(fault, &o, &out);
    let s = read_json(&out.join("summary.json"));
    let mut who: Vec<String> = s["restarts"]
        .as_array()
        .cloned()
        .unwrap_or_default()
        .iter()
        .map(|r| r["service"].as_str().unwrap_or_default().to_owned())
        .collect();
    who.sort();
    assert_eq!(who, ["adaptive-response", "anticipating-response"], "{s}");
    let trace = std::fs::read(out.join("trace.csv")).unwrap_or_default();
    assert!(
        trace == reference,
        "{fault}: trace.csv differs from simulate's"
    );
}

/// A kill -9 from outside, at a moment nobody chose, during a long
/// lock-step run: the trace still equals `simulate`'s.
#[test]
fn lockstep_survives_an_external_kill_9() {
    let tmp = tempdir();
    let scen = scenario_file(tmp.path(), "long.toml", "[time]\nduration_s = 600.0\n");
    let s = scen.to_str().unwrap_or_default();
    let reference = simulate(&tmp.path().join("ref"), &["--scenario", s]);
    let out = tmp.path().join("o");
    let ns = namespace("rs-ext");
    let p = launch_restartable(&ns, &out, None, &["--lockstep", "--scenario", s]);
    // Kill once the stage has checkpointed some way into the run.
    let dir = anticipate_ipc::stage::checkpoint_dir(
        &anticipate_contract::topics::Namespace::new(&ns).unwrap_or_default(),
    );
    let ckpt = dir.join("adaptive-response.ckpt");
    let start = Instant::now();
    while anticipate_ipc::stage::checkpoint_tick(&ckpt).is_none_or(|t| t < 5000) {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "no checkpoint came"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    kill_9(&ns, "adaptive-response");
    let o = p.wait();
    assert_ran("launch --restart after kill -9", &o, &out);
    assert!(!dir.exists(), "the checkpoints are removed at the end");
    let (who, died, resumed, _) = the_restart(&out);
    println!("killed {who} at tick {died:?}; resumed from {resumed:?}");
    assert_eq!(who, "adaptive-response");
    let trace = std::fs::read(out.join("trace.csv")).unwrap_or_default();
    assert!(trace == reference, "trace.csv differs from simulate's");
}

/// Real time: kill -9 of the anticipating response mid-run. The launcher
/// restarts it, the run goes on to its end, the restart is recorded with
/// its recovery time, and every tick is either in trace.csv or counted as
/// incomplete.
#[test]
fn realtime_recovers_from_a_kill_9_and_counts_what_it_missed() {
    let tmp = tempdir();
    let scen = scenario_file(tmp.path(), "short.toml", SHORT_SCENARIO);
    let out = tmp.path().join("o");
    let ns = namespace("rs-rt");
    let p = launch_restartable(
        &ns,
        &out,
        None,
        &["--scenario", scen.to_str().unwrap_or_default()],
    );
    wait_until_up(&ns);
    std::thread::sleep(Duration::from_millis(2000));
    kill_9(&ns, "anticipating-response");
    let o = p.wait();
    assert_ran("real-time launch --restart after kill -9", &o, &out);
    let (who, died, _, recovery) = the_restart(&out);
    let s = read_json(&out.join("summary.json"));
    let (ticks, incomplete, misses) = (
        s["ticks"].as_u64().unwrap_or(0),
        s["rows_incomplete"].as_u64().unwrap_or(0),
        s["deadline_misses"].as_u64().unwrap_or(0),
    );
    println!(
        "{who} died at {died:?}; output back after {recovery:?} ms; rows {ticks}, incomplete {incomplete}, deadline misses {misses}"
    );
    assert_eq!(who, "anticipating-response");
    assert!(
        recovery.is_some(),
        "the restarted service's output never came back"
    );
    assert_eq!(ticks + incomplete, 600, "every tick is a row or counted");
    // The run went on after the crash: its last rows are there.
    let text = std::fs::read_to_string(out.join("trace.csv")).unwrap_or_default();
    let rows = anticipate_model::output::read_trace(&text).unwrap_or_default();
    assert_eq!(rows.last().map(|r| r.tick), Some(599));
}

/// A malformed fault-injection variable is refused before anything starts.
#[test]
fn a_bad_fault_variable_is_refused() {
    let tmp = tempdir();
    let out = tmp.path().join("o");
    let o = launch_restartable("rs-bad", &out, Some("nobody@12"), &["--lockstep"]).wait();
    assert_eq!(code(&o.status), 2, "{}", show(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("ANTICIPATE_FAULT"), "{err}");
    assert!(!out.exists(), "nothing is written");
}
