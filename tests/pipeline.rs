//! The five-process pipeline, end to end: real binaries, real iceoryx2.

use anticipate_contract::topics::Namespace;
use anticipate_ipc::ipc;
use anticipate_tests::*;
use std::time::{Duration, Instant};

fn read(p: &std::path::Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()))
}

fn summary(dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_slice(&read(&dir.join("summary.json")))
        .unwrap_or_else(|e| panic!("summary.json: {e}"))
}

/// Contract: the lock-step pipeline's trace.csv equals the in-process run's,
/// and a second lock-step run's, byte for byte.
#[test]
fn lockstep_pipeline_trace_is_byte_identical_to_simulate_and_to_a_second_run() {
    let tmp = tempdir();
    let (a, b, sim) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("sim"),
    );
    let ns = namespace("lockstep");
    let out = launch(&ns, &a, &["--lockstep"]).wait();
    assert_success("lock-step run", &out);
    let out2 = launch(&ns, &b, &["--lockstep"]).wait();
    assert_success("second lock-step run", &out2);
    let s = anticipate(&["simulate", "--out", sim.to_str().unwrap_or_default()]);
    assert_success("simulate", &s);
    let (ta, tb, ts) = (
        read(&a.join("trace.csv")),
        read(&b.join("trace.csv")),
        read(&sim.join("trace.csv")),
    );
    assert_eq!(ta.len(), ts.len(), "trace sizes differ\n{}", logs(&a));
    assert!(ta == ts, "lock-step trace differs from simulate's");
    assert!(ta == tb, "two lock-step traces differ");
    let j = summary(&a);
    assert_eq!(j["mode"], "lockstep");
    assert_eq!(j["ticks"], 10_000);
    assert_eq!(j["events"].as_array().map(Vec::len), Some(2), "{j}");
}

/// A real-time run may differ from lock-step only where a deadline was missed.
#[test]
fn realtime_run_brings_up_all_five_and_matches_lockstep_when_no_deadline_is_missed() {
    let tmp = tempdir();
    let scen = scenario_file(tmp.path(), "short.toml", SHORT_SCENARIO);
    let (rt, ls) = (tmp.path().join("rt"), tmp.path().join("ls"));
    let sc = scen.to_str().unwrap_or_default();
    let out = launch(&namespace("realtime"), &rt, &["--scenario", sc]).wait();
    assert_success("real-time run", &out);
    for s in anticipate_contract::graph::Pipeline::REPORT.services() {
        let log =
            std::fs::read_to_string(rt.join("logs").join(format!("{s}.log"))).unwrap_or_default();
        assert!(
            log.contains(&format!("{s}: done")),
            "{s} did not finish its run:\n{log}"
        );
    }
    let out = launch(
        &namespace("realtime-ls"),
        &ls,
        &["--scenario", sc, "--lockstep"],
    )
    .wait();
    assert_success("lock-step run", &out);
    let j = summary(&rt);
    let misses = j["deadline_misses"].as_u64().unwrap_or(u64::MAX);
    println!(
        "real-time run of {} ticks: {misses} deadline misses",
        j["ticks"]
    );
    assert_eq!(j["mode"], "realtime");
    assert_eq!(j["ticks"], 600);
    let jl = summary(&ls);
    if misses == 0 {
        assert!(
            read(&rt.join("trace.csv")) == read(&ls.join("trace.csv")),
            "no deadline missed, yet traces differ"
        );
        assert_eq!(j["events"], jl["events"]);
        assert_eq!(j["alpha_final"], jl["alpha_final"]);
    }
    let events = j["events"].as_array().cloned().unwrap_or_default();
    assert!(!events.is_empty(), "no event found: {j}");
}

/// SIGTERM stops everything within a second and leaves nothing of the namespace.
#[test]
fn sigterm_to_the_launcher_leaves_no_process_and_no_iceoryx2_resource_behind() {
    let tmp = tempdir();
    let ns = namespace("sigterm");
    let out_dir = tmp.path().join("o");
    let p = launch(&ns, &out_dir, &[]);
    // Wait until the run is under way (all services connected).
    let start = Instant::now();
    while ipc::live_nodes(&Namespace::new(&ns).unwrap_or_default()).len() < 6 {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "the pipeline never came up"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    wait_for_rows(&out_dir);
    let t = Instant::now();
    p.signal(rustix::process::Signal::TERM);
    let out = p.wait();
    println!("stopped {:?} after SIGTERM", t.elapsed());
    assert_eq!(code(&out.status), 0, "{}", show(&out));
    let ns2 = Namespace::new(&ns).unwrap_or_default();
    assert!(
        ipc::live_nodes(&ns2).is_empty(),
        "nodes left: {:?}",
        ipc::live_nodes(&ns2)
    );
    assert!(
        ipc::live_services(&ns2).is_empty(),
        "services left: {:?}",
        ipc::live_services(&ns2)
    );
    assert!(
        processes_mentioning(&format!("--namespace {ns} ")).is_empty(),
        "processes left"
    );
    // What was collected so far is a valid trace: header plus whole rows.
    let trace = String::from_utf8(read(&out_dir.join("trace.csv"))).unwrap_or_default();
    assert!(
        trace.ends_with('\n') && trace.lines().count() > 1,
        "trace:\n{trace}"
    );
    assert!(trace.lines().all(|l| l.split(',').count() == 28));
}

/// Two pipelines side by side, each its own namespace, each its own result.
#[test]
fn two_pipelines_under_different_namespaces_do_not_see_each_other() {
    let tmp = tempdir();
    let slow = scenario_file(tmp.path(), "d30.toml", "[perception]\ndelay_ticks = 30\n");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let pa = launch(&namespace("pair-a"), &a, &["--lockstep"]);
    let pb = launch(
        &namespace("pair-b"),
        &b,
        &[
            "--lockstep",
            "--scenario",
            slow.to_str().unwrap_or_default(),
        ],
    );
    let (oa, ob) = (pa.wait(), pb.wait());
    assert_success("pipeline a", &oa);
    assert_success("pipeline b", &ob);
    let (sa, sb) = (tmp.path().join("sa"), tmp.path().join("sb"));
    assert_success(
        "simulate a",
        &anticipate(&["simulate", "--out", sa.to_str().unwrap_or_default()]),
    );
    let sc = slow.to_str().unwrap_or_default();
    assert_success(
        "simulate b",
        &anticipate(&[
            "simulate",
            "--scenario",
            sc,
            "--out",
            sb.to_str().unwrap_or_default(),
        ]),
    );
    assert!(
        read(&a.join("trace.csv")) == read(&sa.join("trace.csv")),
        "pipeline a saw foreign samples"
    );
    assert!(
        read(&b.join("trace.csv")) == read(&sb.join("trace.csv")),
        "pipeline b saw foreign samples"
    );
}

#[test]
fn a_second_pipeline_in_a_namespace_in_use_is_refused_and_the_first_is_unaffected() {
    let tmp = tempdir();
    let ns = namespace("busy");
    let first = launch(&ns, &tmp.path().join("first"), &[]);
    let start = Instant::now();
    while ipc::live_nodes(&Namespace::new(&ns).unwrap_or_default()).len() < 6 {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "the first pipeline never came up"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let second = launch(&ns, &tmp.path().join("second"), &["--lockstep"]).wait();
    // Bad input (issue #37): exit 2, with nothing written (tests/bad_input.rs).
    assert_eq!(code(&second.status), 2, "{}", show(&second));
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(err.contains(&format!("namespace {ns} is in use")), "{err}");
    assert_eq!(
        ipc::live_nodes(&Namespace::new(&ns).unwrap_or_default()).len(),
        6,
        "the first pipeline was disturbed"
    );
    first.signal(rustix::process::Signal::TERM);
    assert_eq!(code(&first.wait().status), 0);
}

/// Contract: with sensor noise, lock-step is still byte-identical to the
/// in-process run for the same seed, and another seed gives another trace.
#[test]
fn noisy_lockstep_run_is_byte_identical_to_simulate_for_the_same_seed() {
    let tmp = tempdir();
    let noisy = scenario_file(
        tmp.path(),
        "n.toml",
        "[perception]\nnoise_std = 0.001\nseed = 7\n",
    );
    let other = scenario_file(
        tmp.path(),
        "m.toml",
        "[perception]\nnoise_std = 0.001\nseed = 8\n",
    );
    let (ls, sim, sim2) = (
        tmp.path().join("ls"),
        tmp.path().join("sim"),
        tmp.path().join("sim2"),
    );
    let n = noisy.to_str().unwrap_or_default();
    let out = launch(
        &namespace("noise"),
        &ls,
        &["--lockstep", "--scenario", n, "--no-plots"],
    )
    .wait();
    assert_success("noisy lock-step run", &out);
    assert_success(
        "simulate",
        &anticipate(&[
            "simulate",
            "--scenario",
            n,
            "--out",
            sim.to_str().unwrap_or_default(),
            "--no-plots",
        ]),
    );
    let o = other.to_str().unwrap_or_default();
    assert_success(
        "simulate",
        &anticipate(&[
            "simulate",
            "--scenario",
            o,
            "--out",
            sim2.to_str().unwrap_or_default(),
            "--no-plots",
        ]),
    );
    let (a, b, c) = (
        read(&ls.join("trace.csv")),
        read(&sim.join("trace.csv")),
        read(&sim2.join("trace.csv")),
    );
    assert!(a == b, "noisy lock-step trace differs from simulate's");
    assert!(b != c, "the seed changes nothing");
}

/// Contract: every detector method runs the same in the pipeline as in
/// process (`bocpd` at the threshold `anticipate evaluate` calibrated).
#[test]
fn lockstep_with_the_other_detectors_is_byte_identical_to_simulate() {
    let tmp = tempdir();
    for (method, extra) in [
        ("peak-ratio", ""),
        ("smooth-peak-ratio", "false_alarms_per_hour = 9.3\n"),
        ("chi2", ""),
        ("bocpd", "threshold = 0.9\n"),
    ] {
        let scen = scenario_file(
            tmp.path(),
            &format!("{method}.toml"),
            &format!("[perception]\nnoise_std = 0.01\n[detector]\nmethod = \"{method}\"\n{extra}"),
        );
        let sc = scen.to_str().unwrap_or_default();
        let (ls, sim) = (
            tmp.path().join(format!("ls-{method}")),
            tmp.path().join(format!("sim-{method}")),
        );
        assert_success(
            "lock-step",
            &launch(
                &namespace(method),
                &ls,
                &["--lockstep", "--scenario", sc, "--no-plots"],
            )
            .wait(),
        );
        assert_success(
            "simulate",
            &anticipate(&[
                "simulate",
                "--scenario",
                sc,
                "--out",
                sim.to_str().unwrap_or_default(),
                "--no-plots",
            ]),
        );
        assert!(
            read(&ls.join("trace.csv")) == read(&sim.join("trace.csv")),
            "{method}: lock-step trace differs from simulate's"
        );
        let j = summary(&ls);
        assert_eq!(
            j["events"].as_array().map(Vec::len),
            Some(2),
            "{method} on the noisy paper scenario: {j}"
        );
        assert_eq!(j["detector_method"], method, "{j}");
    }
}
