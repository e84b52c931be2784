//! The zenoh bridge between hosts: two (or three) domains of this machine
//! stand for hosts, linked only by zenoh over 127.0.0.1. A stage served
//! from the other domain changes nothing in lock-step; tools attach from
//! another domain with `--connect`; a host that dies is named; bad
//! endpoints are refused.

use anticipate_tests::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

/// `anticipate --domain D launch ...` under namespace `ns`.
fn launch_in(domain: &str, ns: &str, out: &Path, extra: &[&str]) -> Proc {
    let mut cmd = Command::new(bin("anticipate"));
    cmd.args(["--domain", domain, "launch", "--namespace", ns, "--out"])
        .arg(out)
        .args(extra);
    Proc::spawn("anticipate launch", cmd)
}

/// A launch in domain `hosta` with `service` remote (and `extra`), and the
/// `serve` of it in domain `hostb`, under the fresh namespace `namespace(tag)`.
struct RemoteRun {
    ns: String,
    ep: String,
    a: PathBuf,
    b: PathBuf,
    launcher: Proc,
    serve: Proc,
}

impl RemoteRun {
    fn start(dir: &Path, tag: &str, service: &str, extra: &[&str]) -> Self {
        let (ns, ep) = (namespace(tag), free_endpoint());
        let (a, b) = (dir.join(format!("a-{tag}")), dir.join(format!("b-{tag}")));
        let mut args = vec!["--no-plots", "--listen", &ep, "--remote", service];
        args.extend_from_slice(extra);
        let launcher = launch_in(&domain("hosta"), &ns, &a, &args);
        let serve = serve_in(&domain("hostb"), &ns, service, &ep, &b);
        Self {
            ns,
            ep,
            a,
            b,
            launcher,
            serve,
        }
    }
}

/// A real-time launch of `scenario` (TOML text) in domain `hosta` that
/// listens on `ep`, writing to `dir/a`.
fn listening(dir: &Path, ns: &str, ep: &str, scenario: &str) -> Proc {
    let scen = scenario_file(dir, "s.toml", scenario);
    let args = [
        "--no-plots",
        "--listen",
        ep,
        "--scenario",
        scen.to_str().unwrap_or_default(),
    ];
    launch_in(&domain("hosta"), ns, &dir.join("a"), &args)
}

/// `anticipate --domain D serve SERVICES --connect EP ...` under namespace `ns`.
fn serve_in(domain: &str, ns: &str, services: &str, ep: &str, out: &Path) -> Proc {
    let mut cmd = Command::new(bin("anticipate"));
    cmd.args(["--domain", domain, "serve", services, "--namespace", ns])
        .args(["--connect", ep, "--out"])
        .arg(out);
    Proc::spawn("anticipate serve", cmd)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Waits (at most 20 s) until `p` exists (a served service's log: the
/// serving host has started it).
fn wait_for_file(p: &Path) {
    let t0 = Instant::now();
    while !p.exists() {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "{} never appeared",
            p.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Contract: a `serve` started before its launcher listens waits for it
/// (`--wait-for-launcher-s`, 600 s by default), saying so, however short its
/// `--connect-timeout-s` (which counts once the launcher answers): a
/// launcher whose first `deploy/launch.sh --listen` builds the link for
/// minutes finds it there, and the run ends as any other.
#[test]
fn a_serve_started_before_its_launcher_waits_for_it() {
    let tmp = tempdir();
    let (ns, ep) = (namespace("brearly"), free_endpoint());
    let scen = scenario_file(tmp.path(), "s.toml", SHORT_SCENARIO);
    let mut cmd = Command::new(bin("anticipate"));
    cmd.args(["--domain", &domain("hostb"), "serve", "event-detector"])
        .args(["--namespace", &ns, "--connect", &ep])
        .args(["--connect-timeout-s", "5", "--out"])
        .arg(tmp.path().join("b"));
    let serve = Proc::spawn("anticipate serve", cmd);
    // Longer than its connect timeout: before, it gave up here.
    std::thread::sleep(Duration::from_secs(7));
    let args = [
        "--no-plots",
        "--lockstep",
        "--listen",
        &ep,
        "--remote",
        "event-detector",
        "--scenario",
        scen.to_str().unwrap_or_default(),
    ];
    let launcher = launch_in(&domain("hosta"), &ns, &tmp.path().join("a"), &args);
    let (lo, so) = (launcher.wait(), serve.wait());
    assert_success("launch with a serve that came first", &lo);
    assert_success("serve that came before its launcher", &so);
    assert!(
        stderr(&so).contains("waiting up to 600 s for the launcher"),
        "{}",
        show(&so)
    );
}

/// Contract: lock-step with `adaptive-response` (in the control loop), and
/// then with `event-detector` (beside it), served from another domain
/// over zenoh: trace.csv is simulate's byte for byte; the launcher did not
/// spawn the served service, the serving host did; both exit 0. The same
/// with the world, adaptive-response and event-detector on three hosts.
#[test]
fn lockstep_with_a_stage_served_from_another_host_gives_simulates_trace() {
    let tmp = tempdir();
    let sim = std::fs::read(simulate_into(&tmp.path().join("sim"), None)).unwrap_or_default();
    for (i, service) in ["adaptive-response", "event-detector"]
        .into_iter()
        .enumerate()
    {
        let r = RemoteRun::start(tmp.path(), &format!("br{i}"), service, &["--lockstep"]);
        let (a, b, l, s) = (r.a, r.b, r.launcher, r.serve);
        let (lo, so) = (l.wait(), s.wait());
        assert_success(&format!("launch --remote {service}"), &lo);
        assert_success(&format!("serve {service}"), &so);
        // No tool attached: nothing of the pipeline's own was dropped (a
        // tool's copy not sent is counted apart, issue #38).
        let summary = read_json(&a.join("summary.json"));
        assert_eq!(summary["link"]["dropped"], 0, "{summary}\n{}", show(&lo));
        let trace = std::fs::read(a.join("trace.csv")).unwrap_or_default();
        assert!(
            trace == sim,
            "{service} served from another host: trace differs from simulate's\n{}\n{}\n{}",
            show(&lo),
            show(&so),
            logs(&a)
        );
        assert!(!a.join(format!("logs/{service}.log")).exists());
        assert!(b.join(format!("logs/{service}.log")).exists());
        assert!(stderr(&so).contains("the run is over"), "{}", show(&so));
    }
    // Two serving hosts at once, the world on a third: adaptive samples go
    // from one serving host to the other through the launcher's router.
    let ns = namespace("br2hosts");
    let ep = free_endpoint();
    let a = tmp.path().join("a2");
    let l = launch_in(
        &domain("hosta"),
        &ns,
        &a,
        &[
            "--lockstep",
            "--no-plots",
            "--listen",
            &ep,
            "--remote",
            "world-simulator,adaptive-response,event-detector",
        ],
    );
    let served = [
        ("hostb", "adaptive-response"),
        ("hostc", "event-detector"),
        ("hostd", "world-simulator"),
    ];
    let serves: Vec<Proc> = served
        .iter()
        .map(|(host, svc)| serve_in(&domain(host), &ns, svc, &ep, &tmp.path().join(host)))
        .collect();
    let lo = l.wait();
    assert_success("launch with three remote services", &lo);
    for (s, (_, svc)) in serves.into_iter().zip(served) {
        assert_success(&format!("serve {svc}"), &s.wait());
    }
    let trace = std::fs::read(a.join("trace.csv")).unwrap_or_default();
    assert!(
        trace == sim,
        "three serving hosts: trace differs\n{}\n{}",
        show(&lo),
        logs(&a)
    );
}

/// Contract (issue #26): the camera's tracker served from another host.
/// The frames cross the link (the world renders them here, the tracker
/// reads them there, its `measured` comes back): in lock-step the trace is
/// simulate's with the camera byte for byte, every frame tracked over
/// there.
#[test]
fn the_tracker_served_from_another_host_sees_the_frames_over_the_link() {
    let tmp = tempdir();
    let scen = scenario_file(tmp.path(), "camera.toml", &camera_toml_for(8.0));
    let sim = std::fs::read(simulate_into(&tmp.path().join("sim"), Some(&scen)));
    let sim = sim.unwrap_or_default();
    let s = scen.to_str().unwrap_or_default();
    let r = RemoteRun::start(
        tmp.path(),
        "brcam",
        "ball-tracker",
        &["--lockstep", "--scenario", s],
    );
    let (a, b, l, sv) = (r.a, r.b, r.launcher, r.serve);
    let (lo, so) = (l.wait(), sv.wait());
    assert_success("launch --remote ball-tracker", &lo);
    assert_success("serve ball-tracker", &so);
    let trace = std::fs::read(a.join("trace.csv")).unwrap_or_default();
    assert!(
        trace == sim,
        "the tracker served from another host: trace differs from simulate's\n{}\n{}\n{}",
        show(&lo),
        show(&so),
        logs(&a)
    );
    assert!(b.join("logs/ball-tracker.log").exists());
    let j = read_json(&a.join("summary.json"));
    assert_eq!(j["camera"]["frames"].as_u64(), Some(800), "{j}");
    let link = &j["link"];
    // Out: the 800 frames (and the copies for the launcher's tools); in:
    // the tracker's 800 measurements.
    assert!(link["sent"].as_u64().unwrap_or(0) >= 800, "{link}");
    assert!(link["received"].as_u64().unwrap_or(0) >= 800, "{link}");
}

/// Contract: a real-time launch that listens serves tools of another
/// host: `tap drive --connect` prints consecutive ticks, `topics
/// --connect` lists every topic with its rate; a tool in another domain
/// without --connect does not see the pipeline.
#[test]
fn tools_on_another_host_attach_with_connect() {
    let tmp = tempdir();
    let ns = namespace("brtools");
    let ep = free_endpoint();
    let l = listening(tmp.path(), &ns, &ep, "[time]\nduration_s = 60.0\n");
    // The tools retry for their connect timeout while the launcher starts.
    let tap = anticipate(&[
        "tap",
        "drive",
        "--count",
        "30",
        "--namespace",
        &ns,
        "--connect",
        &ep,
        "--connect-timeout-s",
        "20",
    ]);
    assert_success("tap --connect", &tap);
    let ticks: Vec<u64> = String::from_utf8_lossy(&tap.stdout)
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap_or_default();
            v["header"]["tick"].as_u64().unwrap_or(u64::MAX)
        })
        .collect();
    assert_eq!(ticks.len(), 30, "{}", show(&tap));
    // A tool's copy is real-time and lossy (a stall of a shared VM can drop
    // one in zenoh's queue), but in order, and every gap is counted by the
    // tool's end of the link.
    assert!(
        ticks.windows(2).all(|w| w[1] > w[0]),
        "ticks out of order: {ticks:?}"
    );
    let gaps = ticks.last().unwrap_or(&0) - ticks.first().unwrap_or(&0) + 1 - 30;
    let lost = lost_on_the_way(&stderr(&tap));
    assert!(
        gaps <= lost,
        "{gaps} ticks missing but {lost} counted lost: {ticks:?}\n{}",
        show(&tap)
    );
    // ANTICIPATE_DOMAIN, exported for local pipelines, does not stop it.
    let mut cmd = Command::new(bin("anticipate"));
    cmd.args(["topics", "--namespace", &ns, "--connect", &ep])
        .args(["--duration-s", "0.3"])
        .env("ANTICIPATE_DOMAIN", domain("exported"));
    let topics = Proc::spawn("anticipate topics --connect", cmd).wait();
    assert_success("topics --connect with ANTICIPATE_DOMAIN set", &topics);
    let text = String::from_utf8_lossy(&topics.stdout);
    for t in anticipate_contract::graph::Pipeline::REPORT.topics() {
        assert!(text.contains(&format!("{ns}/{t} ")), "{t} missing:\n{text}");
    }
    let alone = anticipate(&[
        "--domain",
        &domain("hostc"),
        "tap",
        "drive",
        "--namespace",
        &ns,
    ]);
    assert_eq!(code(&alone.status), 1, "{}", show(&alone));
    assert!(
        stderr(&alone).contains("no pipeline is running"),
        "{}",
        show(&alone)
    );
    // SIGTERM ends a run cleanly (outputs written, exit 0).
    l.signal(rustix::process::Signal::TERM);
    assert_success("launch --listen", &l.wait());
}

/// The count in a tool's link line "... received (N lost on the way)"; 0
/// when the tool printed none (it prints one only when something was lost
/// or refused).
fn lost_on_the_way(stderr: &str) -> u64 {
    stderr
        .lines()
        .filter(|l| l.contains("anticipate: the link to"))
        .filter_map(|l| {
            l.split(" lost on the way")
                .next()?
                .rsplit('(')
                .next()?
                .parse::<u64>()
                .ok()
        })
        .sum()
}

/// Contract: kill -9 of the serving host's `serve` during a real-time run:
/// the launcher names the remote service, writes its outputs, stops the
/// others and exits 1; kill -9 of the launcher: `serve` says the launcher
/// is gone, stops its service and exits 1. Nothing of either is left.
#[test]
fn a_host_that_dies_is_named_and_the_other_side_stops() {
    let tmp = tempdir();
    let scen = scenario_file(tmp.path(), "s.toml", "[time]\nduration_s = 60.0\n");
    for victim in ["serve", "launch"] {
        let scen = scen.to_str().unwrap_or_default();
        let r = RemoteRun::start(
            tmp.path(),
            &format!("brkill{victim}"),
            "adaptive-response",
            &["--scenario", scen],
        );
        let (ns, ep, a, b, l, s) = (r.ns, r.ep, r.a, r.b, r.launcher, r.serve);
        wait_for_file(&b.join("logs/adaptive-response.log"));
        // Let the run get under way.
        let tap = anticipate(&[
            "tap",
            "control",
            "--count",
            "5",
            "--namespace",
            &ns,
            "--connect",
            &ep,
            "--connect-timeout-s",
            "20",
        ]);
        assert_success("tap control --connect", &tap);
        let t0 = Instant::now();
        let (dead, other) = match victim {
            "serve" => (s, l),
            _ => (l, s),
        };
        dead.signal(rustix::process::Signal::KILL);
        let _ = dead.wait();
        let out = other.wait();
        let took = t0.elapsed();
        assert_eq!(code(&out.status), 1, "{}", show(&out));
        let text = stderr(&out);
        match victim {
            "serve" => {
                assert!(
                    text.contains("adaptive-response (remote) is gone"),
                    "{text}"
                );
                assert!(a.join("summary.json").exists());
            }
            _ => assert!(
                text.contains("the launcher's end of the link is gone"),
                "{text}"
            ),
        }
        // Not a timing test: a bound far above the ~0.5 s it takes, so a
        // stalled VM does not fail it, but a missed death (60 s) does.
        assert!(took < Duration::from_secs(20), "noticed after {took:?}");
        let t1 = Instant::now();
        while !processes_mentioning(&format!("--namespace {ns} ")).is_empty() {
            assert!(
                t1.elapsed() < Duration::from_secs(10),
                "processes of {ns} left"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

/// Contract: bad input is said in one line with exit 2 (an endpoint that
/// does not parse, another transport, a service the launcher does not
/// expect), and a port in use or an endpoint with nothing behind it with
/// exit 1 within the connect timeout; a launch whose port is taken writes
/// nothing.
#[test]
fn bad_endpoints_ports_in_use_and_nothing_to_connect_to_are_said() {
    let tmp = tempdir();
    for (ep, says) in [
        ("127.0.0.1:7447", "not a zenoh endpoint"),
        ("udp/127.0.0.1:7447", "tcp or quic, not udp"),
        ("tls/127.0.0.1:7447", "write quic/127.0.0.1:7447"),
        ("tcp/127.0.0.1", "no port"),
    ] {
        let o = anticipate(&["launch", "--listen", ep, "--out", "unused"]);
        assert_eq!(code(&o.status), 2, "{ep}: {}", show(&o));
        assert!(stderr(&o).contains(says), "{ep}: {}", show(&o));
        let o = anticipate(&["tap", "drive", "--connect", ep]);
        assert_eq!(code(&o.status), 2, "{ep}: {}", show(&o));
    }
    let o = anticipate(&["launch", "--remote", "event-detector", "--out", "unused"]);
    assert_eq!(
        code(&o.status),
        2,
        "--remote without --listen: {}",
        show(&o)
    );

    // Taken port.
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap_or_else(|e| panic!("{e}"));
    let port = taken.local_addr().map(|a| a.port()).unwrap_or_default();
    let ep = format!("tcp/127.0.0.1:{port}");
    let out = tmp.path().join("taken");
    let o = anticipate(&[
        "--domain",
        &domain("hosta"),
        "launch",
        "--lockstep",
        "--listen",
        &ep,
        "--namespace",
        &namespace("brtaken"),
        "--out",
        out.to_str().unwrap_or_default(),
    ]);
    assert_eq!(code(&o.status), 1, "{}", show(&o));
    assert!(
        stderr(&o).contains(&format!("cannot listen on {ep}")),
        "{}",
        show(&o)
    );
    assert!(
        !stderr(&o).contains(".rs:"),
        "zenoh's source locations: {}",
        show(&o)
    );
    assert!(
        !out.exists(),
        "a launch that could not listen wrote {}",
        out.display()
    );

    // Nothing behind the endpoint: said within the connect timeout.
    drop(taken);
    let t0 = Instant::now();
    let o = anticipate(&["tap", "drive", "--connect", &ep, "--connect-timeout-s", "1"]);
    assert_eq!(code(&o.status), 1, "{}", show(&o));
    assert!(
        stderr(&o).contains(&format!("cannot reach {ep} within 1.0 s")),
        "{}",
        show(&o)
    );
    assert!(t0.elapsed() < Duration::from_secs(15));
    let o = anticipate(&[
        "serve",
        "adaptive-response",
        "--connect",
        &ep,
        "--connect-timeout-s",
        "1",
        "--wait-for-launcher-s",
        "3",
        "--out",
        tmp.path().join("s").to_str().unwrap_or_default(),
    ]);
    assert_eq!(code(&o.status), 1, "{}", show(&o));
    assert!(
        stderr(&o).contains(&format!("cannot reach {ep} within 3.0 s")),
        "{}",
        show(&o)
    );
    assert!(stderr(&o).contains("waiting up to 3 s"), "{}", show(&o));

    // A launcher that spawns the service itself refuses it from elsewhere;
    // one under another namespace is not found.
    let ns = namespace("brnotexp");
    let ep = free_endpoint();
    let l = listening(tmp.path(), &ns, &ep, SHORT_SCENARIO);
    let o = anticipate(&[
        "--domain",
        &domain("hostb"),
        "serve",
        "event-detector",
        "--namespace",
        &ns,
        "--connect",
        &ep,
        "--connect-timeout-s",
        "20",
        "--out",
        tmp.path().join("s2").to_str().unwrap_or_default(),
    ]);
    assert_eq!(code(&o.status), 2, "{}", show(&o));
    assert!(
        stderr(&o).contains("does not expect event-detector"),
        "{}",
        show(&o)
    );
    let o = anticipate(&[
        "topics",
        "--namespace",
        "nosuchns",
        "--connect",
        &ep,
        "--connect-timeout-s",
        "1",
    ]);
    assert_eq!(code(&o.status), 1, "{}", show(&o));
    assert!(
        stderr(&o).contains("no launcher there runs namespace nosuchns"),
        "{}",
        show(&o)
    );
    assert_success("launch --listen", &l.wait());
}
