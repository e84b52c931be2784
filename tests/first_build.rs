//! The first build (`deploy/launch.sh`: `anticipate` without its default
//! features) holds what the report's run on one host needs and no more, and
//! what it leaves out says how to build it.

use anticipate_tests::{cargo, in_background, root, run_slow};

/// The crates `anticipate` is built from (normal and build dependencies),
/// with `features` (None: its defaults).
fn crates_of_anticipate(features: Option<&str>) -> Vec<String> {
    let mut cmd = cargo();
    cmd.current_dir(root()).args([
        "tree",
        "--offline",
        "--locked",
        "-p",
        "anticipate",
        "-e",
        "normal,build",
        "--prefix",
        "none",
        "--format",
        "{p}",
    ]);
    if let Some(f) = features {
        cmd.args(["--no-default-features", "--features", f]);
    }
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run cargo tree: {e}"));
    assert!(
        out.status.success(),
        "cargo tree: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut names: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_owned))
        .collect();
    names.sort();
    names.dedup();
    names
}

#[test]
fn the_first_build_has_no_zenoh_no_web_server_no_zstd_and_each_feature_brings_its_own() {
    let heavy = [
        "zenoh", "quinn", "rustls", "axum", "hyper", "tokio", "zstd-sys",
    ];
    let core = crates_of_anticipate(Some(""));
    for h in heavy {
        assert!(!core.contains(&h.to_owned()), "the first build holds {h}");
    }
    let all = crates_of_anticipate(None);
    let link = crates_of_anticipate(Some("link"));
    let view = crates_of_anticipate(Some("view"));
    for (set, has, lacks) in [
        (&link, ["zenoh", "quinn"], ["axum", "hyper"]),
        (&view, ["axum", "hyper"], ["zenoh", "quinn"]),
    ] {
        assert!(!set.contains(&"zstd-sys".to_owned()), "zstd-sys");
        for h in has {
            assert!(
                set.contains(&h.to_owned()) && all.contains(&h.to_owned()),
                "{h}"
            );
        }
        for l in lacks {
            assert!(!set.contains(&l.to_owned()), "{l}");
        }
    }
    assert!(all.contains(&"zstd-sys".to_owned()), "everything has zstd");
    eprintln!(
        "crates of anticipate: {} in the first build, {} with everything",
        core.len(),
        all.len()
    );
    assert!(
        core.len() * 3 < all.len() * 2,
        "{} of {}",
        core.len(),
        all.len()
    );
}

/// `cargo test ARGS` on the packages of the first build, without their
/// default features.
fn test_first_build(args: &[&str]) -> (bool, String) {
    let mut cmd = cargo();
    // A build takes minutes of both cores: behind the real-time tests.
    in_background(&mut cmd);
    let out = cmd
        .current_dir(root())
        .args([
            "test",
            "--quiet",
            "-p",
            "anticipate",
            "-p",
            "anticipate-bridge",
        ])
        .args(["--no-default-features", "--lib"])
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run cargo test: {e}"));
    let said = format!(
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), said)
}

/// The unit tests that only a build without the features compiles: the
/// refusals of `view` and of a link.
#[test]
fn what_the_first_build_leaves_out_is_refused_naming_how_to_build_it() {
    if !run_slow(
        "builds two crates and their dependencies without the default features: 90 s on 2 cores",
    ) {
        return;
    }
    let (ok, listed) = test_first_build(&["--", "--list"]);
    assert!(ok, "{listed}");
    for t in [
        "view_in_a_build_without_it_is_refused_naming_how_to_build_it",
        "a_link_asked_of_a_build_without_one_is_refused_naming_how_to_build_it",
    ] {
        assert!(
            listed.contains(t),
            "{t} is not among the tests of the first build: {listed}"
        );
    }
    let (ok, said) = test_first_build(&[]);
    assert!(ok, "{said}");
}
