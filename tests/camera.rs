//! The camera (`[camera]`, docs/camera.md): the report's run seen through
//! pixels and a tracker, in process (`simulate`) and through the pipeline
//! (frames in shared memory, the `ball-tracker` process), and what one
//! hop of a frame costs (`frames-bench`).

use anticipate_tests::*;

fn camera_toml() -> std::path::PathBuf {
    root().join("deploy/scenarios/camera.toml")
}

/// Contract: `simulate` of deploy/scenarios/camera.toml finds both changes
/// of plane through the tracker, never loses the ball, reports the
/// tracker in summary.json, and is a pure function of the scenario (two
/// runs, the same trace); its trace differs from the paper's (the loop
/// perceives the tracker, not x).
#[test]
fn the_paper_run_seen_through_the_camera_finds_both_events_and_is_deterministic() {
    let tmp = tempdir();
    let run = |name: &str| {
        let out = tmp.path().join(name);
        let o = anticipate(&[
            "simulate",
            "--scenario",
            camera_toml().to_str().unwrap_or_default(),
            "--out",
            out.to_str().unwrap_or_default(),
            "--no-plots",
        ]);
        assert_success("simulate with the camera", &o);
        (out, String::from_utf8_lossy(&o.stdout).into_owned())
    };
    let (a, text) = run("a");
    let (b, _) = run("b");
    let trace = |d: &std::path::Path| std::fs::read(d.join("trace.csv")).unwrap_or_default();
    assert_eq!(trace(&a), trace(&b), "two camera runs differ");
    let s = read_json(&a.join("summary.json"));
    let events: Vec<f64> = s["events"]
        .as_array()
        .map(|e| e.iter().filter_map(|e| e["t_s"].as_f64()).collect())
        .unwrap_or_default();
    assert_eq!(events.len(), 2, "{text}");
    for (e, change) in events.iter().zip([33.0, 66.0]) {
        assert!(
            (change..change + 2.0).contains(e),
            "event at {e} s for the change at {change} s: {text}"
        );
    }
    assert_eq!(s["camera"]["frames"], 10_000, "{s}");
    assert_eq!(s["camera"]["ball_not_found"], 0, "{s}");
    let rms = s["camera"]["position_error_rms_m"].as_f64().unwrap_or(1.0);
    assert!(
        rms < 0.003,
        "the tracker is off by {rms} m RMS (a tenth of a pixel is 0.003)"
    );
    assert!(
        text.contains("camera: 10000 frames, ball not found in 0"),
        "{text}"
    );
    let paper = tmp.path().join("paper");
    let o = anticipate(&[
        "simulate",
        "--out",
        paper.to_str().unwrap_or_default(),
        "--no-plots",
    ]);
    assert_success("simulate", &o);
    assert_ne!(trace(&a), trace(&paper));
}

/// The camera scenario cut to `seconds` (the first change of plane is at 33 s).
fn camera_for(dir: &std::path::Path, seconds: f64) -> std::path::PathBuf {
    scenario_file(dir, "camera-short.toml", &camera_toml_for(seconds))
}

/// Contract (issue #26, item 4): the pipeline with the camera, six
/// processes (the world renders each frame into shared memory, the
/// `ball-tracker` process finds the ball in it, the delay line reads what
/// it measured), run in lock-step, writes `simulate`'s trace to the byte
/// and the same camera counts; nothing in the loop read `drive`, and a run
/// without the camera has no tracker.
#[test]
fn lock_step_through_the_camera_is_simulate_to_the_byte() {
    let tmp = tempdir();
    let sc = camera_for(tmp.path(), 40.0);
    let sim = tmp.path().join("sim");
    simulate_into(&sim, Some(&sc));
    let out = tmp.path().join("ls");
    let o = launch(
        &namespace("cam-ls"),
        &out,
        &[
            "--lockstep",
            "--no-plots",
            "--scenario",
            sc.to_str().unwrap_or_default(),
        ],
    )
    .wait();
    assert_ran("lock-step with the camera", &o, &out);
    let trace = |d: &std::path::Path| std::fs::read(d.join("trace.csv")).unwrap_or_default();
    assert!(!trace(&out).is_empty());
    assert!(
        trace(&out) == trace(&sim),
        "lock-step's trace differs from simulate's"
    );
    let (a, b) = (
        read_json(&sim.join("summary.json")),
        read_json(&out.join("summary.json")),
    );
    assert_eq!(a["camera"], b["camera"]);
    assert_eq!(b["camera"]["frames"], 4000, "{b}");
    let log = std::fs::read_to_string(out.join("logs/ball-tracker.log")).unwrap_or_default();
    assert!(
        log.contains("ball not found in 0 frames") && log.contains("ball-tracker: done"),
        "{log}"
    );
    let paper = tmp.path().join("paper");
    let short = scenario_file(tmp.path(), "p.toml", "[time]\nduration_s = 1.0\n");
    let args = [
        "--lockstep",
        "--no-plots",
        "--scenario",
        short.to_str().unwrap_or_default(),
    ];
    let o = launch(&namespace("cam-paper"), &paper, &args).wait();
    assert_ran("lock-step without the camera", &o, &paper);
    assert!(
        !paper.join("logs/ball-tracker.log").exists(),
        "a tracker without a camera"
    );
}

/// Contract: in real time the camera's pipeline runs on the clock, counts
/// a frame for every row it writes and finds the ball in every one; `tap
/// frame` prints each frame's header and pixel statistics (not the
/// pixels), and `topics` lists the camera's topics with their rate and
/// size.
#[test]
fn the_camera_runs_in_real_time_and_the_tools_see_its_frames() {
    let tmp = tempdir();
    // Long enough for `topics`, which measures each of its nine topics for 1 s.
    let sc = camera_for(tmp.path(), 14.0);
    let out = tmp.path().join("rt");
    let ns = namespace("cam-rt");
    let p = launch(
        &ns,
        &out,
        &["--no-plots", "--scenario", sc.to_str().unwrap_or_default()],
    );
    let start = std::time::Instant::now();
    while anticipate_ipc::ipc::live_nodes(
        &anticipate_contract::topics::Namespace::new(&ns).unwrap_or_default(),
    )
    .len()
        < 7
    {
        assert!(
            start.elapsed().as_secs() < 20,
            "the camera pipeline never came up"
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let tap = anticipate(&["tap", "frame", "--namespace", &ns, "--count", "3"]);
    assert_success("tap frame", &tap);
    let text = String::from_utf8_lossy(&tap.stdout).into_owned();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l}: {e}")))
        .collect();
    assert_eq!(lines.len(), 3, "{text}");
    for l in &lines {
        assert_eq!(
            (l["width"].as_u64(), l["height"].as_u64()),
            (Some(640), Some(480)),
            "{l}"
        );
        assert_eq!(
            (l["encoding"].as_str(), l["bytes"].as_u64()),
            (Some("mono8"), Some(307_200))
        );
        // The plain background (48, noise 2) and the ball (224) are in it.
        let mean = l["mean"].as_f64().unwrap_or(0.0);
        assert!(
            (40.0..60.0).contains(&mean) && l["max"].as_u64() > Some(200),
            "{l}"
        );
        assert!(l.get("pixels").is_none());
    }
    let topics = anticipate(&["topics", "--namespace", &ns, "--duration-s", "1"]);
    assert_success("topics", &topics);
    let t = String::from_utf8_lossy(&topics.stdout).into_owned();
    let row = |name: &str| {
        t.lines()
            .find(|l| l.starts_with(&format!("{ns}/{name} ")))
            .map(str::to_owned)
    };
    let frame = row("frame").unwrap_or_else(|| panic!("no frame row:\n{t}"));
    assert!(frame.trim_end().ends_with("307200"), "{frame}");
    let rate: f64 = frame
        .split_whitespace()
        .rev()
        .nth(1)
        .and_then(|r| r.parse().ok())
        .unwrap_or(0.0);
    assert!(
        rate > 30.0,
        "frames at {rate} Hz (100 Hz published): {frame}"
    );
    assert!(row("measured").is_some(), "{t}");
    let o = p.wait();
    assert_ran("real time with the camera", &o, &out);
    let s = read_json(&out.join("summary.json"));
    let rows = s["ticks"].as_u64().unwrap_or(0);
    assert!(rows > 1200, "{s}");
    assert_eq!(s["camera"]["frames"].as_u64(), Some(rows), "{s}");
    assert_eq!(s["camera"]["ball_not_found"], 0, "{s}");
}

/// Contract: `frames-bench` moves frames of every size it is given over
/// each transport between two processes and reports every frame after
/// the warm-up, none lost, with its latency and CPU (figures in
/// BENCHMARKS.md; none are asserted here but that they were measured);
/// a size that is no frame is refused naming it, exit 2. At 10 frames a
/// second: a frame topic keeps the newest two (a camera's), so a receiver
/// the host stalls for over two periods loses one, which at 100 Hz the
/// rest of the suite beside it made happen (3 and 11 of 20 lost). Ten
/// frames measured a pair: the eight pairs take 16 s of wall clock.
#[test]
fn frames_bench_moves_every_frame_over_each_transport_and_reports_it() {
    let tmp = tempdir();
    let json = tmp.path().join("frames.json");
    let o = anticipate(&[
        "frames-bench",
        "--frames",
        "20",
        "--rate-hz",
        "10",
        "--sizes",
        "96,307200",
        "--json",
        json.to_str().unwrap_or_default(),
    ]);
    assert_success("frames-bench", &o);
    let rows = read_json(&json);
    let rows = rows.as_array().cloned().unwrap_or_default();
    let got: Vec<(String, u64)> = rows
        .iter()
        .map(|r| {
            let t = r["transport"].as_str().unwrap_or_default().to_owned();
            (t, r["bytes"].as_u64().unwrap_or(0))
        })
        .collect();
    let want: Vec<(String, u64)> = [96, 307200]
        .iter()
        .flat_map(|b| ["loaned", "copy", "zenoh", "uds"].map(|t| (t.to_owned(), *b)))
        .collect();
    assert_eq!(got, want);
    for r in &rows {
        if r["transport"] == "zenoh" {
            // Dropped by zenoh under congestion, as the bridge's real-time
            // frames are: counted, and most come through on loopback.
            let (frames, lost) = (r["frames"].as_u64(), r["lost"].as_u64());
            let most = frames.zip(lost).is_some_and(|(f, l)| f >= 5 && l <= 5);
            assert!(most, "{r}");
        } else {
            let measured = (r["frames"].as_u64(), r["lost"].as_u64());
            assert_eq!(measured, (Some(10), Some(0)), "{r}");
        }
        for k in ["p50_us", "p99_us", "send_cpu_us", "recv_cpu_us"] {
            assert!(r[k].as_f64().is_some_and(|v| v > 0.0), "{k}: {r}");
        }
    }
    let bad = anticipate(&["frames-bench", "--sizes", "67108865"]);
    assert_eq!(code(&bad.status), 2, "{}", show(&bad));
    assert!(
        show(&bad).contains("67108865 bytes is no frame"),
        "{}",
        show(&bad)
    );
}
