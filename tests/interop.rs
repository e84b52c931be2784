//! Another language in the loop: the generated C header compiles with its
//! size and offset asserts, the generated Python module loads with its own,
//! and `examples/python/world.py` (PyPI's iceoryx2 0.10) replaces our
//! world-simulator in a real-time run.

use anticipate_tests::*;
use std::path::{Path, PathBuf};
use std::process::Command;

fn generated(lang: &str, dir: &Path, file: &str) -> PathBuf {
    let out = anticipate(&["headers", "--lang", lang]);
    assert_success("anticipate headers", &out);
    let p = dir.join(file);
    std::fs::write(&p, &out.stdout).unwrap_or_else(|e| panic!("{e}"));
    p
}

/// Contract: the C header compiles as C11 (and as C++ where a C++ compiler
/// is installed) with every static assert holding, and names every topic.
#[test]
fn the_generated_c_header_compiles_with_its_layout_asserts() {
    let tmp = tempdir();
    let h = generated("c", tmp.path(), "anticipate_samples.h");
    let src = tmp.path().join("use.c");
    std::fs::write(
        &src,
        "#include \"anticipate_samples.h\"\nint main(void) { anticipate_DriveSample d = {0}; return (int)d.header.tick + (int)sizeof(anticipate_EventSample) - 72; }\n",
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let cc = Command::new("cc")
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-pedantic", "-o"])
        .arg(tmp.path().join("use"))
        .arg(&src)
        .output()
        .unwrap_or_else(|e| panic!("cannot run cc: {e}"));
    assert_success("cc -std=c11 with the generated header", &cc);
    let run = Command::new(tmp.path().join("use"))
        .status()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(run.success(), "sizeof(anticipate_EventSample) is not 72");
    if Command::new("c++")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
    {
        let cpp = tmp.path().join("use.cpp");
        std::fs::copy(&src, &cpp).unwrap_or_else(|e| panic!("{e}"));
        let out = Command::new("c++")
            .args(["-std=c++11", "-Wall", "-Werror", "-fsyntax-only"])
            .arg(&cpp)
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        assert_success("c++ -std=c++11 with the generated header", &out);
    }
    let text = std::fs::read_to_string(h).unwrap_or_default();
    assert!(text.contains("#define ANTICIPATE_TYPE_NAME_DRIVESAMPLE \"anticipate::DriveState\""));
}

/// Contract: the Python module loads (its asserts check every size and
/// offset) and gives iceoryx2's binding our payload type names.
#[test]
fn the_generated_python_module_loads_with_our_type_names() {
    let Some(python) = python_or_skip() else {
        return;
    };
    let tmp = tempdir();
    generated("python", tmp.path(), "anticipate_samples.py");
    let out = Command::new(python)
        .current_dir(tmp.path())
        .args([
            "-c",
            "import ctypes, iceoryx2, anticipate_samples as s\nprint(iceoryx2.get_type_name(s.DriveSample), ctypes.sizeof(s.DriveSample), sorted(s.TOPICS))",
        ])
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert_success("import anticipate_samples", &out);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.starts_with("anticipate::DriveState 96 "), "{text}");
    assert!(text.contains("'truth'"), "{text}");
}

/// Contract: the recipe of docs/extending.md: a Python world (examples/python/world.py)
/// as `--external world-simulator` in real time. The run completes, every
/// row is whole, the planes it reports are the scenario's (bit for bit the
/// same theta as our model) and the change is detected.
#[test]
fn a_python_world_replaces_ours_in_real_time() {
    let Some(python) = python_or_skip() else {
        return;
    };
    let tmp = tempdir();
    let dir = tmp.path();
    generated("python", dir, "anticipate_samples.py");
    let cfg = anticipate(&["domain", "--iceoryx2-config"]);
    assert_success("anticipate domain --iceoryx2-config", &cfg);
    std::fs::write(dir.join("domain.toml"), &cfg.stdout).unwrap_or_else(|e| panic!("{e}"));
    // Every key the Python world reads is spelled out.
    let scen = scenario_file(
        dir,
        "s.toml",
        "[time]\nrate_hz = 100.0\nduration_s = 8.0\n[world]\ng = 9.81\nsegments = [ { slope_deg = 15.0, duration_s = 4.0 }, { slope_deg = 30.0 } ]\n[perception]\ndelay_ticks = 20\n[response]\nlearning_rate = 5.0\n[detector]\nwindow_s = 1.0\n",
    );
    let ns = namespace("pyworld");
    let out = dir.join("o");
    let l = launch(
        &ns,
        &out,
        &[
            "--no-plots",
            "--external",
            "world-simulator",
            "--scenario",
            scen.to_str().unwrap_or_default(),
        ],
    );
    let mut cmd = Command::new(python);
    cmd.current_dir(dir)
        .arg(root().join("examples/python/world.py"))
        .args([
            "--namespace",
            &ns,
            "--iceoryx2-config",
            "domain.toml",
            "--scenario",
            "s.toml",
        ])
        .env("PYTHONPATH", dir);
    let world = Proc::spawn("world.py", cmd);
    let run = l.wait();
    let w = world.wait();
    assert_success("the launch with the Python world", &run);
    assert_success("world.py", &w);
    let summary = read_json(&out.join("summary.json"));
    every_tick_accounted_for(&summary, 800);
    let events = summary["events"].as_array().cloned().unwrap_or_default();
    assert!(
        events
            .iter()
            .filter_map(|e| e["t_s"].as_f64())
            .any(|t| (4.0..6.0).contains(&t)),
        "no event after the change at 4 s: {summary}"
    );
    // The drive's ground truth (theta, plane) is the model's, bit for bit.
    let sim = dir.join("sim");
    simulate_into(&sim, Some(&scen));
    let cols = |p: &Path| -> Vec<String> {
        let text = std::fs::read_to_string(p.join("trace.csv")).unwrap_or_default();
        let mut lines = text.lines();
        let head: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
        let idx: Vec<usize> = ["theta0", "theta1", "segment"]
            .iter()
            .filter_map(|c| head.iter().position(|h| h == c))
            .collect();
        assert_eq!(idx.len(), 3, "{head:?}");
        lines
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                idx.iter().map(|&i| f[i]).collect::<Vec<_>>().join(",")
            })
            .collect()
    };
    assert!(
        cols(&out) == cols(&sim),
        "the Python world's planes differ from the model's"
    );
}

/// Contract (issue #26, item 7): a tracker in Python (examples/python/tracker.py)
/// reads the camera's frames in place from shared memory through PyPI's
/// iceoryx2 (a slice of bytes with the generated FrameHeader as its user
/// header) and, as `--external ball-tracker`, closes the loop in real time
/// on the report's run seen through the camera: both changes of plane are
/// found, every tick is accounted for, and the ball is found in every frame
/// (of a run that keeps its deadlines: see below).
#[test]
fn a_python_tracker_replaces_ours_in_real_time_and_finds_both_events() {
    if !run_slow("75 s of the report's run in real time") {
        return;
    }
    let Some(python) = python_or_skip() else {
        return;
    };
    let tmp = tempdir();
    let dir = tmp.path();
    generated("python", dir, "anticipate_samples.py");
    let cfg = anticipate(&["domain", "--iceoryx2-config"]);
    assert_success("anticipate domain --iceoryx2-config", &cfg);
    std::fs::write(dir.join("domain.toml"), &cfg.stdout).unwrap_or_else(|e| panic!("{e}"));
    let camera = root().join("deploy/scenarios/camera.toml");
    // The paper's run (every key the tracker reads: [time] and [perception]
    // spelled out) seen through the camera.
    let text = std::fs::read_to_string(&camera).unwrap_or_default();
    let scen = scenario_file(
        dir,
        "cam.toml",
        &format!(
            "{text}\n[time]\nrate_hz = 100.0\nduration_s = 75.0\n[perception]\ndelay_ticks = 65\n"
        ),
    );
    let ns = namespace("pytrack");
    let out = dir.join("o");
    let l = launch(
        &ns,
        &out,
        &[
            "--no-plots",
            "--external",
            "ball-tracker",
            "--scenario",
            scen.to_str().unwrap_or_default(),
        ],
    );
    let mut cmd = Command::new(python);
    cmd.current_dir(dir)
        .arg(root().join("examples/python/tracker.py"))
        .args(["--namespace", &ns, "--iceoryx2-config", "domain.toml"])
        .args(["--scenario", "cam.toml"])
        .env("PYTHONPATH", dir);
    let tracker = Proc::spawn("tracker.py", cmd);
    let run = l.wait();
    let t = tracker.wait();
    assert_success("the launch with the Python tracker", &run);
    assert_success("tracker.py", &t);
    let summary = read_json(&out.join("summary.json"));
    every_tick_accounted_for(&summary, 7_500);
    // Found in every frame of a run that kept its deadlines; beside the
    // rest of the suite on 2 cores, a loop that missed thousands of them
    // (the world stalled 400 ms) lost the ball in 52 frames of 6,566.
    let lost = summary["camera"]["ball_not_found"].as_u64();
    let misses = summary["deadline_misses"].as_u64().unwrap_or(0);
    assert!(lost.is_some_and(|l| l <= misses), "{summary}");
    let events: Vec<f64> = summary["events"]
        .as_array()
        .map(|e| e.iter().filter_map(|e| e["t_s"].as_f64()).collect())
        .unwrap_or_default();
    for change in [33.0, 66.0] {
        assert!(
            events.iter().any(|e| (change..change + 2.0).contains(e)),
            "no event within 2 s after the change at {change} s: {events:?}"
        );
    }
}

/// Every one of a real-time run's `ticks` is a complete row of the trace
/// or counted incomplete, and no more incomplete than deadlines were
/// missed. A Python stage that falls behind by more than its input holds
/// (the frame topic keeps a few frames, the oldest overwritten) never sees
/// the frames it missed, and the rows of those ticks lack its sample: 9 of
/// 7,500 rows with 744 deadline misses, the tracker's run beside three
/// other tests on a loaded 2-core VM.
fn every_tick_accounted_for(summary: &serde_json::Value, ticks: u64) {
    let n = |k: &str| {
        summary[k]
            .as_u64()
            .unwrap_or_else(|| panic!("summary.json has no count `{k}`: {summary}"))
    };
    let (rows, incomplete, misses) = (n("ticks"), n("rows_incomplete"), n("deadline_misses"));
    assert_eq!(rows + incomplete, ticks, "{summary}");
    assert!(
        incomplete <= misses,
        "{incomplete} rows incomplete, {misses} misses: {summary}"
    );
}
