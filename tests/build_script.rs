//! `deploy/build.sh`, which every deploy script sources: which packages
//! and features it asks cargo for, and that what was built once in a target
//! folder stays built. cargo is a stub here that prints its arguments.

use anticipate_tests::{path_with_stubs, root, tempdir, write_stub};
use std::path::Path;
use std::process::Command;

/// Runs `build_binaries ARGS` for each line of `calls` in one shell, with
/// target folder `target`; returns what the stub cargo was asked, per call.
fn build_calls(target: &Path, calls: &[&str]) -> Vec<String> {
    let mut script = String::from(
        "set -euo pipefail\ncargo() { echo \"cargo $*\" >> \"$target/calls\"; }\nsource deploy/build.sh\n",
    );
    for c in calls {
        script.push_str(&format!(
            "build_binaries {c}\necho --- >> \"$target/calls\"\n"
        ));
    }
    let out = Command::new("bash")
        .current_dir(root())
        .args(["-c", &script])
        .env("root", root())
        .env("target", target)
        .output()
        .unwrap_or_else(|e| panic!("cannot run bash: {e}"));
    assert!(
        out.status.success(),
        "deploy/build.sh: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::read_to_string(target.join("calls"))
        .unwrap_or_default()
        .split("---\n")
        .filter(|s| !s.is_empty())
        .map(str::to_owned)
        .collect()
}

#[test]
fn launch_builds_the_first_build_and_keeps_what_was_built_once() {
    let tmp = tempdir();
    let calls = build_calls(
        tmp.path(),
        &[
            "release core",
            "release core link",
            "release core",
            "release",
        ],
    );
    assert_eq!(calls.len(), 4, "{calls:?}");
    let services = "-p adaptive-response -p anticipate -p anticipating-response -p delayed-perception -p event-detector -p world-simulator";
    assert!(calls[0].contains(services), "{}", calls[0]);
    assert!(!calls[0].contains("ball-tracker"), "{}", calls[0]);
    assert!(
        calls[0].trim_end().ends_with("--no-default-features"),
        "{}",
        calls[0]
    );
    assert!(
        calls[1].contains("--no-default-features --features anticipate/link"),
        "{}",
        calls[1]
    );
    // The link built once stays in: a later plain launch does not take it away.
    assert!(
        calls[2].contains("--features anticipate/link"),
        "{}",
        calls[2]
    );
    assert!(
        calls[3].contains("--workspace") && !calls[3].contains("--no-default-features"),
        "{}",
        calls[3]
    );
    let record = std::fs::read_to_string(tmp.path().join("release/.anticipate-features"))
        .unwrap_or_default();
    assert_eq!(record, "bag camera link ros2 view");
}

/// Contract: the camera's tracker and the command line's recording of
/// frames (its `camera` feature) are built for the camera (`camera`, which
/// deploy/launch.sh asks for a scenario with a `[camera]`) and stay built;
/// without the word neither is.
#[test]
fn the_tracker_is_built_for_the_camera_and_stays_built() {
    let tmp = tempdir();
    let calls = build_calls(tmp.path(), &["release core camera", "release core"]);
    assert_eq!(calls.len(), 2, "{calls:?}");
    for c in &calls {
        assert!(
            c.contains("-p ball-tracker") && c.contains("-p world-simulator"),
            "{c}"
        );
        assert!(
            c.trim_end()
                .ends_with("--no-default-features --features anticipate/camera"),
            "{c}"
        );
    }
    let other = tempdir();
    let calls = build_calls(other.path(), &["release core"]);
    assert!(
        !calls[0].contains("ball-tracker")
            && !calls[0].contains("camera-source")
            && calls[0].trim_end().ends_with("--no-default-features"),
        "{}",
        calls[0]
    );
    // A bag's run: camera-source too, and `bag` is no cargo feature.
    let bag = tempdir();
    let calls = build_calls(bag.path(), &["release core bag camera"]);
    assert!(
        calls[0].contains("-p camera-source")
            && calls[0].contains("-p ball-tracker")
            && calls[0]
                .trim_end()
                .ends_with("--no-default-features --features anticipate/camera"),
        "{}",
        calls[0]
    );
}

/// Contract: the record of what was built is read for the features this
/// script writes and nothing else: words edited into it by hand reach
/// cargo neither as features nor as flags.
#[test]
fn a_tampered_feature_record_brings_in_nothing_but_known_features() {
    let tmp = tempdir();
    let release = tmp.path().join("release");
    std::fs::create_dir_all(&release).unwrap_or_else(|e| panic!("{e}"));
    std::fs::write(
        release.join(".anticipate-features"),
        "view --frobnicate\nlink;rm zstd x\n",
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let calls = build_calls(tmp.path(), &["release core"]);
    assert_eq!(calls.len(), 1, "{calls:?}");
    assert!(
        calls[0].contains("--no-default-features --features anticipate/view"),
        "{}",
        calls[0]
    );
    for junk in ["frobnicate", "rm", "zstd", "anticipate/x", "link;"] {
        assert!(!calls[0].contains(junk), "{junk}: {}", calls[0]);
    }
}

/// Contract: `build_binaries launch` builds cargo's `launch` profile (the
/// manifest's: release at opt-level 1) into its own folder, apart from the
/// release binaries of the measurement scripts, each folder with its own
/// record of what was built.
#[test]
fn the_launch_profile_is_built_apart_from_release() {
    let tmp = tempdir();
    let calls = build_calls(tmp.path(), &["launch core", "release", "debug core"]);
    assert_eq!(calls.len(), 3, "{calls:?}");
    assert!(
        calls[0].contains("--profile launch") && !calls[0].contains("--release"),
        "{}",
        calls[0]
    );
    assert!(
        calls[1].contains("--release") && !calls[1].contains("--profile"),
        "{}",
        calls[1]
    );
    assert!(
        !calls[2].contains("--release") && !calls[2].contains("--profile"),
        "{}",
        calls[2]
    );
    let record = |p: &str| {
        std::fs::read_to_string(tmp.path().join(p).join(".anticipate-features"))
            .unwrap_or_else(|e| panic!("{p}: {e}"))
    };
    assert_eq!(record("launch"), "");
    assert_eq!(record("release"), "bag camera link ros2 view");
    let manifest: toml::Table = std::fs::read_to_string(root().join("Cargo.toml"))
        .unwrap_or_default()
        .parse()
        .unwrap_or_else(|e| panic!("Cargo.toml: {e}"));
    let launch = &manifest["profile"]["launch"];
    assert_eq!(launch["inherits"].as_str(), Some("release"));
    assert_eq!(launch["opt-level"].as_integer(), Some(1));
}

/// Contract: deploy/launch.sh runs the `launch` profile's binaries (or
/// release ones with ANTICIPATE_PROFILE=release) and refuses any other
/// profile, exit 2, naming it. cargo and the binaries are stubs here.
#[test]
fn deploy_launch_runs_the_launch_profile_binaries() {
    let tmp = tempdir();
    let stubs = tmp.path().join("stubs");
    std::fs::create_dir_all(&stubs).unwrap_or_else(|e| panic!("{e}"));
    write_stub(&stubs.join("cargo"), "echo \"cargo $*\" >> \"$CALLS\"");
    for profile in ["launch", "release"] {
        let dir = tmp.path().join(profile);
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
        write_stub(&dir.join("anticipate"), &format!("echo \"{profile}: $*\""));
    }
    let run = |profile: Option<&str>| {
        let mut cmd = Command::new(root().join("deploy/launch.sh"));
        cmd.args(["--lockstep", "--out", "o"])
            .env("CARGO_TARGET_DIR", tmp.path())
            .env("CALLS", tmp.path().join("calls"))
            .env("PATH", path_with_stubs(&stubs))
            .env_remove("ANTICIPATE_PROFILE");
        if let Some(p) = profile {
            cmd.env("ANTICIPATE_PROFILE", p);
        }
        cmd.output()
            .unwrap_or_else(|e| panic!("deploy/launch.sh: {e}"))
    };
    let out = run(None);
    let said = String::from_utf8_lossy(&out.stdout).into_owned();
    let bin_dir = tmp.path().join("launch");
    assert_eq!(
        said.trim(),
        format!(
            "launch: launch --bin-dir {} --lockstep --out o",
            bin_dir.display()
        ),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let calls = std::fs::read_to_string(tmp.path().join("calls")).unwrap_or_default();
    assert!(calls.contains("--profile launch"), "{calls}");
    let out = run(Some("release"));
    assert!(
        String::from_utf8_lossy(&out.stdout).starts_with("release: launch --bin-dir"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = run(Some("fast"));
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("ANTICIPATE_PROFILE is fast"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Contract: with no ANTICIPATE_PROFILE, deploy/launch.sh runs a release
/// build it finds up to date (deploy/install.sh's, or `cargo build --release
/// --workspace`'s: every service's binary) and builds nothing, saying so;
/// one without a feature the run needs (as its record says) or older than
/// the sources is not used, and it says why. cargo and the binaries are
/// stubs here.
#[test]
fn deploy_launch_reuses_an_up_to_date_release_build() {
    let tmp = tempdir();
    let stubs = tmp.path().join("stubs");
    std::fs::create_dir_all(&stubs).unwrap_or_else(|e| panic!("{e}"));
    write_stub(&stubs.join("cargo"), "echo \"cargo $*\" >> \"$CALLS\"");
    let release = tmp.path().join("release");
    let launch = tmp.path().join("launch");
    for dir in [&release, &launch] {
        std::fs::create_dir_all(dir).unwrap_or_else(|e| panic!("{e}"));
    }
    write_stub(&launch.join("anticipate"), "echo \"launch: $*\"");
    let services = std::fs::read_dir(root().join("services")).unwrap_or_else(|e| panic!("{e}"));
    for s in services.flatten() {
        let name = s.file_name().to_string_lossy().into_owned();
        let body = match name.as_str() {
            "anticipate" => "echo \"release: $*\"",
            _ => "true",
        };
        write_stub(&release.join(&name), body);
    }
    let calls = tmp.path().join("calls");
    let run = |extra: &[&str]| {
        let _ = std::fs::remove_file(&calls);
        let out = Command::new(root().join("deploy/launch.sh"))
            .args(["--lockstep", "--out", "o"])
            .args(extra)
            .env("CARGO_TARGET_DIR", tmp.path())
            .env("CALLS", &calls)
            .env("PATH", path_with_stubs(&stubs))
            .env_remove("ANTICIPATE_PROFILE")
            .output()
            .unwrap_or_else(|e| panic!("deploy/launch.sh: {e}"));
        let said = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
        let cargo = std::fs::read_to_string(&calls).unwrap_or_default();
        (said(&out.stdout), said(&out.stderr), cargo)
    };
    // Every service's binary and no record: a `cargo build --workspace`.
    let (stdout, stderr, cargo) = run(&["--listen", "tcp/127.0.0.1:7447"]);
    assert!(
        stdout.starts_with("release: launch --bin-dir"),
        "{stdout}{stderr}"
    );
    assert!(stderr.contains("using the release build"), "{stderr}");
    assert!(cargo.is_empty(), "built although up to date: {cargo}");
    // A record without the link: the first build instead, and why.
    std::fs::write(release.join(".anticipate-features"), "").unwrap_or_else(|e| panic!("{e}"));
    let (stdout, stderr, cargo) = run(&["--listen", "tcp/127.0.0.1:7447"]);
    assert!(
        stdout.starts_with("launch: launch --bin-dir"),
        "{stdout}{stderr}"
    );
    assert!(stderr.contains("was built without link"), "{stderr}");
    assert!(cargo.contains("--profile launch"), "{cargo}");
    // What the record has is enough for the report's run.
    let (stdout, _, cargo) = run(&[]);
    assert!(stdout.starts_with("release: launch --bin-dir"), "{stdout}");
    assert!(cargo.is_empty(), "{cargo}");
    // Binaries older than the sources are not used.
    let bins = std::fs::read_dir(&release).unwrap_or_else(|e| panic!("{e}"));
    let bins: Vec<_> = bins.flatten().map(|e| e.path()).collect();
    let old = Command::new("touch")
        .args(["-d", "@0"])
        .args(&bins)
        .status();
    assert!(old.is_ok_and(|s| s.success()));
    let (stdout, stderr, _) = run(&[]);
    assert!(
        stdout.starts_with("launch: launch --bin-dir"),
        "{stdout}{stderr}"
    );
    assert!(stderr.contains("the sources changed since"), "{stderr}");
}

/// `deploy/launch.sh args` with a stub cargo and a stub `anticipate` in
/// target/launch (each appends its command line to a file: `calls`,
/// `calls.run`), succeeded; the temporary target and what cargo was
/// called with.
fn stubbed_launch(args: &[&str]) -> (tempfile::TempDir, String) {
    let tmp = tempdir();
    let stubs = tmp.path().join("stubs");
    std::fs::create_dir_all(&stubs).unwrap_or_else(|e| panic!("{e}"));
    write_stub(&stubs.join("cargo"), "echo \"cargo $*\" >> \"$CALLS\"");
    let dir = tmp.path().join("launch");
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    write_stub(&dir.join("anticipate"), "echo \"$1: $*\" >> \"$CALLS.run\"");
    let out = Command::new(root().join("deploy/launch.sh"))
        .args(args)
        .env("CARGO_TARGET_DIR", tmp.path())
        .env("CALLS", tmp.path().join("calls"))
        .env("PATH", path_with_stubs(&stubs))
        .env_remove("ANTICIPATE_PROFILE")
        .output()
        .unwrap_or_else(|e| panic!("deploy/launch.sh: {e}"));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let calls = std::fs::read_to_string(tmp.path().join("calls")).unwrap_or_default();
    (tmp, calls)
}

/// Contract: `deploy/launch.sh --ros2` builds the command line with DDS
/// (`anticipate/ros2`) the first time, starts `anticipate ros2` beside the
/// run on the run's namespace, and passes `--ros2` on to nobody else.
#[test]
fn deploy_launch_with_ros2_builds_dds_and_starts_the_bridge_beside_the_run() {
    let (tmp, calls) =
        stubbed_launch(&["--lockstep", "--ros2", "--namespace", "lab1", "--out", "o"]);
    let dir = tmp.path().join("launch");
    assert!(calls.contains("--features anticipate/ros2"), "{calls}");
    // The tool runs in the background: give it a moment to say it ran.
    let runs = tmp.path().join("calls.run");
    let start = std::time::Instant::now();
    let mut said = String::new();
    while start.elapsed() < std::time::Duration::from_secs(10) {
        said = std::fs::read_to_string(&runs).unwrap_or_default();
        if said.lines().count() >= 2 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let bin_dir = dir.display();
    assert!(
        said.contains("ros2: ros2 --namespace lab1 --wait-s 60"),
        "{said}"
    );
    assert!(
        said.contains(&format!(
            "launch: launch --bin-dir {bin_dir} --lockstep --namespace lab1 --out o"
        )),
        "{said}"
    );
    assert!(!said.contains("--ros2"), "{said}");
}

/// Contract: `deploy/launch.sh --camera TOPIC` without `--bag` (a live ROS 2
/// camera) builds camera-source with DDS (`camera-source/ros2`), the
/// tracker and the command line's camera, and passes the topic on.
#[test]
fn deploy_launch_with_a_live_camera_builds_the_source_with_dds() {
    let (tmp, calls) = stubbed_launch(&["--camera", "/cam/image_raw", "--out", "o"]);
    for want in [
        "-p camera-source",
        "-p ball-tracker",
        "--features anticipate/camera,anticipate/ros2,camera-source/ros2",
    ] {
        assert!(calls.contains(want), "{want:?} not in {calls}");
    }
    let said = std::fs::read_to_string(tmp.path().join("calls.run")).unwrap_or_default();
    assert!(said.contains("--camera /cam/image_raw --out o"), "{said}");
    // A bag's run builds no DDS.
    let bag = tempdir();
    let calls = build_calls(bag.path(), &["release core bag camera"]);
    assert!(!calls[0].contains("ros2"), "{}", calls[0]);
}
