//! Every bad input of issue #37's item 4 gets its own clear answer: a
//! recording that joined its run late (in both modes), a replay whose
//! launcher is gone, a topic the run does not have, a namespace in use,
//! and a missing scenario file whose cause is said once.

use anticipate_tests::*;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

fn s(p: &Path) -> &str {
    p.to_str().unwrap_or_default()
}

/// A replay of `file` into a launcher of `scenario` with an external world
/// (real time, or lock-step with `lockstep`): it exits 2 up front, naming
/// the file's first tick, and leaves the launcher waiting for its world.
fn refused_as_late(
    dir: &Path,
    tag: &str,
    scenario: &Path,
    file: &Path,
    first: u64,
    lockstep: bool,
) {
    let ns = namespace(tag);
    let mut extra = vec![
        "--external",
        "world-simulator",
        "--no-plots",
        "--scenario",
        s(scenario),
    ];
    if lockstep {
        extra.push("--lockstep");
    }
    let l = launch(&ns, &dir.join(tag), &extra);
    let out = anticipate(&["replay", s(file), "--namespace", &ns, "--wait-s", "30"]);
    assert_eq!(code(&out.status), 2, "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!(
            "it begins at tick {first} (the recorder joined its run late)"
        )) && err.contains("launch --wait-for-tools 1, and record --lossless"),
        "{err}"
    );
    drop(l);
}

/// Contract: a recording made by a real `record` that joined a real-time
/// run late (its first tick is not 0) is refused up front, exit 2, naming
/// its first tick and how to record from tick 0, by a real-time launcher
/// and by a lock-step one (before, the first ran 0 ticks and exited 0, the
/// second stalled for 60 s).
#[test]
fn a_recording_that_joined_its_run_late_is_refused_in_both_modes() {
    let tmp = tempdir();
    let dir = tmp.path();
    let scen = scenario_file(dir, "s.toml", "[time]\nduration_s = 5.0\n");
    let ns = namespace("late");
    let l = launch(
        &ns,
        &dir.join("rec"),
        &["--no-plots", "--scenario", s(&scen)],
    );
    wait_until_up(&ns);
    std::thread::sleep(Duration::from_millis(1500));
    let file = dir.join("late.mcap");
    let rec = anticipate(&["record", "--namespace", &ns, "--out", s(&file)]);
    assert_success("record", &rec);
    assert_success("the recorded run", &l.wait());
    let said = String::from_utf8_lossy(&rec.stderr);
    let first: u64 = said
        .split("recorded from tick ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("record did not say it joined late: {said}"));
    assert!(first > 0, "{said}");
    // The drive's first tick, which the refusal names, is the recorder's
    // first of that topic: at most the latest first tick record reported.
    let ticks = String::from_utf8_lossy(&rec.stderr).into_owned();
    let drive_first: u64 = ticks
        .lines()
        .find(|l| l.contains(&format!("{ns}/drive ")))
        .and_then(|l| l.split_whitespace().last())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no drive row in: {ticks}"));
    assert!(drive_first > 0 && drive_first <= first, "{ticks}");
    refused_as_late(dir, "late-rt", &scen, &file, drive_first, false);
    refused_as_late(dir, "late-ls", &scen, &file, drive_first, true);
}

/// Contract: a replay waiting for its launcher to start exits 1 at once
/// when the launcher is gone (it waited for its start-up timeout before,
/// and with `--start-timeout-s 600` only the watchdog would end it).
#[test]
fn a_replay_whose_launcher_is_gone_exits_at_once() {
    let tmp = tempdir();
    let dir = tmp.path();
    let scen = scenario_file(dir, "s.toml", "[time]\nduration_s = 2.0\n");
    let file = simulate_recording(dir, &scen);
    let ns = namespace("gone");
    // The launcher waits for a tool on drive that never comes: it never starts.
    let l = launch(
        &ns,
        &dir.join("gone"),
        &[
            "--lockstep",
            "--external",
            "world-simulator",
            "--wait-for-tools",
            "1",
            "--no-plots",
            "--scenario",
            s(&scen),
            "--connect-timeout-s",
            "600",
        ],
    );
    let mut cmd = Command::new(bin("anticipate"));
    cmd.args(["replay", s(&file), "--namespace", &ns, "--wait-s", "30"])
        .args(["--start-timeout-s", "600"]);
    let rep = Proc::spawn("replay", cmd);
    let t0 = std::time::Instant::now();
    let ns_ = anticipate_contract::topics::Namespace::new(&ns).unwrap_or_default();
    // The replay is up once its node is.
    while !anticipate_ipc::ipc::live_nodes(&ns_)
        .iter()
        .any(|n| n.contains("/replay-"))
    {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the replay never came up"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
    l.signal(rustix::process::Signal::TERM);
    let out = rep.wait();
    assert_eq!(code(&out.status), 1, "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!(
            "the launcher under {ns} has exited: nothing reads this replay any more"
        )),
        "{err}"
    );
    drop(l);
}

/// A lossless recording of drive and truth of a lock-step run of `scenario`.
fn simulate_recording(dir: &Path, scenario: &Path) -> std::path::PathBuf {
    let ns = namespace("gone-rec");
    let l = launch(
        &ns,
        &dir.join("rec"),
        &[
            "--lockstep",
            "--wait-for-tools",
            "1",
            "--no-plots",
            "--scenario",
            s(scenario),
        ],
    );
    let file = dir.join("run.mcap");
    let rec = anticipate(&[
        "record",
        "--namespace",
        &ns,
        "--lossless",
        "--wait-s",
        "10",
        "--out",
        s(&file),
        "--topics",
        "drive,truth",
    ]);
    assert_success("record --lossless", &rec);
    assert_success("the recorded run", &l.wait());
    file
}

/// Contract: tapping a topic the running pipeline does not have (the
/// camera's, of a run without one) says so, exit 2, instead of "no
/// pipeline is running"; a second launch in a namespace in use exits 2
/// with nothing written to its output folder.
#[test]
fn a_topic_the_run_lacks_and_a_namespace_in_use_are_bad_input() {
    let scenario = SHORT_SCENARIO.replace("duration_s = 6.0", "duration_s = 30.0");
    let (tmp, ns, pipeline) = running_pipeline("lacks", &scenario);
    // The run's facts are published a moment after its nodes are up.
    let t0 = std::time::Instant::now();
    for topic in ["measured", "frame"] {
        let out = loop {
            let out = anticipate(&["tap", topic, "--namespace", &ns, "--count", "1"]);
            if code(&out.status) == 2 || t0.elapsed() > Duration::from_secs(20) {
                break out;
            }
            std::thread::sleep(Duration::from_millis(100));
        };
        assert_eq!(code(&out.status), 2, "tap {topic}: {}", show(&out));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(&format!(
                "the pipeline under {ns} has no topic {topic:?} (it runs without a camera"
            )) && err.contains("its topics are drive, truth,"),
            "{err}"
        );
    }
    let second = tmp.path().join("second");
    let out = anticipate(&[
        "launch",
        "--namespace",
        &ns,
        "--out",
        s(&second),
        "--no-plots",
    ]);
    assert_eq!(code(&out.status), 2, "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("namespace {ns} is in use by a running pipeline")),
        "{err}"
    );
    let left: Vec<_> = std::fs::read_dir(&second)
        .map(|d| d.flatten().map(|e| e.path()).collect())
        .unwrap_or_default();
    assert!(left.is_empty(), "the refused launch wrote {left:?}");
    drop(pipeline);
}

/// Contract: a scenario file that cannot be read is named with the
/// operating system's reason, said once.
#[test]
fn a_missing_scenario_file_says_its_cause_once() {
    let tmp = tempdir();
    let missing = tmp.path().join("nope.toml");
    for cmd in ["simulate", "launch"] {
        let out = anticipate(&[
            cmd,
            "--scenario",
            s(&missing),
            "--out",
            s(&tmp.path().join(cmd)),
        ]);
        assert_eq!(code(&out.status), 2, "{}", show(&out));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(&format!("cannot read scenario {}", missing.display())),
            "{err}"
        );
        assert_eq!(
            err.matches("No such file or directory").count(),
            1,
            "{cmd}: {err}"
        );
    }
}
