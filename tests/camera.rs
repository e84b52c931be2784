//! The camera (`[camera]`, docs/camera.md): the report's run seen through
//! pixels and a tracker, in process; the pipeline refuses it until its
//! frame topic and tracker stage exist.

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

/// Contract: a pipeline launch of a camera scenario is refused naming
/// `camera` (exit 2, nothing written), as is a stage given it, rather than
/// run without the camera.
#[test]
fn the_pipeline_refuses_a_camera_scenario_by_name() {
    let tmp = tempdir();
    let out = tmp.path().join("never");
    let o = anticipate(&[
        "launch",
        "--lockstep",
        "--scenario",
        camera_toml().to_str().unwrap_or_default(),
        "--out",
        out.to_str().unwrap_or_default(),
    ]);
    assert_eq!(code(&o.status), 2, "{}", show(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("`camera`") && err.contains("camera.toml"),
        "{err}"
    );
    assert!(!out.exists());
    let o = std::process::Command::new(bin("world-simulator"))
        .arg("--scenario")
        .arg(camera_toml())
        .output()
        .unwrap_or_else(|e| panic!("world-simulator: {e}"));
    assert_eq!(code(&o.status), 2, "{}", show(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("`camera`"),
        "{}",
        show(&o)
    );
}
