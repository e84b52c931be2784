//! Real-time options on a real pipeline: applied as root (SCHED_FIFO,
//! affinity, locked memory, as /proc shows them), refused gracefully for a
//! user who may not have them, bad values refused at once.

use anticipate_tests::*;
use std::process::Command;

/// (policy, rt priority, Cpus_allowed_list, VmLck kB) of a process, read
/// from /proc here (independently of the code under test).
fn proc_settings(pid: u32) -> (u64, u64, String, u64) {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let after: Vec<&str> = stat
        .rsplit(')')
        .next()
        .unwrap_or_default()
        .split_whitespace()
        .collect();
    let num = |i: usize| {
        after
            .get(i)
            .and_then(|v| v.parse().ok())
            .unwrap_or(u64::MAX)
    };
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let get = |k: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(k))
            .unwrap_or_default()
            .trim()
            .to_owned()
    };
    let vmlck = get("VmLck:")
        .trim_end_matches("kB")
        .trim()
        .parse()
        .unwrap_or(0);
    // /proc/PID/stat: field 40 rt_priority, 41 policy; `after` starts at field 3.
    (num(41 - 3), num(40 - 3), get("Cpus_allowed_list:"), vmlck)
}

/// Contract: as root every service and the launcher run SCHED_FIFO at the
/// documented priorities, on the CPUs asked, with memory locked, and
/// summary.json says so.
#[test]
fn rt_options_are_applied_as_root_and_recorded() {
    if !rustix::process::getuid().is_root() {
        skip(
            "root",
            "SCHED_FIFO, affinity and mlockall beyond the limits need it",
        );
        return;
    }
    let tmp = tempdir();
    let ns = namespace("rt");
    let scen = scenario_file(tmp.path(), "s.toml", "[time]\nduration_s = 3.0\n");
    let out = tmp.path().join("o");
    let l = launch(
        &ns,
        &out,
        &[
            "--no-plots",
            "--scenario",
            scen.to_str().unwrap_or_default(),
            "--rt-priority",
            "10",
            "--cpus",
            "0",
            "--lock-memory",
        ],
    );
    wait_until_up(&ns);
    std::thread::sleep(std::time::Duration::from_millis(300));
    let want = [
        ("world-simulator", 10),
        ("delayed-perception", 10),
        ("adaptive-response", 10),
        ("anticipating-response", 10),
        ("event-detector", 9),
    ];
    for (service, prio) in want {
        let pids = processes_mentioning(&format!("{service} --domain"));
        let pid = pids
            .into_iter()
            .find(|p| {
                let cmd = std::fs::read(format!("/proc/{p}/cmdline")).unwrap_or_default();
                // This run's, not one whose namespace begins with ours
                // (`rt-nobody`'s, in the same test process).
                cmd.split(|b| *b == 0).any(|a| a == ns.as_bytes())
            })
            .unwrap_or_else(|| panic!("{service} is not running"));
        let (policy, p, cpus, locked) = proc_settings(pid);
        assert_eq!(
            (policy, p),
            (1, prio),
            "{service}: policy {policy} priority {p}"
        );
        assert_eq!(cpus, "0", "{service}");
        assert!(locked > 0, "{service}: VmLck {locked}");
    }
    let (policy, p, _, locked) = proc_settings(l.pid());
    assert_eq!((policy, p), (1, 8), "the launcher");
    assert!(locked > 0);
    let run = l.wait();
    assert_success("the real-time run", &run);
    let rt = read_json(&out.join("summary.json"))["realtime"].clone();
    assert_eq!(rt["world-simulator"]["policy"], "SCHED_FIFO", "{rt}");
    assert_eq!(rt["event-detector"]["priority"], 9, "{rt}");
    assert_eq!(rt["launcher"]["cpus"], "0", "{rt}");
    assert!(
        rt["anticipating-response"]["locked_kb"]
            .as_u64()
            .unwrap_or(0)
            > 0,
        "{rt}"
    );
    assert!(!String::from_utf8_lossy(&run.stderr).contains("refused"));
}

/// Contract: a user without the privileges gets exit 0 and one line per
/// refused option, naming it and how to grant it; the run is complete.
#[test]
fn rt_options_are_refused_gracefully_for_an_unprivileged_user() {
    if !rustix::process::getuid().is_root() {
        skip("root", "switching users needs it");
        return;
    }
    use std::os::unix::fs::PermissionsExt;
    let tmp = tempdir();
    let dir = tmp.path().join("w");
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    for d in [tmp.path(), dir.as_path()] {
        std::fs::set_permissions(d, std::fs::Permissions::from_mode(0o777))
            .unwrap_or_else(|e| panic!("{e}"));
    }
    let bins = binaries_for_anyone(&dir);
    let scen = scenario_file(&dir, "s.toml", "[time]\nduration_s = 1.0\n");
    let mut cmd = Command::new("setpriv");
    cmd.args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(bins.join("anticipate"))
        .args([
            "launch",
            "--no-plots",
            "--rt-priority",
            "8",
            "--namespace",
            &namespace("rt-nobody"),
            "--scenario",
        ])
        .arg(&scen)
        .arg("--out")
        .arg(dir.join("o"))
        .env_remove("ANTICIPATE_DOMAIN");
    let out = Proc::spawn("setpriv anticipate launch", cmd).wait();
    assert_success("the unprivileged run", &out);
    let err = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = err.lines().filter(|l| l.contains("refused")).collect();
    assert_eq!(lines.len(), 1, "{err}");
    for part in [
        "--rt-priority 8 refused",
        "RLIMIT_RTPRIO",
        "LimitRTPRIO=",
        "setcap",
        "world-simulator",
        "launcher",
    ] {
        assert!(
            lines[0].contains(part),
            "{part:?} missing from {}",
            lines[0]
        );
    }
    let summary = read_json(&dir.join("o/summary.json"));
    assert_eq!(summary["ticks"], 100, "{summary}");
    assert_eq!(
        summary["realtime"]["world-simulator"]["policy"], "SCHED_OTHER",
        "{summary}"
    );
}

/// Contract: bad values are refused before anything starts, exit 2.
#[test]
fn bad_rt_values_are_refused_at_once() {
    let tmp = tempdir();
    let o = tmp.path().join("o");
    for (args, want) in [
        (vec!["--rt-priority", "0"], "--rt-priority"),
        (vec!["--rt-priority", "100"], "--rt-priority"),
        (vec!["--cpus", "4096"], "not a CPU list"),
        (vec!["--cpus", "camera=0"], "\"camera\" is not a service"),
        (vec!["--cpus", "9999"], "not a CPU list"),
    ] {
        let mut a = vec!["launch", "--out", o.to_str().unwrap_or_default()];
        a.extend(args.iter());
        let out = anticipate(&a);
        assert_eq!(code(&out.status), 2, "{args:?}: {}", show(&out));
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(want),
            "{args:?}: {}",
            show(&out)
        );
    }
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let out = anticipate(&[
        "launch",
        "--out",
        o.to_str().unwrap_or_default(),
        "--cpus",
        &format!("{}", cpus + 3),
    ]);
    assert_eq!(code(&out.status), 2, "{}", show(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("is not one this process may use"));
}
