//! The tools against real pipelines: tap, record, score, plot, topics.

use anticipate_tests::*;
use std::process::Command;
use std::time::Duration;

fn tool(args: &[&str]) -> Proc {
    let mut cmd = Command::new(bin("anticipate"));
    cmd.args(args);
    Proc::spawn(&format!("anticipate {}", args[0]), cmd)
}

#[test]
fn tap_prints_valid_json_lines_with_the_documented_fields() {
    let (_tmp, ns, p) = running_pipeline("tap", SHORT_SCENARIO);
    let out = tool(&[
        "tap",
        "adaptive",
        "--namespace",
        &ns,
        "--count",
        "5",
        "--every",
        "2",
    ])
    .wait();
    assert_success("tap", &out);
    let text = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 5, "{text}");
    let mut ticks = Vec::new();
    for l in lines {
        let v: serde_json::Value =
            serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON: {l}: {e}"));
        for f in [
            "tick",
            "seq",
            "origin_ns",
            "received_ns",
            "published_ns",
            "flags",
        ] {
            assert!(v["header"][f].is_u64(), "header.{f} missing in {l}");
        }
        assert_eq!(v["ystar"].as_array().map(Vec::len), Some(4));
        assert_eq!(v["alpha"].as_array().map(Vec::len), Some(2));
        assert!(v["v"].is_f64());
        ticks.push(v["header"]["tick"].as_u64().unwrap_or_default());
    }
    assert!(
        ticks.windows(2).all(|w| w[1] == w[0] + 2),
        "--every 2: {ticks:?}"
    );
    assert_success("pipeline", &p.wait());
}

#[test]
fn tools_say_clearly_when_no_pipeline_runs_and_do_not_hang() {
    for args in [
        vec!["tap", "drive"],
        vec!["topics"],
        vec!["record", "--out", "/tmp/never-anticipate.mcap"],
    ] {
        let mut a = args.clone();
        a.extend(["--namespace", "no-such-pipeline"]);
        let out = tool(&a).wait();
        assert_eq!(code(&out.status), 1, "{args:?}: {}", show(&out));
        assert!(
            String::from_utf8_lossy(&out.stderr)
                .contains("no pipeline is running under namespace no-such-pipeline")
        );
    }
    assert!(!std::path::Path::new("/tmp/never-anticipate.mcap").exists());
    let out = tool(&["tap", "nonsense"]).wait();
    assert_eq!(code(&out.status), 2, "{}", show(&out));
}

#[test]
fn lossless_record_of_a_lockstep_run_holds_every_tick_of_every_topic() {
    let unix_ns = || {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64)
    };
    let before = unix_ns();
    let tmp = tempdir();
    let ns = namespace("record");
    let file = tmp.path().join("run.mcap");
    let rec = lossless_recording(&ns, &tmp.path().join("o"), &[], &file);
    assert!(
        !String::from_utf8_lossy(&rec.stderr).contains("recorded from tick"),
        "{}",
        show(&rec)
    );
    // An independent reader: the mcap crate.
    let bytes = std::fs::read(&file).unwrap_or_default();
    let after = unix_ns();
    let mut counts = std::collections::BTreeMap::<String, Vec<u64>>::new();
    let mut drive_log_times = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap_or_else(|e| panic!("not MCAP: {e}")) {
        let m = m.unwrap_or_else(|e| panic!("bad message: {e}"));
        assert_eq!(m.channel.message_encoding, "json");
        assert_eq!(
            m.channel.schema.as_ref().map(|s| s.encoding.as_str()),
            Some("jsonschema")
        );
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap_or_default();
        if m.channel.topic == format!("{ns}/drive") {
            drive_log_times.push(m.log_time);
        }
        counts
            .entry(m.channel.topic.clone())
            .or_default()
            .push(v["header"]["tick"].as_u64().unwrap_or(u64::MAX));
    }
    for t in [
        "drive",
        "truth",
        "percept",
        "adaptive",
        "control",
        "detection",
    ] {
        let ticks = counts
            .get(&format!("{ns}/{t}"))
            .cloned()
            .unwrap_or_default();
        assert_eq!(
            ticks,
            (0..10_000).collect::<Vec<u64>>(),
            "{t}: {} samples\n{}",
            ticks.len(),
            show(&rec)
        );
    }
    assert_eq!(counts.get(&format!("{ns}/events")).map(Vec::len), Some(2));
    // log_time is Unix time (viewers' timelines show when the run was), and
    // in lock-step the tick's time from the start: 10 ms apart at 100 Hz.
    let t0 = drive_log_times.first().copied().unwrap_or_default();
    assert!(
        (before..=after).contains(&t0),
        "log_time of tick 0 {t0} is not between {before} and {after} (Unix ns)"
    );
    for (k, t) in drive_log_times.iter().enumerate() {
        assert_eq!(*t - t0, k as u64 * 10_000_000, "log_time of tick {k}");
    }
    // The recording is a run of its own for score and plot.
    let out = anticipate(&["score", "--from", file.to_str().unwrap_or_default()]);
    assert_success("score of the recording", &out);
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("F1 1.000"),
        "{}",
        show(&out)
    );
}

/// Contract: a recording that starts after the run did says from which
/// tick it holds the run (its `missed` counts only the gaps after its first
/// sample), and its first message is of that tick or later.
#[test]
fn a_record_attached_late_says_from_which_tick_it_holds_the_run() {
    let (tmp, ns, p) = running_pipeline("late", SHORT_SCENARIO);
    let first = tool(&["tap", "drive", "--namespace", &ns, "--count", "1"]).wait();
    assert_success("tap", &first);
    std::thread::sleep(Duration::from_secs(3));
    let file = tmp.path().join("late.mcap");
    let rec = tool(&[
        "record",
        "--namespace",
        &ns,
        "--out",
        file.to_str().unwrap_or_default(),
    ])
    .wait();
    assert_success("record", &rec);
    assert_success("pipeline", &p.wait());
    let err = String::from_utf8_lossy(&rec.stderr).into_owned();
    let from: u64 = err
        .lines()
        .find_map(|l| l.split("recorded from tick ").nth(1))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no 'recorded from tick': {}", show(&rec)));
    assert!(from > 0, "{}", show(&rec));
    assert!(
        err.contains("from tick") && err.contains("--lossless"),
        "{err}"
    );
    let bytes = std::fs::read(&file).unwrap_or_default();
    let first_drive = mcap::MessageStream::new(&bytes)
        .unwrap_or_else(|e| panic!("not MCAP: {e}"))
        .filter_map(Result::ok)
        .find(|m| m.channel.topic == format!("{ns}/drive"))
        .map(|m| serde_json::from_slice::<serde_json::Value>(&m.data).unwrap_or_default());
    let tick = first_drive.and_then(|v| v["header"]["tick"].as_u64());
    assert!(
        tick.is_some_and(|t| t > 0 && t <= from),
        "first drive tick {tick:?}, said {from}"
    );
}

#[test]
fn score_of_the_paper_scenario_is_f1_one_with_delays_at_the_perception_delay() {
    let tmp = tempdir();
    let dir = tmp.path().join("o");
    assert_success(
        "simulate",
        &anticipate(&[
            "simulate",
            "--out",
            dir.to_str().unwrap_or_default(),
            "--no-plots",
        ]),
    );
    assert_success(
        "score",
        &anticipate(&["score", "--from", dir.to_str().unwrap_or_default()]),
    );
    let s = read_json(&dir.join("score.json"));
    assert_eq!(s["f1"], 1.0, "{s}");
    assert_eq!(s["false_alarms"], 0);
    for c in s["changes"].as_array().cloned().unwrap_or_default() {
        let beyond = c["delay_beyond_perception_s"].as_f64().unwrap_or(f64::NAN);
        assert!((0.0..=0.05).contains(&beyond), "{c}");
    }
}

/// Contract: a report printed into a pipe its reader has closed
/// (`anticipate score ... | head -0`) ends as a Unix tool does, by SIGPIPE,
/// without a panic's backtrace.
#[test]
fn a_report_into_a_closed_pipe_ends_quietly() {
    use std::os::unix::process::ExitStatusExt;
    let tmp = tempdir();
    let dir = tmp.path().join("o");
    let d = dir.to_str().unwrap_or_default();
    assert_success(
        "simulate",
        &anticipate(&["simulate", "--out", d, "--no-plots"]),
    );
    let mut child = std::process::Command::new(bin("anticipate"))
        .args(["score", "--from", d])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run score: {e}"));
    drop(child.stdout.take());
    let out = child
        .wait_with_output()
        .unwrap_or_else(|e| panic!("score: {e}"));
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(!said.contains("panicked"), "{said}");
    let sigpipe = out.status.signal() == Some(13);
    assert!(sigpipe || out.status.success(), "{:?}: {said}", out.status);
}

#[test]
fn plot_writes_the_report_figures_as_png_of_the_expected_size() {
    let tmp = tempdir();
    let dir = tmp.path().join("o");
    assert_success(
        "simulate",
        &anticipate(&[
            "simulate",
            "--out",
            dir.to_str().unwrap_or_default(),
            "--no-plots",
        ]),
    );
    let figs = tmp.path().join("figs");
    assert_success(
        "plot",
        &anticipate(&[
            "plot",
            "--from",
            dir.to_str().unwrap_or_default(),
            "--out",
            figs.to_str().unwrap_or_default(),
        ]),
    );
    for (name, h) in [
        ("fig2_alpha", 700u32),
        ("fig4_anticipation", 700),
        ("fig5_V", 700),
        ("fig6_events", 1000),
        ("b", 700),
    ] {
        let bytes = std::fs::read(figs.join(format!("{name}.png"))).unwrap_or_default();
        assert!(bytes.len() > 10_000, "{name}.png is {} bytes", bytes.len());
        assert_eq!(&bytes[1..4], b"PNG", "{name}");
        let w = u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]);
        let hh = u32::from_be_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]);
        assert_eq!((w, hh), (1200, h), "{name}");
    }
}

#[test]
fn topics_lists_every_live_topic_with_its_type_and_rate() {
    let (_tmp, ns, p) = running_pipeline("topics", SHORT_SCENARIO);
    let out = tool(&["topics", "--namespace", &ns, "--duration-s", "0.3"]).wait();
    assert_success("topics", &out);
    let text = String::from_utf8_lossy(&out.stdout);
    for (t, ty) in [
        ("drive", "anticipate::DriveState"),
        ("adaptive", "anticipate::Adaptive"),
        ("events", "anticipate::Event"),
    ] {
        let line = text
            .lines()
            .find(|l| l.starts_with(&format!("{ns}/{t} ")))
            .unwrap_or_else(|| panic!("{t} missing:\n{text}"));
        assert!(line.contains(ty), "{line}");
    }
    let drive = text
        .lines()
        .find(|l| l.starts_with(&format!("{ns}/drive ")))
        .unwrap_or_default();
    let rate: f64 = drive
        .split_whitespace()
        .last()
        .and_then(|r| r.parse().ok())
        .unwrap_or(0.0);
    println!("{text}");
    assert!(rate > 0.0, "drive rate {rate}");
    // The build of the pipeline's processes, as `--version` says it.
    let version = anticipate(&["--version"]);
    let said = String::from_utf8_lossy(&version.stdout);
    let profile = said
        .split("(cargo profile ")
        .nth(1)
        .and_then(|p| p.split(')').next())
        .unwrap_or_else(|| panic!("--version names no profile: {said}"));
    let build = text
        .lines()
        .find(|l| l.starts_with("build: "))
        .unwrap_or_default();
    match profile {
        "release" => assert_eq!(build, "build: release", "{text}"),
        p => assert!(
            build.contains(&format!("the {p} build (")) && build.contains("world-simulator"),
            "{text}"
        ),
    }
    assert_success("pipeline", &p.wait());
}

/// A reader frozen with SIGSTOP loses its own samples, never the pipeline's:
/// every tick's row complete, none lost.
#[test]
fn a_frozen_tap_does_not_cost_the_realtime_pipeline_any_sample() {
    let tmp = tempdir();
    let scen = scenario_file(tmp.path(), "s.toml", SHORT_SCENARIO);
    let sc = scen.to_str().unwrap_or_default();
    let with = tmp.path().join("with");
    let ns = namespace("frozen");
    let p = launch(&ns, &with, &["--scenario", sc, "--no-plots"]);
    wait_until_up(&ns);
    let taps: Vec<Proc> = ["drive", "percept", "adaptive", "control"]
        .iter()
        .map(|t| tool(&["tap", t, "--namespace", &ns]))
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    for t in &taps {
        t.signal(rustix::process::Signal::STOP);
    }
    let out = p.wait();
    assert_success("run with frozen taps", &out);
    let b = read_json(&with.join("summary.json"));
    println!("deadline misses with frozen taps: {}", b["deadline_misses"]);
    assert_eq!(b["samples_lost"], 0, "{b}");
    assert_eq!(b["rows_incomplete"], 0, "{b}");
    assert_eq!(b["ticks"], 600);
    for t in &taps {
        t.signal(rustix::process::Signal::CONT);
    }
}

#[test]
fn latency_reports_every_field_for_a_realtime_pipeline_and_its_baseline() {
    let (tmp, ns, p) = running_pipeline("latency", "[time]\nduration_s = 3.0\n");
    let out_json = tmp.path().join("lat.json");
    let out = tool(&[
        "latency",
        "--namespace",
        &ns,
        "--duration",
        "1.5",
        "--baseline",
        "--out",
        out_json.to_str().unwrap_or_default(),
    ])
    .wait();
    assert_success("latency", &out);
    println!("{}", String::from_utf8_lossy(&out.stdout));
    let r = read_json(&out_json);
    for hop in [
        "world-simulator -> delayed-perception",
        "delayed-perception -> adaptive-response",
        "adaptive-response -> anticipating-response",
        "adaptive-response -> event-detector",
        "anticipating-response -> world-simulator",
    ] {
        let h = &r["hops"][hop];
        assert!(h["count"].as_u64().unwrap_or(0) > 50, "{hop}: {h}");
        for f in ["min_us", "p50_us", "p90_us", "p99_us", "p999_us", "max_us"] {
            assert!(h[f].as_f64().is_some_and(|v| v > 0.0), "{hop}.{f}: {h}");
        }
    }
    assert!(
        r["loop_latency"]["p50_us"]
            .as_f64()
            .is_some_and(|v| v > 0.0),
        "{r}"
    );
    assert!(r["tick_jitter"]["count"].as_u64().unwrap_or(0) > 50);
    assert!(r["deadline_misses"].is_u64() && r["samples_lost_by_tool"].is_u64());
    let causes = &r["deadline_miss_causes"];
    assert_eq!(
        causes["world_late"]
            .as_u64()
            .zip(causes["control_late"].as_u64())
            .map(|(w, c)| w + c),
        r["deadline_misses"].as_u64(),
        "the causes of the misses do not add up: {r}"
    );
    assert!(
        r["longest_world_stall_ms"]
            .as_f64()
            .is_some_and(|ms| ms >= 0.0)
    );
    // The five services and their launcher, and the build of each; a
    // build other than release said in the first line.
    let procs = r["processes"].as_object().cloned().unwrap_or_default();
    assert_eq!(procs.len(), 6, "{r}");
    let profiles = r["build_profiles"].as_object().cloned().unwrap_or_default();
    assert_eq!(
        profiles.keys().collect::<Vec<_>>(),
        procs.keys().collect::<Vec<_>>(),
        "{r}"
    );
    let first = String::from_utf8_lossy(&out.stdout)
        .lines()
        .next()
        .unwrap_or_default()
        .to_owned();
    for (name, p) in &profiles {
        let p = p.as_str().unwrap_or_default();
        assert!(["dev", "launch", "release"].contains(&p), "{name}: {p}");
        if p != "release" {
            assert!(
                first.starts_with("latency: measuring the ") && first.contains(name.as_str()),
                "{first}"
            );
        }
    }
    assert!(procs.contains_key("launcher"), "{r}");
    for (name, p) in r["processes"].as_object().cloned().unwrap_or_default() {
        assert!(p["peak_rss_kib"].as_u64().unwrap_or(0) > 0, "{name}: {p}");
        assert!(p["cpu_percent"].is_f64(), "{name}: {p}");
    }
    assert!(
        r["baseline"]["p50_us"].as_f64().is_some_and(|v| v > 0.0),
        "{r}"
    );
    assert!(r["ratio_to_baseline"].is_array());
    let png = std::fs::read(out_json.with_extension("png")).unwrap_or_default();
    assert_eq!(&png.get(1..4).unwrap_or_default(), b"PNG");
    assert_success("pipeline", &p.wait());
}

#[test]
fn evaluate_and_sweep_write_their_results() {
    let tmp = tempdir();
    let ev = tmp.path().join("ev");
    let out = anticipate(&[
        "evaluate",
        "--scenarios",
        "3",
        "--calibration-hours",
        "0.1",
        "--out",
        ev.to_str().unwrap_or_default(),
    ]);
    assert_success("evaluate", &out);
    let j = read_json(&ev.join("evaluation.json"));
    let names: Vec<String> = j["results"]
        .as_array()
        .cloned()
        .unwrap_or_default()
        .iter()
        .map(|r| r["method"].as_str().unwrap_or_default().to_owned())
        .collect();
    assert_eq!(names.len(), 11, "{names:?}");
    for peer in [
        "peak-ratio",
        "smooth-peak-ratio",
        "chi2",
        "cusum",
        "page-hinkley",
        "bocpd",
    ] {
        assert!(
            names.iter().any(|n| n.starts_with(peer)),
            "{peer}: {names:?}"
        );
    }
    for r in j["results"].as_array().cloned().unwrap_or_default() {
        let recall = r["recall"]["value"].as_f64().unwrap_or(-1.0);
        assert!((0.0..=1.0).contains(&recall), "{r}");
        assert!(
            r["f1"]["lo"].as_f64().is_some()
                && r["false_alarms_per_hour_suite"]["value"].as_f64().is_some(),
            "{r}"
        );
    }
    // Every other detector's delays paired with ours, change by change.
    let pairs = j["paired_delays"].as_array().cloned().unwrap_or_default();
    assert_eq!(pairs.len(), 10, "{pairs:?}");
    for p in &pairs {
        assert_eq!(p["reference"], "peak-ratio (ours, calibrated)", "{p}");
        let n = p["changes_both_find"].as_u64().unwrap_or(u64::MAX);
        let split = ["reference_sooner", "same_tick", "reference_later"]
            .iter()
            .map(|k| p[*k].as_u64().unwrap_or(0))
            .sum::<u64>();
        assert_eq!(split, n, "{p}");
    }
    // Each scenario of the suite, with every setting's delay for each of
    // its changes: the found ones are the recall.
    let per = j["per_scenario"].as_array().cloned().unwrap_or_default();
    assert_eq!(per.len(), 3, "{per:?}");
    for name in &names {
        let (mut found, mut changes) = (0, 0);
        for sc in &per {
            let delays = sc["delays_beyond_tau_s"][name].as_array().cloned();
            let delays = delays.unwrap_or_default();
            let n = sc["changes_s"].as_array().map_or(0, Vec::len);
            assert_eq!(delays.len(), n, "{name}: {sc}");
            assert_eq!(sc["slopes_deg"].as_array().map(Vec::len), Some(n + 1));
            assert!(sc["false_alarms"][name].as_u64().is_some(), "{sc}");
            assert!(sc["ticks_out_of_frame"].is_null(), "no camera: {sc}");
            found += delays.iter().filter(|d| d.is_number()).count();
            changes += n;
        }
        let recall = j["results"]
            .as_array()
            .and_then(|r| r.iter().find(|r| r["method"] == name.as_str()))
            .and_then(|r| r["recall"]["value"].as_f64());
        assert_eq!(recall, Some(found as f64 / changes as f64), "{name}");
    }
    assert!(ev.join("evaluation.png").exists());
    assert_eq!(j["regime"], "report");
    // The stress regime: its scenarios from the harder ranges, each delay
    // within 0.9 s and the rates 50 to 200 Hz; a regime it does not know
    // is refused naming it.
    let st = tmp.path().join("stress");
    let out = anticipate(&[
        "evaluate",
        "--scenarios",
        "6",
        "--calibration-hours",
        "0.1",
        "--regime",
        "stress",
        "--out",
        st.to_str().unwrap_or_default(),
    ]);
    assert_success("evaluate --regime stress", &out);
    let j = read_json(&st.join("evaluation.json"));
    assert_eq!(j["regime"], "stress");
    let per = j["per_scenario"].as_array().cloned().unwrap_or_default();
    assert_eq!(per.len(), 6);
    let rates: Vec<f64> = per.iter().filter_map(|s| s["rate_hz"].as_f64()).collect();
    assert_eq!(rates.len(), 6);
    for sc in &per {
        let (rate, tau) = (
            sc["rate_hz"].as_f64().unwrap_or(0.0),
            sc["delay_ticks"].as_f64().unwrap_or(1e9),
        );
        assert!((50.0..=200.0).contains(&rate) && tau / rate <= 0.9, "{sc}");
        let gamma = sc["learning_rate"].as_f64().unwrap_or(0.0);
        assert!((0.5..=2.0).contains(&gamma), "{sc}");
    }
    assert!(
        rates.iter().any(|r| *r != rates[0]),
        "one rate for all: {rates:?}"
    );
    let bad = anticipate(&[
        "evaluate",
        "--regime",
        "hard",
        "--out",
        st.to_str().unwrap_or_default(),
    ]);
    assert_eq!(code(&bad.status), 2, "{}", show(&bad));
    assert!(
        show(&bad).contains("\"hard\" is not a regime"),
        "{}",
        show(&bad)
    );
    let sw = tmp.path().join("sw");
    let out = anticipate(&[
        "sweep",
        "--set",
        "perception.delay_ticks=60:120:30",
        "--out",
        sw.to_str().unwrap_or_default(),
    ]);
    assert_success("sweep", &out);
    let s = read_json(&sw.join("sweep.json"));
    assert_eq!(s["points"].as_array().map(Vec::len), Some(3));
    // With anticipation the ball is held at 60 ticks and lost by 120 (see EVALUATION.md).
    assert_eq!(s["synchronisation_lost_from"], 120.0, "{s}");
    let bad = anticipate(&[
        "sweep",
        "--set",
        "perception.delay_ticks=0:10:5",
        "--out",
        sw.to_str().unwrap_or_default(),
    ]);
    assert_eq!(code(&bad.status), 2, "{}", show(&bad));
}
