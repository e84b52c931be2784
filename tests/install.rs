//! `deploy/install.sh` puts the whole set into one folder, after which the
//! command line launches the pipeline from any directory; `launch` finds the
//! services beside itself or on PATH, and says where it looked when it
//! cannot.

use anticipate_tests::*;
use std::path::Path;
use std::process::Command;

/// `deploy/install.sh` with these arguments.
fn install_sh(args: &[&str]) -> std::process::Output {
    Command::new("bash")
        .arg(root().join("deploy/install.sh"))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run install.sh: {e}"))
}

/// The debug build, which the tests have built already (`bin_dir`), as it
/// is: `install.sh`'s own `cargo build --workspace --bins` would resolve the
/// features without the tests' dev-dependencies and build about sixty
/// crates again (90 s here); its own build is tested with a stub cargo
/// (`install_builds_the_release_set_first_and_installs_it`).
fn install_into(dest: &Path) {
    let _ = bin_dir();
    let dest = dest.to_str().unwrap_or_default();
    assert_success(
        "install.sh",
        &install_sh(&["--debug", "--no-build", "--root", dest]),
    );
}

/// A lock-step run of the installed set, started from another directory,
/// writes the trace `simulate` writes, byte for byte.
#[test]
fn the_installed_set_runs_a_lockstep_pipeline_from_any_directory() {
    let tmp = tempdir();
    let dest = tmp.path().join("root");
    install_into(&dest);
    for name in anticipate_contract::graph::SERVICES
        .iter()
        .chain(&["anticipate"])
    {
        assert!(
            dest.join("bin").join(name).is_file(),
            "{name} not installed"
        );
    }
    let elsewhere = tmp.path().join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap_or_default();
    let ns = namespace("inst");
    let o = Command::new(dest.join("bin/anticipate"))
        .args([
            "launch",
            "--lockstep",
            "--no-plots",
            "--namespace",
            &ns,
            "--out",
            "out",
        ])
        .current_dir(&elsewhere)
        .output()
        .unwrap_or_else(|e| panic!("cannot run the installed anticipate: {e}"));
    assert_success("installed launch", &o);
    let reference = tmp.path().join("ref");
    assert_success(
        "simulate",
        &anticipate(&[
            "simulate",
            "--no-plots",
            "--out",
            reference.to_str().unwrap_or_default(),
        ]),
    );
    let a = std::fs::read(elsewhere.join("out/trace.csv")).unwrap_or_default();
    let b = std::fs::read(reference.join("trace.csv")).unwrap_or_default();
    assert!(
        !a.is_empty() && a == b,
        "the installed lock-step trace differs from simulate's"
    );
}

/// `anticipate` alone in a folder: the services are taken from PATH, and
/// without them there the error names what is missing and every folder
/// looked in (exit code 2).
#[test]
fn launch_finds_the_services_on_path_and_names_where_it_looked_when_they_are_not() {
    let tmp = tempdir();
    let alone = tmp.path().join("alone");
    std::fs::create_dir_all(&alone).unwrap_or_default();
    std::fs::copy(bin("anticipate"), alone.join("anticipate"))
        .unwrap_or_else(|e| panic!("cannot copy anticipate: {e}"));
    let ns = namespace("path");
    let out = tmp.path().join("out");
    let run = |path: &str| {
        Command::new(alone.join("anticipate"))
            .args([
                "launch",
                "--lockstep",
                "--no-plots",
                "--namespace",
                &ns,
                "--out",
            ])
            .arg(&out)
            .env("PATH", path)
            .output()
            .unwrap_or_else(|e| panic!("cannot run anticipate: {e}"))
    };
    let on_path = format!("/nonexistent:{}:/usr/bin:/bin", bin_dir().display());
    assert_success("launch with the services on PATH", &run(&on_path));
    assert!(out.join("trace.csv").is_file());

    let o = run("/nonexistent:/usr/bin");
    assert_eq!(code(&o.status), 2, "{}", show(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    for needle in [
        "world-simulator",
        &alone.display().to_string(),
        "/nonexistent",
        "/usr/bin",
    ] {
        assert!(
            err.contains(needle),
            "the error does not name {needle}: {err}"
        );
    }
}

/// `--no-build` with a binary missing: exit 1 naming it and what builds
/// it, and the folder installed into left as it was.
#[test]
fn install_without_building_names_a_binary_that_is_not_built() {
    let tmp = tempdir();
    let dest = tmp.path().join("root");
    let empty = tmp.path().join("target");
    let o = Command::new("bash")
        .arg(root().join("deploy/install.sh"))
        .args(["--no-build", "--root"])
        .arg(&dest)
        .env("CARGO_TARGET_DIR", &empty)
        .output()
        .unwrap_or_else(|e| panic!("cannot run install.sh: {e}"));
    assert_eq!(code(&o.status), 1, "{}", show(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!("{}/release/", empty.display()))
            && err.contains("is not built (cargo build --workspace --bins --release"),
        "{err}"
    );
    assert!(!dest.exists(), "install.sh made {}", dest.display());
}

/// Without `--no-build`, install.sh builds the whole set in release first
/// (deploy/build.sh's `build_binaries`) and installs what that built. cargo
/// and the binaries are stubs here.
#[test]
fn install_builds_the_release_set_first_and_installs_it() {
    let tmp = tempdir();
    let (stubs, target, dest) = (
        tmp.path().join("stubs"),
        tmp.path().join("target"),
        tmp.path().join("root"),
    );
    for d in [&stubs, &target.join("release")] {
        std::fs::create_dir_all(d).unwrap_or_else(|e| panic!("{e}"));
    }
    write_stub(&stubs.join("cargo"), "echo \"cargo $*\" >> \"$CALLS\"");
    // What install.sh installs: one binary per folder of services/.
    let names: Vec<String> = std::fs::read_dir(root().join("services"))
        .unwrap_or_else(|e| panic!("services/: {e}"))
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .collect();
    assert!(names.len() >= 7, "{names:?}");
    for name in &names {
        write_stub(&target.join("release").join(name), &format!("echo {name}"));
    }
    let o = Command::new("bash")
        .arg(root().join("deploy/install.sh"))
        .arg("--root")
        .arg(&dest)
        .env("CARGO_TARGET_DIR", &target)
        .env("CALLS", tmp.path().join("calls"))
        .env("PATH", path_with_stubs(&stubs))
        .output()
        .unwrap_or_else(|e| panic!("cannot run install.sh: {e}"));
    assert_success("install.sh with a stub cargo", &o);
    let calls = std::fs::read_to_string(tmp.path().join("calls")).unwrap_or_default();
    assert!(
        calls.starts_with("cargo build ")
            && calls.contains(" --release")
            && calls.contains(" --workspace"),
        "{calls}"
    );
    for name in &names {
        let installed = std::fs::read_to_string(dest.join("bin").join(name)).unwrap_or_default();
        assert!(
            installed.contains(&format!("echo {name}")),
            "{name} not installed"
        );
    }
}

#[test]
fn install_refuses_an_unknown_argument_with_exit_code_2() {
    let o = install_sh(&["--frobnicate"]);
    assert_eq!(code(&o.status), 2, "{}", show(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--frobnicate"));
}
