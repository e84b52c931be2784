//! Command-line behaviour of `anticipate`: bad input is one clear line, exit
//! code 2, and nothing written.

use anticipate_tests::*;

#[test]
fn simulate_writes_summary_and_trace_of_the_paper_scenario() {
    let tmp = tempdir();
    let out = tmp.path().join("o");
    let o = anticipate(&["simulate", "--out", out.to_str().unwrap_or_default()]);
    assert_success("simulate", &o);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("events detected:       [33.66 s, 66.66 s]"),
        "{text}"
    );
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap_or_default())
            .unwrap_or(serde_json::Value::Null);
    assert_eq!(j["mode"], "in-process");
    assert_eq!(j["delay_ticks"], 65);
    assert_eq!(j["truth_changes"][0]["tick"], 3300);
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap_or_default();
    assert_eq!(
        trace.lines().next(),
        Some(anticipate_model::output::TRACE_HEADER)
    );
    assert_eq!(trace.lines().count(), 10_001);
}

#[test]
fn malformed_scenario_is_one_line_naming_file_key_and_value_with_exit_code_2_and_nothing_written() {
    let tmp = tempdir();
    let bad = scenario_file(tmp.path(), "bad.toml", "[time]\nrate_hz = -1.0\n");
    let out = tmp.path().join("never");
    for cmd in ["simulate", "launch"] {
        let o = anticipate(&[
            cmd,
            "--scenario",
            bad.to_str().unwrap_or_default(),
            "--out",
            out.to_str().unwrap_or_default(),
        ]);
        assert_eq!(code(&o.status), 2, "{cmd}: {}", show(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(
            err.trim_end().lines().count(),
            1,
            "{cmd}: not one line: {err}"
        );
        assert!(
            err.contains("bad.toml") && err.contains("time.rate_hz") && err.contains("-1.0"),
            "{cmd}: {err}"
        );
        assert!(!out.exists(), "{cmd} wrote {}", out.display());
    }
}

#[test]
fn unknown_flag_and_missing_file_exit_with_code_2() {
    let o = anticipate(&["simulate", "--frobnicate"]);
    assert_eq!(code(&o.status), 2, "{}", show(&o));
    let o = anticipate(&[
        "simulate",
        "--scenario",
        "/nonexistent/x.toml",
        "--out",
        "/tmp/never-written-anticipate",
    ]);
    assert_eq!(code(&o.status), 2, "{}", show(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/x.toml"));
    for s in anticipate_contract::graph::SERVICES {
        let o = std::process::Command::new(bin(s))
            .arg("--frobnicate")
            .output()
            .unwrap_or_else(|e| panic!("{s}: {e}"));
        assert_eq!(code(&o.status), 2, "{s}: {}", show(&o));
    }
}

#[test]
fn unwritable_output_folder_exits_with_code_2() {
    let tmp = tempdir();
    let file = tmp.path().join("a-file");
    std::fs::write(&file, b"x").unwrap_or_default();
    let o = anticipate(&[
        "simulate",
        "--out",
        file.join("sub").to_str().unwrap_or_default(),
    ]);
    assert_eq!(code(&o.status), 2, "{}", show(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot create output folder"));
}

/// Contract of the helper (tests/support): a lock-step run, `simulate`,
/// `evaluate` and `sweep` are spawned at nice 10 or nicer, behind the
/// real-time pipelines of the tests beside; a real-time launch and the
/// tools are not.
#[test]
fn the_tests_timing_free_work_runs_behind_the_real_time_pipelines() {
    let of = |args: &[&str]| {
        let mut cmd = std::process::Command::new(bin("anticipate"));
        cmd.args(args);
        timing_free(&cmd)
    };
    assert!(of(&["launch", "--lockstep", "--out", "o"]));
    assert!(of(&["--domain", "d1", "simulate"]));
    assert!(of(&["evaluate", "--scenarios", "3"]));
    assert!(of(&["sweep"]));
    assert!(!of(&["launch", "--out", "simulate"]));
    assert!(!of(&["--domain", "simulate", "record"]));
    assert!(!of(&["tap", "--namespace", "n"]));
    // coreutils' `nice` without arguments prints its niceness.
    let mut cmd = std::process::Command::new("nice");
    in_background(&mut cmd);
    let out = Proc::spawn("nice", cmd).wait();
    let nice: i32 = String::from_utf8_lossy(&out.stdout)
        .trim()
        .parse()
        .unwrap_or(0);
    assert!(nice >= BACKGROUND_NICE, "{}", show(&out));
}
