//! Domains: two Unix users, or two domains of one user, share a machine
//! and see nothing of each other; a plain iceoryx2 process joins a domain
//! through the configuration file `anticipate domain --iceoryx2-config` prints.

use anticipate_tests::*;
use std::path::Path;
use std::process::Command;

/// The unprivileged user the tests run as (CI runs as root).
const NOBODY: [&str; 3] = ["--reuid=65534", "--regid=65534", "--clear-groups"];

fn as_nobody(dir: &Path, args: &[&str]) -> std::process::Output {
    let mut cmd = Command::new("setpriv");
    cmd.args(NOBODY)
        .arg(binaries_for_anyone(dir).join("anticipate"))
        .args(args);
    // The user's own default domain: no inherited ANTICIPATE_DOMAIN.
    cmd.env_remove("ANTICIPATE_DOMAIN");
    Proc::spawn("setpriv anticipate", cmd).wait()
}

/// Removes what a test's domain left on the machine: its folder and
/// iceoryx2's node counter in /dev/shm.
fn remove_domain(d: &str) {
    let _ = std::fs::remove_dir_all(std::env::temp_dir().join(format!("anticipate-{d}")));
    let prefix = format!("anticipate_{d}_");
    for e in std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
    {
        if e.file_name().to_string_lossy().starts_with(&prefix) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

fn is_root() -> bool {
    rustix::process::getuid().is_root()
}

/// A folder that the unprivileged user can write in.
fn open_dir(tmp: &Path) -> std::path::PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let d = tmp.join("shared");
    std::fs::create_dir_all(&d).unwrap_or_else(|e| panic!("{e}"));
    std::fs::set_permissions(tmp, std::fs::Permissions::from_mode(0o755))
        .unwrap_or_else(|e| panic!("{e}"));
    std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o777))
        .unwrap_or_else(|e| panic!("{e}"));
    d
}

/// Contract: a second Unix user runs a lock-step pipeline (same namespace)
/// beside root's running real-time one; its trace equals simulate's, and its
/// `topics` does not see root's pipeline. Using root's domain by name gets a
/// message naming the folder, its owner and the remedy.
#[test]
fn a_second_user_runs_beside_roots_pipeline_and_sees_nothing_of_it() {
    if !is_root() {
        skip("root", "switching users needs it");
        return;
    }
    // Long enough to outlast the other user's whole lock-step run.
    let scenario = SHORT_SCENARIO.replace("duration_s = 6.0", "duration_s = 20.0");
    let (tmp, ns, root_run) = running_pipeline("users", &scenario);
    let dir = open_dir(tmp.path());
    let out = dir.join("nobody");
    let run = as_nobody(
        &dir,
        &[
            "launch",
            "--lockstep",
            "--namespace",
            &ns,
            "--no-plots",
            "--out",
            out.to_str().unwrap_or_default(),
        ],
    );
    assert_success("the second user's lock-step run", &run);
    let sim = simulate_into(&dir.join("sim"), None);
    let (a, b) = (
        std::fs::read(out.join("trace.csv")).unwrap_or_default(),
        std::fs::read(&sim).unwrap_or_default(),
    );
    assert!(
        !a.is_empty() && a == b,
        "the second user's trace differs from simulate's"
    );

    let topics = as_nobody(&dir, &["topics", "--namespace", &ns, "--duration-s", "0.3"]);
    assert_eq!(code(&topics.status), 1, "{}", show(&topics));
    let err = String::from_utf8_lossy(&topics.stderr);
    assert!(
        err.contains("no pipeline is running") && err.contains("domain user65534"),
        "{err}"
    );
    // Root's own tools still see root's pipeline.
    let mine = anticipate(&["topics", "--namespace", &ns, "--duration-s", "0.3"]);
    assert_success("root's topics", &mine);

    let squat = as_nobody(&dir, &["--domain", "user0", "topics", "--namespace", &ns]);
    assert_eq!(code(&squat.status), 1, "{}", show(&squat));
    let err = String::from_utf8_lossy(&squat.stderr);
    for part in [
        "anticipate-user0",
        "belongs to uid 0",
        "mode 0750",
        "--domain NAME",
    ] {
        assert!(err.contains(part), "{part:?} missing from: {err}");
    }
    assert!(!err.contains("InternalError"), "{err}");
    // Root's run is still going (and is stopped when `root_run` drops).
    assert!(
        !processes_mentioning(&format!("--namespace {ns} ")).is_empty(),
        "root's pipeline ended early"
    );
    drop(root_run);
}

/// Contract: two domains of one user are isolated: the same namespace runs
/// in both at once, and a tool in one does not see the other.
#[test]
fn two_domains_of_one_user_are_isolated() {
    let tmp = tempdir();
    let ns = namespace("domains");
    let d1 = domain("t-a");
    let d2 = domain("t-b");
    let scen = scenario_file(tmp.path(), "s.toml", SHORT_SCENARIO);
    let start = |d: &str, out: &str| {
        let mut cmd = Command::new(bin("anticipate"));
        cmd.args(["--domain", d, "launch", "--namespace", &ns, "--no-plots"])
            .arg("--scenario")
            .arg(&scen)
            .arg("--out")
            .arg(tmp.path().join(out));
        Proc::spawn("anticipate launch", cmd)
    };
    let a = start(&d1, "a");
    let b = start(&d2, "b");
    // Both come up: neither sees the other's namespace as in use.
    let seen = |d: &str| {
        let out = anticipate(&["--domain", d, "domain"]);
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let t0 = std::time::Instant::now();
    while !(seen(&d1).contains("launcher") && seen(&d2).contains("launcher")) {
        assert!(t0.elapsed().as_secs() < 10, "{}\n{}", seen(&d1), seen(&d2));
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let other = domain("t-c");
    let none = anticipate(&["--domain", &other, "tap", "drive", "--namespace", &ns]);
    assert_eq!(code(&none.status), 1, "{}", show(&none));
    assert!(String::from_utf8_lossy(&none.stderr).contains(&format!("domain {other}")));
    remove_domain(&other);
    for (p, what) in [(a, "domain a"), (b, "domain b")] {
        assert_success(what, &p.wait());
    }
    // The domains' folders are theirs alone and are left usable.
    for d in [&d1, &d2] {
        let root = std::env::temp_dir().join(format!("anticipate-{d}"));
        assert!(root.join("nodes").is_dir(), "{}", root.display());
        remove_domain(d);
    }
}

/// Contract: `anticipate domain NAME --iceoryx2-config` is a file that a
/// plain iceoryx2 process (this test) loads to see that domain's services,
/// and only them.
#[test]
fn a_plain_iceoryx2_process_joins_a_domain_through_its_config_file() {
    use iceoryx2::prelude::*;
    let tmp = tempdir();
    let ns = namespace("iox2cfg");
    let d = domain("t-x");
    let cfg = anticipate(&["domain", &d, "--iceoryx2-config"]);
    assert_success("domain --iceoryx2-config", &cfg);
    let file = tmp.path().join("iceoryx2.toml");
    std::fs::write(&file, &cfg.stdout).unwrap_or_else(|e| panic!("{e}"));
    let scen = scenario_file(tmp.path(), "s.toml", SHORT_SCENARIO);
    let mut cmd = Command::new(bin("anticipate"));
    cmd.args(["launch", "--namespace", &ns, "--no-plots", "--domain", &d])
        .arg("--scenario")
        .arg(&scen)
        .arg("--out")
        .arg(tmp.path().join("o"));
    let run = Proc::spawn("anticipate launch", cmd);
    let path = FilePath::new(file.to_str().unwrap_or_default().as_bytes())
        .unwrap_or_else(|e| panic!("{e:?}"));
    let config = Config::from_file(&path).unwrap_or_else(|e| panic!("{e:?}"));
    let list = |c: &Config| {
        let mut names = Vec::new();
        let _ = ipc::Service::list(c, |s| {
            names.push(s.static_details.name().as_str().to_owned());
            CallbackProgression::Continue
        });
        names
    };
    let drive = format!("{ns}/drive");
    let t0 = std::time::Instant::now();
    while !list(&config).contains(&drive) {
        assert!(t0.elapsed().as_secs() < 10, "{:?}", list(&config));
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    // iceoryx2's defaults (the machine-wide domain) do not see it.
    assert!(!list(&Config::default()).contains(&drive));
    assert_success("the launch in the domain", &run.wait());
    remove_domain(&d);
}

/// Contract: a bad domain name is refused with exit 2, naming the rule.
#[test]
fn a_bad_domain_name_is_refused() {
    let out = anticipate(&["--domain", "a/b", "topics"]);
    assert_eq!(code(&out.status), 2, "{}", show(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("A-Z a-z 0-9 _ -"));
    let mut cmd = Command::new(bin("world-simulator"));
    cmd.env("ANTICIPATE_DOMAIN", "no spaces");
    let out = Proc::spawn("world-simulator", cmd).wait();
    assert_eq!(code(&out.status), 2, "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("\"no spaces\"") && err.contains("A-Z"),
        "{err}"
    );
}
